// Fused CPU kernel of the photometric error (internal to the library; see
// fusiondepth/losses/photometric.h for the operator's definition).
#pragma once

#include <torch/types.h>

namespace fd::losses::detail {

// True when photometric_error_cpu can take these inputs: CPU, float32 or float64, one dtype,
// [B,C,H,W] with H, W >= 2.
bool photometric_cpu_supports(const torch::Tensor& pred, const torch::Tensor& target);

// alpha * mean_c((1 - SSIM) / 2 clamped to [0,1]) + (1 - alpha) * mean_c |pred - target| in one
// pass over the images, with its own backward (an autograd Function: gradients flow to pred and
// target as they require). Same values as the tensor-op composition up to float rounding.
torch::Tensor photometric_error_cpu(const torch::Tensor& pred, const torch::Tensor& target, double alpha);

}  // namespace fd::losses::detail
