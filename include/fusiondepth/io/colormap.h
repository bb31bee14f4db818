// Perceptual colour maps (matplotlib's magma and viridis, sampled at 33 points and interpolated
// linearly) for depth and uncertainty images people look at.
#pragma once

#include <torch/types.h>

#include <string>

namespace fd::io {

enum class Colormap { kMagma, kViridis };

// value [H,W] -> float RGB [3,H,W] in [0,1], mapping [vmin, vmax] linearly onto the map (clamped).
// Non-finite values are drawn black.
torch::Tensor apply_colormap(const torch::Tensor& value, double vmin, double vmax,
                             Colormap map = Colormap::kMagma);

// Depth [H,W] (metres, <= 0 invalid) -> RGB [3,H,W]: inverse depth normalised by its 95th
// percentile (Monodepth2's visualisation), or by max_inv_depth when > 0 (to draw several maps on
// one scale), magma; near = bright. Invalid pixels are black.
torch::Tensor colorize_depth(const torch::Tensor& depth, double max_inv_depth = 0.0);

// The 95th percentile of the valid inverse depth (the scale colorize_depth uses by default).
double inverse_depth_scale(const torch::Tensor& depth);

// Writes colorize_depth(depth) as PNG.
void write_depth_preview(const std::string& path, const torch::Tensor& depth);

}  // namespace fd::io
