// The uncertainty term of stage 2's loss (paper eq. 11): the DepthNet's inverse depth against the
// fused target, as a Laplacian negative log-likelihood with the DepthNet's own uncertainty.
#pragma once

#include <torch/types.h>

#include <vector>

namespace fd::losses {

// mean over scales s of mean over the masked pixels of |target - x_s| / sigma_s + log sigma_s,
// sigma_s = exp(log_var_s / 2): eq. 11's |1/D^r - 1/D_t| / sigma_t + log sigma_t (L_total adds
// L_mono). target: [B,1,H,W] the fused inverse depth 1/D^r (1/m; treated as a constant); mask:
// [B,1,H,W] the pixels the filter refined (bool or 0/1); inv_depth and log_var: per scale
// [B,1,h_s,w_s], the DepthNet's inverse depth x_s (1/m) and the log-variance of its uncertainty
// head, upsampled bilinearly to H x W (the DepthNet's inverse depth is affine in its disparity, so
// this equals upsampling the disparity first). Returns a scalar: 0 (with no gradient path cut)
// when the mask is empty.
torch::Tensor fused_depth_nll(const torch::Tensor& target, const torch::Tensor& mask,
                              const std::vector<torch::Tensor>& inv_depth, const std::vector<torch::Tensor>& log_var);

}  // namespace fd::losses
