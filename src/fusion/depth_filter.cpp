#include "fusiondepth/fusion/depth_filter.h"

#include <torch/torch.h>

#include <ATen/Parallel.h>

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

namespace {

void check_update_inputs(const DepthFilterState& s, const torch::Tensor& x, const torch::Tensor& tau2,
                         const torch::Tensor& valid) {
  FD_CHECK_ARG(s.mu.defined(), "update_depth_filter: the state is not initialised");
  check_map(x, "update_depth_filter: x", s.mu);
  check_map(tau2, "update_depth_filter: tau2", s.mu);
  check_map(valid, "update_depth_filter: valid", s.mu);
  for (const auto* t : {&s.sigma2, &s.a, &s.b, &s.z_min, &s.z_max}) check_map(*t, "update_depth_filter: state", s.mu);
}

// One pixel of the update in double precision; false (state untouched) when it is not finite.
inline bool update_pixel(float& mu_f, float& sigma2_f, float& a_f, float& b_f, double z_range, double x,
                         double tau2) {
  const double mu = mu_f, sigma2 = sigma2_f, a = a_f, b = b_f;
  const double s2 = 1.0 / (1.0 / sigma2 + 1.0 / tau2);
  const double m = s2 * (mu / sigma2 + x / tau2);
  const double var = sigma2 + tau2;
  const double d = x - mu;
  const double ab = a + b;
  double c1 = a / ab * std::exp(-0.5 * d * d / var) / std::sqrt(2.0 * M_PI * var);
  double c2 = b / ab / z_range;
  const double norm = c1 + c2;
  c1 /= norm;
  c2 /= norm;
  const double f = c1 * (a + 1.0) / (ab + 1.0) + c2 * a / (ab + 1.0);
  const double e = c1 * (a + 1.0) * (a + 2.0) / ((ab + 1.0) * (ab + 2.0)) + c2 * a * (a + 1.0) / ((ab + 1.0) * (ab + 2.0));
  const double mu_new = c1 * m + c2 * mu;
  const double dm = m - mu_new, dmu = mu - mu_new;
  const double sigma2_new = c1 * (s2 + dm * dm) + c2 * (sigma2 + dmu * dmu);
  const double a_new = (e - f) / (f - e / f);
  const double b_new = a_new * (1.0 - f) / f;
  if (!(std::isfinite(mu_new) && std::isfinite(sigma2_new) && std::isfinite(a_new) && std::isfinite(b_new) &&
        sigma2_new > 0 && a_new > 0 && b_new > 0)) {
    return false;
  }
  mu_f = static_cast<float>(mu_new);
  sigma2_f = static_cast<float>(sigma2_new);
  a_f = static_cast<float>(a_new);
  b_f = static_cast<float>(b_new);
  return std::isfinite(mu_f) && std::isfinite(sigma2_f) && sigma2_f > 0 && a_f > 0 && b_f > 0;
}

bool cpu_float(const torch::Tensor& t) { return t.device().is_cpu() && t.scalar_type() == torch::kFloat32; }

}  // namespace

torch::Tensor update_depth_filter_masked(DepthFilterState& s, const torch::Tensor& x, const torch::Tensor& tau2,
                                         const torch::Tensor& valid) {
  check_update_inputs(s, x, tau2, valid);
  const bool cpu = cpu_float(s.mu) && cpu_float(s.sigma2) && cpu_float(s.a) && cpu_float(s.b) &&
                   cpu_float(s.z_min) && cpu_float(s.z_max) && x.device().is_cpu() && tau2.device().is_cpu() &&
                   valid.device().is_cpu();
  if (!cpu) {
    // Elsewhere (CUDA) the tensor version, in double as the CPU kernel computes, each state
    // rounded back to its own dtype after the update as the kernel does.
    const auto f64 = [](const torch::Tensor& t) { return t.to(torch::kFloat64); };
    DepthFilterState d{f64(s.mu), f64(s.sigma2), f64(s.a), f64(s.b), f64(s.z_min), f64(s.z_max)};
    // x and tau2 in the state's precision, as the kernel reads them.
    const auto in = [&](const torch::Tensor& t) { return f64(t.to(s.mu.scalar_type())); };
    auto ok = detail::update_depth_filter_tensor(d, in(x), in(tau2), valid);
    // As the kernel: an update whose rounded state is not finite or not positive is not taken.
    const auto mu = d.mu.to(s.mu.scalar_type()), sigma2 = d.sigma2.to(s.sigma2.scalar_type());
    const auto a = d.a.to(s.a.scalar_type()), b = d.b.to(s.b.scalar_type());
    ok = ok & torch::isfinite(mu) & torch::isfinite(sigma2) & (sigma2 > 0) & (a > 0) & (b > 0);
    s.mu = torch::where(ok, mu, s.mu);
    s.sigma2 = torch::where(ok, sigma2, s.sigma2);
    s.a = torch::where(ok, a, s.a);
    s.b = torch::where(ok, b, s.b);
    return ok;
  }
  // New tensors (the state's tensors may be shared with the caller, as with torch::where).
  auto mu = s.mu.contiguous().clone(), sigma2 = s.sigma2.contiguous().clone();
  auto a = s.a.contiguous().clone(), b = s.b.contiguous().clone();
  const auto zmin = s.z_min.contiguous(), zmax = s.z_max.contiguous();
  const auto xs = x.to(torch::kFloat32).contiguous(), ts = tau2.to(torch::kFloat32).contiguous();
  const auto vs = valid.to(torch::kBool).contiguous();
  auto ok = torch::zeros_like(vs);
  float* pmu = mu.data_ptr<float>();
  float* ps2 = sigma2.data_ptr<float>();
  float* pa = a.data_ptr<float>();
  float* pb = b.data_ptr<float>();
  const float* plo = zmin.data_ptr<float>();
  const float* phi = zmax.data_ptr<float>();
  const float* px = xs.data_ptr<float>();
  const float* pt = ts.data_ptr<float>();
  const bool* pv = vs.data_ptr<bool>();
  bool* pok = ok.data_ptr<bool>();
  at::parallel_for(0, mu.numel(), 4096, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      if (!pv[i]) continue;
      float m = pmu[i], v = ps2[i], aa = pa[i], bb = pb[i];
      if (update_pixel(m, v, aa, bb, static_cast<double>(phi[i]) - plo[i], px[i], pt[i])) {
        pmu[i] = m;
        ps2[i] = v;
        pa[i] = aa;
        pb[i] = bb;
        pok[i] = true;
      }
    }
  });
  s.mu = mu;
  s.sigma2 = sigma2;
  s.a = a;
  s.b = b;
  return ok;
}

torch::Tensor detail::update_depth_filter_tensor(DepthFilterState& s, const torch::Tensor& x, const torch::Tensor& tau2,
                                                 const torch::Tensor& valid) {
  check_update_inputs(s, x, tau2, valid);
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
