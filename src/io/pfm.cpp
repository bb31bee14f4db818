#include "fusiondepth/io/pfm.h"

#include <torch/torch.h>

#include <cmath>
#include <algorithm>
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

namespace {

// The header of a PFM held in `data` (the whole file, or at least its first bytes when
// file_size says how long the file is); checks that the payload fits the file.
PfmInfo parse_header(const std::string& data, size_t file_size, const std::string& path) {
  size_t pos = 0;
  const std::string magic = next_token(data, pos);
  FD_CHECK_FILE(magic == "Pf" || magic == "PF", "not a PFM file (expected 'Pf' or 'PF' header): ", path);
  PfmInfo info;
  info.channels = magic == "PF" ? 3 : 1;
  try {
    info.width = std::stoll(next_token(data, pos));
    info.height = std::stoll(next_token(data, pos));
    info.scale = std::stod(next_token(data, pos));
  } catch (const std::exception&) {
    FD_CHECK_FILE(false, "malformed PFM header (expected width, height, scale): ", path);
  }
  FD_CHECK_FILE(info.width > 0 && info.height > 0 && info.width <= (1 << 20) && info.height <= (1 << 20) &&
                    info.scale != 0 && std::isfinite(info.scale),
                "malformed PFM header in ", path, ": width=", info.width, " height=", info.height,
                " scale=", info.scale);
  FD_CHECK_FILE(pos < data.size(), "truncated PFM file: ", path);
  info.offset = pos + 1;  // the single whitespace character after the scale
  const size_t bytes = static_cast<size_t>(info.width * info.height * info.channels) * 4;
  FD_CHECK_FILE(file_size >= info.offset && file_size - info.offset >= bytes, "truncated PFM data in ", path,
                ": expected ", bytes, " bytes, found ", file_size >= info.offset ? file_size - info.offset : 0);
  return info;
}

}  // namespace

PfmInfo read_pfm_info(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  FD_CHECK_FILE(in.good(), "cannot open PFM file ", path);
  const auto size = static_cast<size_t>(in.tellg());
  in.seekg(0);
  std::string head(std::min<size_t>(size, 256), '\0');
  in.read(head.data(), static_cast<std::streamsize>(head.size()));
  return parse_header(head, size, path);
}

torch::Tensor read_pfm(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FD_CHECK_FILE(in.good(), "cannot open PFM file ", path);
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const PfmInfo info = parse_header(data, data.size(), path);
  const int64_t width = info.width, height = info.height;
  const int channels = info.channels;
  const double scale = info.scale;
  const size_t pos = info.offset;
  const size_t bytes = static_cast<size_t>(width * height * channels) * 4;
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
