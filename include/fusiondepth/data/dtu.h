// The DTU training layout that MVSNet-style training reads (and `make_synthetic --preset indoor
// --format dtu` writes): Cameras/NNNNNNNN_cam.txt (extrinsic = cam_from_world 4x4, intrinsic 3x3
// at 1/4 of the image resolution, "depth_min depth_interval"), Cameras/pair.txt (per reference
// view its source views by score), Rectified/scanN_train/rect_VVV_L_r5000.png (VVV = view + 1,
// L = light) and Depths/scanN_train/depth_map_VVVV.pfm (depth in metres).
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

#include "fusiondepth/data/dataset.h"

namespace fd::data {

struct DtuOptions {
  // Dataset root (holds Cameras/, Rectified/, Depths/).
  std::string root;
  // Scan numbers as in "scanN_train".
  std::vector<int> scans = {1};
  // Network input resolution; images are resized and K scaled with them.
  int height = 128;
  int width = 160;
  // Source views per sample (the best-scored ones of pair.txt).
  int num_sources = 2;
  // Lighting index L of rect_VVV_L_r5000.png (0-6).
  int light = 3;

  void Check() const;
};

struct DtuCamera {
  torch::Tensor cam_from_world;  // [4,4] float64
  torch::Tensor K;               // [4,4] float64 at the full image resolution (file K * 4)
  double depth_min = 0, depth_interval = 0;
};

// Parses a DTU cam file; a malformed file is a FileError naming it and what was expected.
DtuCamera read_dtu_camera(const std::string& path);

// pair.txt: for each reference view, its source views (best first).
std::vector<std::vector<int>> read_dtu_pairs(const std::string& path);

// Samples have frame_ids {0, 1, .., num_sources}: slot 0 is the reference view, then its sources;
// poses are world_from_cam; depth is the reference view's GT depth [1,H0,W0].
class DtuDataset : public Dataset {
 public:
  explicit DtuDataset(const DtuOptions& options);
  size_t size() const override { return items_.size(); }
  Sample get(size_t index) const override;
  const std::vector<DtuCamera>& cameras() const { return cameras_; }

 private:
  struct Item {
    int scan;
    int view;
  };
  DtuOptions options_;
  std::vector<DtuCamera> cameras_;
  std::vector<std::vector<int>> pairs_;
  std::vector<Item> items_;
};

}  // namespace fd::data
