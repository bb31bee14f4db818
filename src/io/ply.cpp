#include "fusiondepth/io/ply.h"

#include <torch/torch.h>

#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"

namespace fd::io {

void write_ply(const std::string& path, const PointCloud& cloud) {
  TORCH_CHECK(cloud.points.dim() == 2 && cloud.points.size(1) == 3, "points must be [N,3], got ",
              cloud.points.sizes());
  auto pts = cloud.points.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  const int64_t n = pts.size(0);
  torch::Tensor cols;
  if (cloud.colors.defined()) {
    TORCH_CHECK(cloud.colors.sizes() == pts.sizes(), "colors must be [N,3] like points, got ",
                cloud.colors.sizes());
    cols = cloud.colors.detach().to(torch::kCPU);
    if (cols.is_floating_point()) cols = (cols.clamp(0, 1) * 255.0).round();
    cols = cols.to(torch::kUInt8).contiguous();
  }
  std::ostringstream header;
  header << "ply\nformat binary_little_endian 1.0\ncomment written by fusiondepth\n"
         << "element vertex " << n << "\nproperty float x\nproperty float y\nproperty float z\n";
  if (cols.defined()) header << "property uchar red\nproperty uchar green\nproperty uchar blue\n";
  header << "end_header\n";
  std::string out = header.str();
  const size_t stride = 12 + (cols.defined() ? 3 : 0);
  const size_t start = out.size();
  out.resize(start + stride * static_cast<size_t>(n));
  const auto* p = pts.data_ptr<float>();
  const uint8_t* c = cols.defined() ? cols.data_ptr<uint8_t>() : nullptr;
  for (int64_t i = 0; i < n; ++i) {
    char* dst = &out[start + stride * static_cast<size_t>(i)];
    std::memcpy(dst, p + 3 * i, 12);
    if (c) std::memcpy(dst + 12, c + 3 * i, 3);
  }
  write_file_atomic(path, out);
}

PointCloud read_ply(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FD_CHECK_FILE(in.good(), "cannot open PLY file ", path);
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto end = data.find("end_header\n");
  FD_CHECK_FILE(data.compare(0, 3, "ply") == 0 && end != std::string::npos,
                "not a PLY file (missing 'ply' or 'end_header'): ", path);
  std::istringstream header(data.substr(0, end));
  std::string line, format;
  int64_t n = -1;
  bool in_vertex = false;
  struct Property { std::string type, name; };
  std::vector<Property> props;
  while (std::getline(header, line)) {
    std::istringstream ls(line);
    std::string word;
    ls >> word;
    if (word == "format") {
      ls >> format;
    } else if (word == "element") {
      std::string name;
      int64_t count = 0;
      ls >> name >> count;
      in_vertex = name == "vertex";
      if (in_vertex) n = count;
    } else if (word == "property" && in_vertex) {
      Property p;
      ls >> p.type >> p.name;
      FD_CHECK_FILE(p.type != "list", "PLY vertex list properties are not supported: ", path);
      props.push_back(p);
    }
  }
  FD_CHECK_FILE(n >= 0, "PLY file has no vertex element (or a negative count): ", path);
  FD_CHECK_FILE(format == "binary_little_endian" || format == "ascii",
                "unsupported PLY format '", core::printable(format), "' in ", path);
  auto type_size = [&](const std::string& t) -> size_t {
    if (t == "float" || t == "float32" || t == "int" || t == "uint" || t == "int32") return 4;
    if (t == "double" || t == "float64") return 8;
    if (t == "uchar" || t == "uint8" || t == "char" || t == "int8") return 1;
    if (t == "short" || t == "ushort" || t == "int16" || t == "uint16") return 2;
    FD_CHECK_FILE(false, "unsupported PLY property type '", core::printable(t), "' in ", path);
    return 0;
  };
  int ix = -1, iy = -1, iz = -1, ir = -1, ig = -1, ib = -1;
  for (size_t i = 0; i < props.size(); ++i) {
    const auto& nm = props[i].name;
    if (nm == "x") ix = static_cast<int>(i);
    if (nm == "y") iy = static_cast<int>(i);
    if (nm == "z") iz = static_cast<int>(i);
    if (nm == "red") ir = static_cast<int>(i);
    if (nm == "green") ig = static_cast<int>(i);
    if (nm == "blue") ib = static_cast<int>(i);
  }
  FD_CHECK_FILE(ix >= 0 && iy >= 0 && iz >= 0, "PLY vertices lack x, y, z: ", path);
  const bool has_color = ir >= 0 && ig >= 0 && ib >= 0;
  size_t min_bytes = 0;
  for (const auto& p : props) min_bytes += format == "ascii" ? 2 : type_size(p.type);
  FD_CHECK_FILE(n <= static_cast<int64_t>((data.size() - end) / std::max<size_t>(min_bytes, 1)),
                "PLY file ", path, " declares ", n, " vertices but is too short for them");
  PointCloud cloud;
  cloud.points = torch::empty({n, 3}, torch::kFloat32);
  if (has_color) cloud.colors = torch::empty({n, 3}, torch::kUInt8);
  auto* pts = cloud.points.data_ptr<float>();
  uint8_t* cols = has_color ? cloud.colors.data_ptr<uint8_t>() : nullptr;
  const int slot[6] = {ix, iy, iz, ir, ig, ib};
  std::vector<double> values(props.size());
  size_t pos = end + std::strlen("end_header\n");
  std::istringstream ascii(format == "ascii" ? data.substr(pos) : std::string());
  for (int64_t v = 0; v < n; ++v) {
    for (size_t i = 0; i < props.size(); ++i) {
      const auto& t = props[i].type;
      if (format == "ascii") {
        FD_CHECK_FILE(static_cast<bool>(ascii >> values[i]), "truncated PLY data in ", path);
        continue;
      }
      const size_t sz = type_size(t);
      FD_CHECK_FILE(pos + sz <= data.size(), "truncated PLY data in ", path, " at vertex ", v);
      const char* src = data.data() + pos;
      if (t == "float" || t == "float32") { float f; std::memcpy(&f, src, 4); values[i] = f; }
      else if (t == "double" || t == "float64") { double d; std::memcpy(&d, src, 8); values[i] = d; }
      else if (sz == 1) values[i] = static_cast<unsigned char>(*src);
      else if (sz == 2) { uint16_t s; std::memcpy(&s, src, 2); values[i] = s; }
      else { int32_t k; std::memcpy(&k, src, 4); values[i] = k; }
      pos += sz;
    }
    for (int k = 0; k < 3; ++k) pts[3 * v + k] = static_cast<float>(values[static_cast<size_t>(slot[k])]);
    if (cols) {
      for (int k = 0; k < 3; ++k) {
        const double c = values[static_cast<size_t>(slot[3 + k])];
        FD_CHECK_FILE(c >= 0 && c <= 255, "PLY colour out of range (0-255) at vertex ", v, " in ", path);
        cols[3 * v + k] = static_cast<uint8_t>(c);
      }
    }
  }
  return cloud;
}

}  // namespace fd::io
