// The per-pixel Bayesian depth filter of FusionDepth (paper eqs. 7-10; Vogiatzis & Hernandez 2011,
// SVO): a Gaussian N(mu, sigma2) on inverse depth times a Beta(a, b) on the inlier ratio, with
// outliers uniform on [z_min, z_max]. Vectorised over [B,1,H,W] tensors.
#pragma once

#include <torch/types.h>

#include "fusiondepth/fusion/options.h"

namespace fd::fusion {

struct DepthFilterState {
  torch::Tensor mu;      // [B,1,H,W] inverse depth (1/m)
  torch::Tensor sigma2;  // [B,1,H,W] its variance (1/m^2)
  torch::Tensor a, b;    // [B,1,H,W] Beta parameters of the inlier ratio
  torch::Tensor z_min, z_max;  // [B,1,H,W] range of the uniform outlier density (inverse depth)
};

// Paper eq. 10 from the DepthNet: mu0 = 1/depth, sigma0 = max(inv_depth_std, min_sigma),
// z_max = mu0 + k sigma0, z_min = max(mu0 - k sigma0, min_inv_depth) (k = outlier_range_sigmas),
// a = a0, b = b0. depth [B,1,H,W] metres (> 0), inv_depth_std the same shape (1/m).
DepthFilterState init_depth_filter(const torch::Tensor& depth, const torch::Tensor& inv_depth_std,
                                   const DepthFilterOptions& options);

// One update with observations x (inverse depth) of variance tau2 where `valid` (bool) is set:
//   s2 = 1/(1/sigma2 + 1/tau2), m = s2 (mu/sigma2 + x/tau2),
//   C1 ~ a/(a+b) N(x; mu, sigma2 + tau2), C2 ~ b/(a+b) / (z_max - z_min), normalised,
//   mu' = C1 m + C2 mu, sigma2' = C1 (s2 + m^2) + C2 (sigma2 + mu^2) - mu'^2,
//   a', b' from the first two moments f, e of the inlier ratio.
// The variance subtracts the *new* mean mu'^2 (SVO's code, exact moment matching of the
// two-component posterior); the paper's eq. 9 prints mu_{t-1}^2, a typo. Pixels whose update is
// not finite (or gives sigma2' <= 0, a' <= 0 or b' <= 0) keep their state.
// Returns the mask [B,1,H,W] of the pixels updated.
torch::Tensor update_depth_filter_masked(DepthFilterState& state, const torch::Tensor& x,
                                         const torch::Tensor& tau2, const torch::Tensor& valid);

// DESIGN.md's entry point: update_depth_filter_masked without the returned mask.
void update_depth_filter(DepthFilterState& state, const torch::Tensor& x, const torch::Tensor& tau2,
                         const torch::Tensor& valid);

namespace detail {
// update_depth_filter_masked with tensor operations (any device; the reference of the per-pixel
// CPU kernel used for float32 CPU states).
torch::Tensor update_depth_filter_tensor(DepthFilterState& state, const torch::Tensor& x, const torch::Tensor& tau2,
                                         const torch::Tensor& valid);
}  // namespace detail

// Inlier ratio a / (a + b).
torch::Tensor inlier_ratio(const DepthFilterState& state);

}  // namespace fd::fusion
