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

// The depth-independent part of a warp, for warping one source at several depths (Monodepth2's
// scales): rays = N P_3x3 K_tgt^-1 (u, v, 1) and offset = N (P_t + eps e_z), P = K_src src_from_tgt
// and N the map from source pixels to grid_sample's [-1,1] (align_corners = false), so that
// grid(D) = q.xy / q.z with q = rays D + offset: warp_to_target's grid, with its eps, in two
// element-wise operations per depth instead of two matrix products and the normalisation.
struct WarpRays {
  torch::Tensor rays;    // [B,3,H*W]
  torch::Tensor offset;  // [B,3,1]
  int64_t height = 0, width = 0;  // target resolution (the depth's)
};
WarpRays warp_rays(const torch::Tensor& inv_K_tgt, const torch::Tensor& K_src,
                   const torch::Tensor& src_from_tgt, int64_t height, int64_t width,
                   int64_t source_height, int64_t source_width, double eps = 1e-7);

// grid_sample's grid [B,H,W,2] for depth [B,1,H,W]: q.xy / q.z. On CPU in float32/float64 one
// fused kernel each way (an autograd function); elsewhere, and in warp_grid_composite, the
// tensor-op composition.
torch::Tensor warp_grid(const torch::Tensor& depth, const WarpRays& rays);
torch::Tensor warp_grid_composite(const torch::Tensor& depth, const WarpRays& rays);

// warp_to_target(source, depth, ...).image with rays from warp_rays (border padding, no
// validity mask): differentiable in depth and, through the rays, in the pose.
torch::Tensor warp_with_rays(const torch::Tensor& source, const torch::Tensor& depth,
                             const WarpRays& rays);

}  // namespace fd::geometry
