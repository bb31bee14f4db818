#include "fusiondepth/io/pfm.h"

#include <torch/torch.h>

#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"

namespace fd::io {

namespace {

// Reads the next whitespace-delimited token starting at `pos`.
std::string next_token(const std::string& data, size_t& pos) {
  while (pos < data.size() && std::isspace(static_cast<unsigned char>(data[pos]))) ++pos;
  const size_t start = pos;
  while (pos < data.size() && !std::isspace(static_cast<unsigned char>(data[pos]))) ++pos;
  return data.substr(start, pos - start);
}

}  // namespace

torch::Tensor read_pfm(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FD_CHECK_FILE(in.good(), "cannot open PFM file ", path);
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  size_t pos = 0;
  const std::string magic = next_token(data, pos);
  FD_CHECK_FILE(magic == "Pf" || magic == "PF", "not a PFM file (expected 'Pf' or 'PF' header): ", path);
  const int channels = magic == "PF" ? 3 : 1;
  int64_t width = 0, height = 0;
  double scale = 0;
  try {
    width = std::stoll(next_token(data, pos));
    height = std::stoll(next_token(data, pos));
    scale = std::stod(next_token(data, pos));
  } catch (const std::exception&) {
    FD_CHECK_FILE(false, "malformed PFM header (expected width, height, scale): ", path);
  }
  FD_CHECK_FILE(width > 0 && height > 0 && width <= (1 << 20) && height <= (1 << 20) && scale != 0,
                "malformed PFM header in ", path, ": width=", width, " height=", height, " scale=", scale);
  FD_CHECK_FILE(pos < data.size(), "truncated PFM file: ", path);
  ++pos;  // the single whitespace character after the scale
  const size_t bytes = static_cast<size_t>(width * height * channels) * 4;
  FD_CHECK_FILE(data.size() - pos >= bytes, "truncated PFM data in ", path, ": expected ", bytes,
                " bytes, found ", data.size() - pos);
  auto t = torch::empty({height, width, channels}, torch::kFloat32);
  std::memcpy(t.data_ptr(), data.data() + pos, bytes);
  if (scale > 0) {  // big-endian payload
    auto* p = reinterpret_cast<uint32_t*>(t.data_ptr());
    for (int64_t i = 0; i < t.numel(); ++i) p[i] = __builtin_bswap32(p[i]);
  }
  t = t.flip({0});  // bottom-to-top -> top-to-bottom
  return channels == 1 ? t.squeeze(-1).contiguous() : t.permute({2, 0, 1}).contiguous();
}

void write_pfm(const std::string& path, const torch::Tensor& image) {
  TORCH_CHECK(image.dim() == 2 || (image.dim() == 3 && image.size(0) == 3),
              "write_pfm expects [H,W] or [3,H,W], got ", image.sizes());
  auto t = image.detach().to(torch::kCPU, torch::kFloat32);
  const bool color = t.dim() == 3;
  if (color) t = t.permute({1, 2, 0});
  t = t.flip({0}).contiguous();
  std::ostringstream header;
  header << (color ? "PF" : "Pf") << "\n" << t.size(1) << " " << t.size(0) << "\n-1\n";
  std::string out = header.str();
  out.append(static_cast<const char*>(t.data_ptr()), static_cast<size_t>(t.numel() * 4));
  write_file_atomic(path, out);
}

}  // namespace fd::io
