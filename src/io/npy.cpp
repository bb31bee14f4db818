#include "fusiondepth/io/npy.h"

#include <torch/torch.h>

#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"

namespace fd::io {

namespace {

const char kMagic[] = "\x93NUMPY";

struct DtypeInfo {
  const char* descr;
  torch::ScalarType type;
  int64_t size;
};

const DtypeInfo kDtypes[] = {
    {"<f4", torch::kFloat32, 4}, {"<f8", torch::kFloat64, 8}, {"<i4", torch::kInt32, 4},
    {"<i8", torch::kInt64, 8},   {"|u1", torch::kUInt8, 1},   {"<u2", torch::kInt32, 2},
    {"|b1", torch::kBool, 1},
};

// Value of `key` in the header dict, e.g. 'descr': '<f4' -> <f4.
std::string header_field(const std::string& header, const std::string& key, const std::string& path) {
  const auto pos = header.find("'" + key + "'");
  FD_CHECK_FILE(pos != std::string::npos, "malformed .npy header in ", path, ": no '", key, "'");
  auto colon = header.find(':', pos);
  FD_CHECK_FILE(colon != std::string::npos, "malformed .npy header in ", path);
  auto start = header.find_first_not_of(' ', colon + 1);
  FD_CHECK_FILE(start != std::string::npos, "malformed .npy header in ", path);
  if (header[start] == '(') {
    const auto end = header.find(')', start);
    FD_CHECK_FILE(end != std::string::npos, "malformed .npy shape in ", path);
    return header.substr(start + 1, end - start - 1);
  }
  if (header[start] == '\'') {
    const auto end = header.find('\'', start + 1);
    FD_CHECK_FILE(end != std::string::npos, "malformed .npy header in ", path);
    return header.substr(start + 1, end - start - 1);
  }
  const auto end = header.find_first_of(",}", start);
  return header.substr(start, end - start);
}

}  // namespace

torch::Tensor read_npy(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FD_CHECK_FILE(in.good(), "cannot open .npy file ", path);
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  FD_CHECK_FILE(data.size() >= 10 && data.compare(0, 6, kMagic, 6) == 0,
                "not a .npy file (bad magic): ", path);
  const int major = static_cast<unsigned char>(data[6]);
  size_t header_len = 0, offset = 0;
  if (major == 1) {
    header_len = static_cast<unsigned char>(data[8]) | (static_cast<unsigned char>(data[9]) << 8);
    offset = 10;
  } else if (major == 2 || major == 3) {
    FD_CHECK_FILE(data.size() >= 12, "truncated .npy header: ", path);
    uint32_t len = 0;
    std::memcpy(&len, data.data() + 8, 4);
    header_len = len;
    offset = 12;
  } else {
    FD_CHECK_FILE(false, "unsupported .npy version ", major, ": ", path);
  }
  FD_CHECK_FILE(data.size() >= offset + header_len, "truncated .npy header: ", path);
  const std::string header = data.substr(offset, header_len);
  const std::string descr = header_field(header, "descr", path);
  const std::string fortran = header_field(header, "fortran_order", path);
  FD_CHECK_FILE(fortran.find("False") != std::string::npos,
                "Fortran-order .npy arrays are not supported: ", path);
  const DtypeInfo* info = nullptr;
  for (const auto& d : kDtypes) {
    if (descr == d.descr || (descr.size() == 3 && descr[0] == '=' && descr.substr(1) == std::string(d.descr).substr(1)))
      info = &d;
  }
  FD_CHECK_FILE(info != nullptr, "unsupported .npy dtype '", core::printable(descr), "' in ", path,
                " (expected <f4, <f8, <i4, <i8, |u1, <u2 or |b1)");
  std::vector<int64_t> shape;
  std::stringstream shape_stream(header_field(header, "shape", path));
  std::string item;
  while (std::getline(shape_stream, item, ',')) {
    if (item.find_first_not_of(' ') == std::string::npos) continue;
    try {
      shape.push_back(std::stoll(item));
    } catch (const std::exception&) {
      FD_CHECK_FILE(false, "malformed .npy shape in ", path, ": '", core::printable(item), "'");
    }
    FD_CHECK_FILE(shape.back() >= 0, "negative dimension in .npy shape: ", path);
  }
  int64_t count = 1;
  for (auto s : shape) {
    FD_CHECK_FILE(!__builtin_mul_overflow(count, s, &count) && count <= (int64_t{1} << 40),
                  "implausible .npy shape in ", path);
  }
  const size_t payload = offset + header_len;
  FD_CHECK_FILE(data.size() - payload == static_cast<size_t>(count * info->size),
                "truncated or oversized .npy payload in ", path, ": expected ", count * info->size,
                " bytes, found ", data.size() - payload);
  if (std::string(info->descr) == "<u2") {
    std::vector<uint16_t> values(static_cast<size_t>(count));
    if (count > 0) std::memcpy(values.data(), data.data() + payload, values.size() * 2);
    auto out = torch::empty(shape, torch::kInt32);
    auto* p = out.data_ptr<int32_t>();
    for (size_t i = 0; i < values.size(); ++i) p[i] = values[i];
    return out;
  }
  auto out = torch::empty(shape, info->type);
  // An empty array (a 0 in the shape) has no storage: memcpy of nothing to null is still UB.
  if (count > 0) std::memcpy(out.data_ptr(), data.data() + payload, static_cast<size_t>(count * info->size));
  return out;
}

void write_npy(const std::string& path, const torch::Tensor& tensor) {
  auto t = tensor.detach().to(torch::kCPU).contiguous();
  const DtypeInfo* info = nullptr;
  for (const auto& d : kDtypes) {
    if (d.type == t.scalar_type() && std::string(d.descr) != "<u2") info = &d;
  }
  FD_CHECK_ARG(info != nullptr, "write_npy: unsupported dtype ", t.scalar_type(), " for ", path);
  std::string shape;
  for (int64_t i = 0; i < t.dim(); ++i) shape += std::to_string(t.size(i)) + (t.dim() == 1 || i + 1 < t.dim() ? "," : "");
  std::string header = std::string("{'descr': '") + info->descr +
                       "', 'fortran_order': False, 'shape': (" + shape + "), }";
  const size_t unpadded = 10 + header.size() + 1;
  header.append((64 - unpadded % 64) % 64, ' ');
  header.push_back('\n');
  std::string out(kMagic, 6);
  out.push_back('\x01');
  out.push_back('\x00');
  out.push_back(static_cast<char>(header.size() & 0xff));
  out.push_back(static_cast<char>((header.size() >> 8) & 0xff));
  out += header;
  out.append(static_cast<const char*>(t.data_ptr()), static_cast<size_t>(t.numel() * info->size));
  write_file_atomic(path, out);
}

}  // namespace fd::io
