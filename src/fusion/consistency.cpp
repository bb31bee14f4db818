#include "fusiondepth/fusion/consistency.h"

#include <torch/torch.h>

#include <cmath>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/se3.h"

namespace fd::fusion {

namespace F = torch::nn::functional;

namespace {

void check_depth(const torch::Tensor& d, const char* name) {
  FD_CHECK_ARG(d.defined() && d.dim() == 4 && d.size(1) == 1, name, " must be [B,1,H,W], got ",
               d.defined() ? d.sizes() : c10::IntArrayRef{});
}

// Rays K^-1 (u, v, 1) of pixel coordinates [B,H,W,2] -> [B,3,N].
torch::Tensor rays(const torch::Tensor& pixels, const torch::Tensor& inv_K) {
  const auto b = pixels.size(0);
  auto p = pixels.reshape({b, -1, 2}).permute({0, 2, 1});
  auto hom = torch::cat({p, torch::ones({b, 1, p.size(2)}, p.options())}, 1);
  return torch::matmul(inv_K.slice(1, 0, 3).slice(2, 0, 3), hom);
}

}  // namespace

PairConsistency check_pair(const torch::Tensor& depth_t, const torch::Tensor& depth_s, const torch::Tensor& K,
                           const torch::Tensor& inv_K, const torch::Tensor& s_from_t) {
  check_depth(depth_t, "check_pair: depth_t");
  check_depth(depth_s, "check_pair: depth_s");
  FD_CHECK_ARG(depth_t.sizes() == depth_s.sizes(), "check_pair: depth_t ", depth_t.sizes(), " and depth_s ",
               depth_s.sizes(), " must have the same shape");
  const int64_t b = depth_t.size(0), h = depth_t.size(2), w = depth_t.size(3);
  const auto t_from_s = geometry::inverse_pose(s_from_t);
  // t -> s.
  const auto to_s = geometry::project(geometry::backproject(depth_t, inv_K), K, s_from_t, h, w);
  const auto grid = geometry::normalize_pixels(to_s.pixels, h, w, /*align_corners=*/false);
  const auto sample = F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kZeros).align_corners(false);
  const auto sampled = F::grid_sample(torch::cat({depth_s, (depth_s > 0).to(depth_s.dtype())}, 1), grid, sample);
  const auto d_s = sampled.slice(1, 0, 1);
  const auto support = sampled.slice(1, 1, 2);  // 1 where all four bilinear neighbours are valid
  // s -> t with the sampled source depth.
  const auto points_s = rays(to_s.pixels, inv_K) * d_s.reshape({b, 1, -1});
  const auto back = geometry::project(points_s, K, t_from_s, h, w);
  const auto base = geometry::pixel_grid(h, w, depth_t.options()).slice(0, 0, 2).t().reshape({1, h, w, 2});
  PairConsistency out;
  out.reprojection_error = (back.pixels - base).norm(2, -1).unsqueeze(1);
  out.depth_reprojected = back.depth;
  out.relative_depth_error = (back.depth - depth_t).abs() / depth_t.clamp_min(1e-12);
  out.valid = (depth_t > 0) & (to_s.depth > 1e-6) & (support > 0.999) & (back.depth > 1e-6) &
              torch::isfinite(out.reprojection_error) & torch::isfinite(out.relative_depth_error);
  return out;
}

