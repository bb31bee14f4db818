// Pinhole intrinsics as [4,4] (or batched [B,4,4]) float tensors in pixels.
//
// Pixel convention (used everywhere in the project): integer pixel coordinates are pixel centres,
// i.e. pixel (u, v) covers [u-0.5, u+0.5] x [v-0.5, v+0.5]. This matches KITTI's calibration and
// OpenCV's resize, and `grid_sample(..., align_corners=false)` with the normalisation in
// projection.h.
#pragma once

#include <torch/types.h>

namespace fd::geometry {

// [4,4] float32 K = [[fx,0,cx,0],[0,fy,cy,0],[0,0,1,0],[0,0,0,1]].
torch::Tensor make_intrinsics(double fx, double fy, double cx, double cy);

// K for an image resized from (from_width, from_height) to (to_width, to_height), exact under the
// pixel-centre convention: f' = f*s, c' = (c + 0.5)*s - 0.5. K: [4,4] or [B,4,4].
torch::Tensor scale_intrinsics(const torch::Tensor& K, int from_width, int from_height,
                               int to_width, int to_height);

// Monodepth2's fixed KITTI intrinsics [[0.58,0,0.5],[0,1.92,0.5]] times (W, H), as monodepth2
// defines them (a convention, not a calibration).
torch::Tensor monodepth2_kitti_intrinsics(int width, int height);

// K of the horizontally mirrored image of the given width: cx' = W - 1 - cx. [4,4] or [B,4,4].
torch::Tensor flip_intrinsics(const torch::Tensor& K, int width);

}  // namespace fd::geometry
