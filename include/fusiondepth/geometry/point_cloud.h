// A point cloud: positions and optional colours (what geometry::VoxelGrid returns and
// io::write_ply / io::read_ply write and read, as io::PointCloud).
#pragma once

#include <torch/types.h>

namespace fd::geometry {

struct PointCloud {
  torch::Tensor points;  // [N,3] float32, metres
  torch::Tensor colors;  // [N,3] uint8, or undefined
};

}  // namespace fd::geometry