torch::Tensor svo_inverse_depth_std(const torch::Tensor& depth, const torch::Tensor& inv_K,
                                    const torch::Tensor& baseline, double focal, double pixel_noise) {
  check_depth(depth, "svo_inverse_depth_std: depth");
  FD_CHECK_ARG(baseline.dim() == 2 && baseline.size(1) == 3 && baseline.size(0) == depth.size(0),
               "svo_inverse_depth_std: baseline must be [B,3], got ", baseline.sizes());
  FD_CHECK_ARG(focal > 0, "svo_inverse_depth_std: focal must be > 0, got ", focal);
  const int64_t b = depth.size(0), h = depth.size(2), w = depth.size(3);
  const auto grid = geometry::pixel_grid(h, w, depth.options()).slice(0, 0, 2).t().reshape({1, h, w, 2}).expand({b, h, w, 2});
  const auto r = rays(grid, inv_K);                 // [B,3,N], z component 1
  const auto ray_norm = r.norm(2, 1, true);         // [B,1,N] = 1 / cos(theta)
  const auto f_hat = r / ray_norm;
  const auto z_r = depth.reshape({b, 1, -1}) * ray_norm;  // ray length
  const auto t = baseline.to(depth.dtype()).unsqueeze(2);  // [B,3,1]
  const auto t_norm = t.norm(2, 1, true).clamp_min(1e-12);
  const double px_err = 2.0 * std::atan(pixel_noise / (2.0 * focal));
  const auto alpha = torch::acos(((f_hat * t).sum(1, true) / t_norm).clamp(-1.0, 1.0));
  const auto a = f_hat * z_r - t;
  const auto beta = torch::acos(((a * -t).sum(1, true) / (t_norm * a.norm(2, 1, true).clamp_min(1e-12))).clamp(-1.0, 1.0));
  const auto beta_plus = beta + px_err;
  const auto gamma_plus = M_PI - alpha - beta_plus;
  const auto z_plus = t_norm * torch::sin(beta_plus) / torch::sin(gamma_plus);
  // gamma+ <= 0: the error ray never meets the other ray (near the epipole): unbounded.
  const auto tau = torch::where(gamma_plus > 1e-9, z_plus - z_r, torch::full_like(z_r, INFINITY));
  const auto tau_inv = 0.5 * (1.0 / (z_r - tau).clamp_min(1e-7) - 1.0 / (z_r + tau));
  return (tau_inv * ray_norm).reshape({b, 1, h, w});
}

Observation check_consistency(const torch::Tensor& depth_t, const std::vector<torch::Tensor>& depth_sources,
                              const torch::Tensor& K, const torch::Tensor& inv_K,
                              const std::vector<torch::Tensor>& s_from_t, const ConsistencyOptions& options) {
  options.Check();
  check_depth(depth_t, "check_consistency: depth_t");
  FD_CHECK_ARG(!depth_sources.empty() && depth_sources.size() == s_from_t.size(),
               "check_consistency: need one pose per source depth, got ", depth_sources.size(), " depths and ",
               s_from_t.size(), " poses");
  const double focal = K.select(1, 0).select(1, 0).mean().item<double>();
  const auto inv_t = 1.0 / depth_t.clamp_min(1e-12);
  auto sum_inv = inv_t.clone();
  auto count = torch::zeros_like(depth_t, depth_t.options().dtype(torch::kLong));
  auto sum_tau2_svo = torch::zeros_like(depth_t);   // sum of tau_svo^2 (1 + E_dist^2)
  auto sum_rel2 = torch::zeros_like(depth_t);       // sum of E_diff^2
  for (size_t i = 0; i < depth_sources.size(); ++i) {
    const auto pc = check_pair(depth_t, depth_sources[i], K, inv_K, s_from_t[i]);
    const auto agree = pc.valid & (pc.reprojection_error < options.max_reprojection_error) &
                       (pc.relative_depth_error < options.max_relative_depth_error);
    const auto baseline = geometry::inverse_pose(s_from_t[i]).slice(1, 0, 3).select(2, 3);  // s's centre in t
    const auto svo = svo_inverse_depth_std(depth_t, inv_K, baseline, focal, options.pixel_noise);
    const auto fa = agree.to(depth_t.dtype());
    sum_inv = sum_inv + fa * torch::where(agree, 1.0 / pc.depth_reprojected.clamp_min(1e-12), torch::zeros_like(inv_t));
    const auto e2 = torch::where(agree, pc.reprojection_error * pc.reprojection_error, torch::zeros_like(inv_t));
    sum_tau2_svo = sum_tau2_svo + fa * torch::where(agree, svo * svo, torch::zeros_like(inv_t)) * (1.0 + e2);
    sum_rel2 = sum_rel2 + fa * torch::where(agree, pc.relative_depth_error * pc.relative_depth_error,
                                            torch::zeros_like(inv_t));
    count = count + agree.to(torch::kLong);
  }
  Observation o;
  o.num_consistent = count;
  const auto n = count.to(depth_t.dtype());
  const auto x = sum_inv / (n + 1.0);
  const auto nn = n.clamp_min(1.0);
  const auto tau2 = sum_tau2_svo / nn + sum_rel2 / nn * x * x;
  // An observation whose standard deviation reaches its own value (rays near the epipole of a
  // forward motion) carries no information.
  o.valid = (count >= options.min_consistent_views) & torch::isfinite(tau2) & (tau2 > 0) & (tau2 < x * x);
  o.inv_depth = torch::where(o.valid, x, torch::zeros_like(x));
  o.tau2 = torch::where(o.valid, tau2, torch::ones_like(tau2));
  return o;
}

}  // namespace fd::fusion
