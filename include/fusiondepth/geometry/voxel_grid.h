// A sparse voxel grid that averages coloured points: it keeps a long drive's fused point cloud to
// one point per occupied voxel (the mean position and colour of the points that fell into it).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <unordered_map>

#include "fusiondepth/geometry/point_cloud.h"

namespace fd::geometry {

class VoxelGrid {
 public:
  // voxel_size in metres (> 0).
  explicit VoxelGrid(double voxel_size);

  // points [N,3] (metres, any float type), colors [N,3] float in [0,1] or uint8, or undefined.
  // Non-finite points are ignored; so are points beyond +-2^20 voxels from the origin.
  void add(const torch::Tensor& points, const torch::Tensor& colors = {});

  int64_t size() const { return static_cast<int64_t>(cells_.size()); }  // occupied voxels
  int64_t points_added() const { return added_; }

  // One point per voxel: the mean position (float32) and mean colour (uint8, when colours were
  // given), in the order the voxels were first hit.
  PointCloud cloud() const;

 private:
  struct Cell {
    double x = 0, y = 0, z = 0, r = 0, g = 0, b = 0;
    int64_t n = 0;
    int64_t order = 0;
  };
  double voxel_size_;
  bool colored_ = false;
  int64_t added_ = 0;
  std::unordered_map<uint64_t, Cell> cells_;
};

}  // namespace fd::geometry
