#include "fusiondepth/data/velodyne.h"

#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <iterator>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/text.h"

namespace fd::data {

namespace fs = std::filesystem;

torch::Tensor read_velodyne(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  FD_CHECK_FILE(in.good(), "cannot open velodyne scan ", path);
  const std::string data((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  FD_CHECK_FILE(data.size() % 16 == 0, "truncated velodyne scan ", path, ": ", data.size(),
                " bytes is not a whole number of (x, y, z, reflectance) float32 points");
  const int64_t n = static_cast<int64_t>(data.size() / 16);
  auto points = torch::empty({n, 4}, torch::kFloat32);
  std::memcpy(points.data_ptr(), data.data(), data.size());
  return points;
}

void write_velodyne(const std::string& path, const torch::Tensor& points) {
  TORCH_CHECK(points.dim() == 2 && points.size(1) == 4, "velodyne points must be [N,4], got ",
              points.sizes());
  auto p = points.to(torch::kCPU, torch::kFloat32).contiguous();
  io::write_file_atomic(path, std::string(static_cast<const char*>(p.data_ptr()),
                                          static_cast<size_t>(p.numel() * 4)));
}

torch::Tensor velodyne_to_depth(const torch::Tensor& points, const Calibration& calib, int height,
                                int width, bool monodepth2_shift) {
  TORCH_CHECK(points.dim() == 2 && points.size(1) == 4, "velodyne points must be [N,4], got ",
              points.sizes());
  using torch::indexing::Slice;
  auto pts = points.to(torch::kFloat64);
  pts = pts.index({pts.select(1, 0) >= 0});  // in front of the scanner
  auto homogeneous = torch::cat({pts.index({Slice(), Slice(0, 3)}), torch::ones({pts.size(0), 1}, torch::kFloat64)}, 1);
  auto P = torch::matmul(calib.P[2], calib.Tr);  // [3,4] image_from_velodyne
  auto proj = torch::matmul(homogeneous, P.t());  // [N,3]
  auto depth = proj.select(1, 2);
  auto keep = depth > 0;
  proj = proj.index({keep});
  depth = depth.index({keep});
  auto u = torch::round(proj.select(1, 0) / depth).to(torch::kLong);
  auto v = torch::round(proj.select(1, 1) / depth).to(torch::kLong);
  if (monodepth2_shift) {
    u = u - 1;
    v = v - 1;
  }
  auto inside = (u >= 0) & (u < width) & (v >= 0) & (v < height);
  u = u.index({inside});
  v = v.index({inside});
  depth = depth.index({inside});
  // Minimum depth per pixel: scatter in order of decreasing depth so the nearest wins.
  auto order = torch::argsort(depth, /*dim=*/0, /*descending=*/true);
  auto flat = (v * width + u).index({order});
  auto out = torch::zeros({static_cast<int64_t>(height) * width}, torch::kFloat64);
  auto acc_flat = flat.accessor<int64_t, 1>();
  auto sorted = depth.index({order});
  auto acc_depth = sorted.accessor<double, 1>();
  auto acc_out = out.accessor<double, 1>();
  for (int64_t i = 0; i < flat.size(0); ++i) acc_out[acc_flat[i]] = acc_depth[i];
  return out.view({height, width}).to(torch::kFloat32);
}

int64_t convert_velodyne(const std::string& root, const std::vector<std::string>& sequences,
                         const VelodyneToDepthOptions& options) {
  int64_t written = 0;
  for (const auto& id : sequences) {
    FD_CHECK_ARG(is_sequence_id(id), "sequence ids are two-digit strings such as '07', got '", id, "'");
    const fs::path dir = sequence_dir(root, id);
    io::require_exists(dir.string(), "sequence folder");
    const auto calib = read_calibration((dir / "calib.txt").string());
    const auto times = read_times((dir / "times.txt").string());
    const fs::path out_dir = dir / options.out_dir;
    io::create_directories(out_dir.string());
    core::ProgressOptions progress_options;
    progress_options.unit = "frames";
    core::Progress progress("velodyne_to_depth " + id, static_cast<int64_t>(times.size()),
                            progress_options);
    io::ImageSize size{};
    for (size_t f = 0; f < times.size(); ++f) {
      const std::string name = frame_name(static_cast<int>(f));
      const auto image_path = (dir / "image_2" / (name + ".png")).string();
      if (f == 0) size = io::read_image_size(image_path);
      const auto out_path = (out_dir / (name + ".png")).string();
      FD_CHECK_FILE(options.overwrite || !fs::exists(out_path), out_path,
                    " exists (pass --overwrite to replace it)");
      const auto scan = read_velodyne((dir / "velodyne" / (name + ".bin")).string());
      io::write_depth_png(out_path, velodyne_to_depth(scan, calib, size.height, size.width, options.monodepth2_shift));
      ++written;
      progress.step();
    }
    progress.finish();
  }
  return written;
}

}  // namespace fd::data
