#include "fusiondepth/data/dtu.h"

#include <torch/torch.h>

#include <cmath>
#include <cstdio>
#include <filesystem>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/pfm.h"
#include "fusiondepth/io/text.h"

namespace fd::data {

namespace fs = std::filesystem;

void DtuOptions::Check() const {
  FD_CHECK_ARG(!root.empty(), "dtu root must not be empty");
  FD_CHECK_ARG(!scans.empty(), "dtu scans must not be empty");
  FD_CHECK_ARG(height >= 32 && height % 32 == 0 && width >= 32 && width % 32 == 0,
               "dtu image size must be multiples of 32, got ", width, "x", height);
  FD_CHECK_ARG(num_sources >= 1, "dtu num_sources must be >= 1, got ", num_sources);
  FD_CHECK_ARG(light >= 0 && light <= 6, "dtu light must be in 0-6, got ", light);
}

DtuCamera read_dtu_camera(const std::string& path) {
  const auto lines = io::read_lines(path);
  std::vector<std::vector<double>> rows;
  std::vector<int> row_lines;
  int extrinsic_at = -1, intrinsic_at = -1;
  for (size_t i = 0; i < lines.size(); ++i) {
    const auto& l = lines[i];
    if (l.find("extrinsic") != std::string::npos) {
      extrinsic_at = static_cast<int>(rows.size());
      continue;
    }
    if (l.find("intrinsic") != std::string::npos) {
      intrinsic_at = static_cast<int>(rows.size());
      continue;
    }
    if (l.find_first_not_of(" \t") == std::string::npos) continue;
    rows.push_back(io::parse_numbers(l, path, static_cast<int>(i + 1)));
    row_lines.push_back(static_cast<int>(i + 1));
  }
  FD_CHECK_FILE(extrinsic_at == 0 && intrinsic_at == 4 && rows.size() >= 8, path,
                ": expected 'extrinsic' + 4 rows, 'intrinsic' + 3 rows, then 'depth_min depth_interval'");
  for (int r = 0; r < 4; ++r) {
    FD_CHECK_FILE(rows[r].size() == 4, path, ":", row_lines[r], ": extrinsic rows have 4 numbers, found ",
                  rows[r].size());
  }
  for (int r = 4; r < 7; ++r) {
    FD_CHECK_FILE(rows[r].size() == 3, path, ":", row_lines[r], ": intrinsic rows have 3 numbers, found ",
                  rows[r].size());
  }
  FD_CHECK_FILE(rows[7].size() >= 2, path, ":", row_lines[7], ": expected 'depth_min depth_interval'");
  DtuCamera cam;
  std::vector<double> e, k;
  for (int r = 0; r < 4; ++r) e.insert(e.end(), rows[r].begin(), rows[r].end());
  for (int r = 4; r < 7; ++r) k.insert(k.end(), rows[r].begin(), rows[r].end());
  cam.cam_from_world = torch::tensor(e, torch::kFloat64).view({4, 4});
  auto K3 = torch::tensor(k, torch::kFloat64).view({3, 3});
  cam.K = torch::eye(4, torch::kFloat64);
  // DTU's intrinsics are for 1/4 of the image resolution; MVSNet multiplies them by 4.
  cam.K.index_put_({torch::indexing::Slice(0, 2), torch::indexing::Slice(0, 3)},
                   K3.index({torch::indexing::Slice(0, 2)}) * 4.0);
  cam.depth_min = rows[7][0];
  cam.depth_interval = rows[7][1];
  FD_CHECK_FILE(cam.K[0][0].item<double>() > 0 && cam.depth_interval > 0, path,
                ": non-positive focal length or depth interval");
  return cam;
}

std::vector<std::vector<int>> read_dtu_pairs(const std::string& path) {
  const auto lines = io::read_lines(path);
  FD_CHECK_FILE(!lines.empty(), path, ": empty pair file");
  // Integers in [lo, hi) only: a huge or fractional number in the file must not reach a cast.
  auto is_index = [](double v, double lo, double hi) { return v >= lo && v < hi && v == std::floor(v); };
  constexpr double kMaxViews = 1e6;
  const auto count = io::parse_numbers(lines[0], path, 1);
  FD_CHECK_FILE(count.size() == 1 && is_index(count[0], 1, kMaxViews), path, ":1: expected the number of views");
  const int n = static_cast<int>(count[0]);
  FD_CHECK_FILE(lines.size() >= 1 + 2 * static_cast<size_t>(n), path, ": expected ", n, " views, file too short");
  std::vector<std::vector<int>> pairs(static_cast<size_t>(n));
  for (int i = 0; i < n; ++i) {
    const int line_ref = 2 + 2 * i, line_src = 3 + 2 * i;
    const auto ref = io::parse_numbers(lines[static_cast<size_t>(line_ref - 1)], path, line_ref);
    const auto src = io::parse_numbers(lines[static_cast<size_t>(line_src - 1)], path, line_src);
    FD_CHECK_FILE(ref.size() == 1 && is_index(ref[0], 0, n), path, ":", line_ref,
                  ": expected a view index in [0, ", n, ")");
    FD_CHECK_FILE(!src.empty() && is_index(src[0], 0, kMaxViews) &&
                      src.size() == 1 + 2 * static_cast<size_t>(src[0]),
                  path, ":", line_src, ": expected 'count view score ...'");
    auto& list = pairs[static_cast<size_t>(ref[0])];
    for (size_t j = 0; j < static_cast<size_t>(src[0]); ++j) {
      FD_CHECK_FILE(is_index(src[1 + 2 * j], 0, n), path, ":", line_src, ": source view ", src[1 + 2 * j],
                    " out of range [0, ", n, ")");
      list.push_back(static_cast<int>(src[1 + 2 * j]));
    }
  }
  return pairs;
}

namespace {

std::string scan_dir(const std::string& root, const char* kind, int scan) {
  return (fs::path(root) / kind / ("scan" + std::to_string(scan) + "_train")).string();
}

std::string image_path(const DtuOptions& o, int scan, int view) {
  char name[64];
  std::snprintf(name, sizeof(name), "rect_%03d_%d_r5000.png", view + 1, o.light);
  return (fs::path(scan_dir(o.root, "Rectified", scan)) / name).string();
}

std::string depth_path(const DtuOptions& o, int scan, int view) {
  char name[64];
  std::snprintf(name, sizeof(name), "depth_map_%04d.pfm", view);
  return (fs::path(scan_dir(o.root, "Depths", scan)) / name).string();
}

}  // namespace

DtuDataset::DtuDataset(const DtuOptions& options) : options_(options) {
  options_.Check();
  io::require_exists(options_.root, "DTU dataset root");
  pairs_ = read_dtu_pairs((fs::path(options_.root) / "Cameras" / "pair.txt").string());
  for (size_t v = 0; v < pairs_.size(); ++v) {
    char name[32];
    std::snprintf(name, sizeof(name), "%08zu_cam.txt", v);
    cameras_.push_back(read_dtu_camera((fs::path(options_.root) / "Cameras" / name).string()));
  }
  for (int scan : options_.scans) {
    for (size_t v = 0; v < pairs_.size(); ++v) {
      FD_CHECK_FILE(static_cast<int>(pairs_[v].size()) >= options_.num_sources, "view ", v, " of ",
                    options_.root, "/Cameras/pair.txt has ", pairs_[v].size(), " source views, ",
                    options_.num_sources, " needed");
      io::require_exists(image_path(options_, scan, static_cast<int>(v)), "DTU image");
      io::require_exists(depth_path(options_, scan, static_cast<int>(v)), "DTU depth map");
      // Headers up front: a bad or truncated depth map fails here with its path, not mid-run.
      const auto depth = io::read_pfm_info(depth_path(options_, scan, static_cast<int>(v)));
      FD_CHECK_FILE(depth.channels == 1, "DTU depth map ", depth_path(options_, scan, static_cast<int>(v)),
                    " must be a single-channel PFM ('Pf'), found 'PF'");
      items_.push_back({scan, static_cast<int>(v)});
    }
  }
}

Sample DtuDataset::get(size_t index) const {
  FD_CHECK_ARG(index < items_.size(), "sample index ", index, " out of range (", items_.size(), ")");
  const auto& item = items_[index];
  std::vector<int> views = {item.view};
  const auto& src = pairs_[static_cast<size_t>(item.view)];
  views.insert(views.end(), src.begin(), src.begin() + options_.num_sources);
  Sample s;
  s.sequence = "scan" + std::to_string(item.scan);
  s.frame = item.view;
  for (size_t i = 0; i < views.size(); ++i) {
    s.frame_ids.push_back(static_cast<int>(i));
    io::ImageSize size;
    s.images.push_back(io::read_rgb(image_path(options_, item.scan, views[i]), options_.height, options_.width, &size));
    s.poses.push_back(geometry::inverse_pose(cameras_[static_cast<size_t>(views[i])].cam_from_world));
    if (i == 0) {
      s.K = geometry::scale_intrinsics(cameras_[static_cast<size_t>(views[0])].K.to(torch::kFloat32), size.width,
                                       size.height, options_.width, options_.height);
    }
  }
  const auto depth_file = depth_path(options_, item.scan, item.view);
  s.depth = io::read_pfm(depth_file);
  FD_CHECK_FILE(s.depth.dim() == 2, depth_file, ": expected a single-channel depth PFM");
  s.depth = s.depth.unsqueeze(0);
  return s;
}

}  // namespace fd::data
