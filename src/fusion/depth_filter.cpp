#include "fusiondepth/fusion/depth_filter.h"

#include <torch/torch.h>

#include <cmath>

#include "fusiondepth/core/check.h"

namespace fd::fusion {

namespace {

void check_map(const torch::Tensor& t, const char* name, const torch::Tensor& like) {
  FD_CHECK_ARG(t.defined(), name, " is undefined");
  FD_CHECK_ARG(t.sizes() == like.sizes(), name, " must have the shape of the filter state ", like.sizes(),
               ", got ", t.sizes());
}

}  // namespace

DepthFilterState init_depth_filter(const torch::Tensor& depth, const torch::Tensor& inv_depth_std,
                                   const DepthFilterOptions& options) {
  options.Check();
  FD_CHECK_ARG(depth.defined() && depth.dim() == 4 && depth.size(1) == 1, "init_depth_filter: depth must be [B,1,H,W], got ",
               depth.defined() ? depth.sizes() : c10::IntArrayRef{});
  check_map(inv_depth_std, "init_depth_filter: inv_depth_std", depth);
  DepthFilterState s;
  s.mu = 1.0 / depth.clamp_min(1e-12);
  const auto sigma = inv_depth_std.clamp_min(options.min_sigma);
  s.sigma2 = sigma * sigma;
  s.a = torch::full_like(s.mu, options.a0);
  s.b = torch::full_like(s.mu, options.b0);
  s.z_max = s.mu + options.outlier_range_sigmas * sigma;
  s.z_min = (s.mu - options.outlier_range_sigmas * sigma).clamp_min(options.min_inv_depth);
  return s;
}

torch::Tensor update_depth_filter_masked(DepthFilterState& s, const torch::Tensor& x, const torch::Tensor& tau2,
                                         const torch::Tensor& valid) {
  FD_CHECK_ARG(s.mu.defined(), "update_depth_filter: the state is not initialised");
  check_map(x, "update_depth_filter: x", s.mu);
  check_map(tau2, "update_depth_filter: tau2", s.mu);
  check_map(valid, "update_depth_filter: valid", s.mu);
  const auto& mu = s.mu;
  const auto& sigma2 = s.sigma2;
  const auto& a = s.a;
  const auto& b = s.b;
  const auto s2 = 1.0 / (1.0 / sigma2 + 1.0 / tau2);
  const auto m = s2 * (mu / sigma2 + x / tau2);
  const auto var = sigma2 + tau2;
  const auto d = x - mu;
  const auto ab = a + b;
  auto c1 = a / ab * torch::exp(-0.5 * d * d / var) / torch::sqrt(2.0 * M_PI * var);
  auto c2 = b / ab / (s.z_max - s.z_min);
  const auto norm = c1 + c2;
  c1 = c1 / norm;
  c2 = c2 / norm;
  const auto f = c1 * (a + 1.0) / (ab + 1.0) + c2 * a / (ab + 1.0);
  const auto e = c1 * (a + 1.0) * (a + 2.0) / ((ab + 1.0) * (ab + 2.0)) + c2 * a * (a + 1.0) / ((ab + 1.0) * (ab + 2.0));
  const auto mu_new = c1 * m + c2 * mu;
  // C1 (s2 + m^2) + C2 (sigma2 + mu^2) - mu'^2, written as the variance of the two-component
  // mixture around mu' (the same number without the cancellation of the raw second moment).
  const auto dm = m - mu_new;
  const auto dmu = mu - mu_new;
  const auto sigma2_new = c1 * (s2 + dm * dm) + c2 * (sigma2 + dmu * dmu);
  const auto a_new = (e - f) / (f - e / f);
  const auto b_new = a_new * (1.0 - f) / f;
  const auto ok = valid.to(torch::kBool) & torch::isfinite(mu_new) & torch::isfinite(sigma2_new) &
                  torch::isfinite(a_new) & torch::isfinite(b_new) & (sigma2_new > 0) & (a_new > 0) & (b_new > 0);
  s.mu = torch::where(ok, mu_new, mu);
  s.sigma2 = torch::where(ok, sigma2_new, sigma2);
  s.a = torch::where(ok, a_new, a);
  s.b = torch::where(ok, b_new, b);
  return ok;
}

void update_depth_filter(DepthFilterState& state, const torch::Tensor& x, const torch::Tensor& tau2,
                         const torch::Tensor& valid) {
  update_depth_filter_masked(state, x, tau2, valid);
}

torch::Tensor inlier_ratio(const DepthFilterState& state) { return state.a / (state.a + state.b); }

}  // namespace fd::fusion
