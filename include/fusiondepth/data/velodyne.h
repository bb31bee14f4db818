// Velodyne scans and ground-truth depth maps from them (Monodepth2's generate_depth_map).
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

#include "fusiondepth/data/kitti_odometry.h"

namespace fd::data {

// [N,4] float32 (x, y, z, reflectance) in the velodyne frame. A file whose size is not a multiple
// of 16 bytes is reported as truncated, naming it.
torch::Tensor read_velodyne(const std::string& path);

// Writes a scan [N,4] float32.
void write_velodyne(const std::string& path, const torch::Tensor& points);

// Projects the scan with P2 * Tr into an image of (height, width) = the camera's native size:
// drops points behind the camera (x_velo < 0, as Monodepth2 does, and depth <= 0), rounds the
// pixel coordinates, drops points out of bounds and keeps the minimum depth per pixel.
// Pixel (u, v) is the one whose centre is nearest (integer coordinates are pixel centres).
// monodepth2_shift = true reproduces Monodepth2's generate_depth_map exactly, which subtracts 1
// from the rounded coordinates (a leftover of KITTI's 1-based MATLAB devkit): use it to compare
// with numbers computed on Monodepth2's ground truth.
// Returns [H,W] float32 metres, 0 where no point landed.
torch::Tensor velodyne_to_depth(const torch::Tensor& points, const Calibration& calib, int height,
                                int width, bool monodepth2_shift = false);

struct VelodyneToDepthOptions {
  // Output folder inside each sequence.
  std::string out_dir = "depth_2";
  // Replace existing depth maps (otherwise existing files are an error).
  bool overwrite = false;
  // Monodepth2's one-pixel shift (see velodyne_to_depth).
  bool monodepth2_shift = false;
};

// Writes ROOT/sequences/SS/<out_dir>/NNNNNN.png for every scan of the sequences. Returns the
// number of maps written.
int64_t convert_velodyne(const std::string& root, const std::vector<std::string>& sequences,
                         const VelodyneToDepthOptions& options);

}  // namespace fd::data
