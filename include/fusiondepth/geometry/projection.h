// Backprojection, projection and image warping with `grid_sample`.
#pragma once

#include <torch/types.h>

#include <string>

namespace fd::geometry {

// Homogeneous pixel coordinates [3, H*W] (rows x, y, 1), row-major over (v, u), float32.
torch::Tensor pixel_grid(int64_t height, int64_t width, const torch::TensorOptions& options = {});

// Camera points [B,3,H*W] from depth [B,1,H,W] (metres) and inverse intrinsics [B,4,4]:
// X = D * K^-1 * (u, v, 1).
torch::Tensor backproject(const torch::Tensor& depth, const torch::Tensor& inv_K);

struct Projection {
  torch::Tensor pixels;  // [B,H,W,2] pixel coordinates (x, y) in the target camera
  torch::Tensor depth;   // [B,1,H,W] z of the transformed points (metres)
};

// Projects camera points [B,3,N] (N = H*W) through T (target_from_points, [B,4,4]) and K
// ([B,4,4]): p = K * (R X + t), pixels = p.xy / (p.z + eps).
Projection project(const torch::Tensor& points, const torch::Tensor& K, const torch::Tensor& T,
                   int64_t height, int64_t width, double eps = 1e-7);

// Pixel coordinates [..,2] -> grid_sample coordinates in [-1,1] for an image of (height, width),
// consistent with the align_corners flag passed to grid_sample:
//   align_corners = true:  x_n = 2 x / (W - 1) - 1
//   align_corners = false: x_n = (2 x + 1) / W - 1   (pixel centres at integers; project default)
torch::Tensor normalize_pixels(const torch::Tensor& pixels, int64_t height, int64_t width,
                               bool align_corners = false);

struct WarpResult {
  torch::Tensor image;   // [B,C,H,W] source sampled at the projected target pixels
  torch::Tensor valid;   // [B,1,H,W] bool: projection lands inside the source and in front of it
  torch::Tensor pixels;  // [B,H,W,2] source pixel coordinates of each target pixel
};

// Warps `source` [B,C,Hs,Ws] into the target view given target depth [B,1,H,W], the target's
// inverse intrinsics and the source intrinsics ([B,4,4], at their own resolutions), and
// src_from_tgt [B,4,4]. Bilinear, border padding (Monodepth2) or "zeros".
WarpResult warp_to_target(const torch::Tensor& source, const torch::Tensor& depth,
                          const torch::Tensor& inv_K_tgt, const torch::Tensor& K_src,
                          const torch::Tensor& src_from_tgt, const std::string& padding = "border");

}  // namespace fd::geometry
