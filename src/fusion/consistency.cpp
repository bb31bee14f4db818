#include "fusiondepth/fusion/consistency.h"

#include <torch/torch.h>

#include <ATen/Parallel.h>

#include <algorithm>
#include <array>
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

namespace {

struct Mat3 {
  double m[9];
  void apply(const double in[3], double out[3]) const {
    for (int r = 0; r < 3; ++r) out[r] = m[3 * r] * in[0] + m[3 * r + 1] * in[1] + m[3 * r + 2] * in[2];
  }
};

Mat3 top_left(const torch::Tensor& T) {  // [4,4] -> 3x3 (double)
  const auto c = T.to(torch::kCPU, torch::kFloat64).contiguous();
  const double* p = c.data_ptr<double>();
  Mat3 m;
  for (int r = 0; r < 3; ++r) {
    for (int k = 0; k < 3; ++k) m.m[3 * r + k] = p[4 * r + k];
  }
  return m;
}

std::array<double, 3> column3(const torch::Tensor& T) {
  const auto c = T.to(torch::kCPU, torch::kFloat64).contiguous();
  const double* p = c.data_ptr<double>();
  return {p[3], p[7], p[11]};
}

// The fused per-pixel kernel: the same arithmetic as the tensor version, in double precision,
// with SVO's angles through their sines and cosines (no trigonometric calls).
Observation check_consistency_cpu(const torch::Tensor& depth_t, const std::vector<torch::Tensor>& depth_sources,
                                  const torch::Tensor& K, const torch::Tensor& inv_K,
                                  const std::vector<torch::Tensor>& s_from_t, const ConsistencyOptions& o) {
  const int64_t B = depth_t.size(0), H = depth_t.size(2), W = depth_t.size(3);
  const size_t S = depth_sources.size();
  const auto dt = depth_t.contiguous();
  std::vector<torch::Tensor> ds;
  for (const auto& d : depth_sources) ds.push_back(d.contiguous());
  Observation out;
  out.inv_depth = torch::zeros_like(dt);
  out.tau2 = torch::ones_like(dt);
  out.valid = torch::zeros_like(dt, dt.options().dtype(torch::kBool));
  out.num_consistent = torch::zeros_like(dt, dt.options().dtype(torch::kLong));
  const double focal = K.select(1, 0).select(1, 0).mean().item<double>();
  const double px_err = 2.0 * std::atan(o.pixel_noise / (2.0 * focal));
  const double cd = std::cos(px_err), sd = std::sin(px_err);
  for (int64_t b = 0; b < B; ++b) {
    const Mat3 k = top_left(K[b]), ki = top_left(inv_K[b]);
    std::vector<Mat3> R(S), Rb(S);
    std::vector<std::array<double, 3>> t(S), tb(S);
    for (size_t i = 0; i < S; ++i) {
      R[i] = top_left(s_from_t[i][b]);
      t[i] = column3(s_from_t[i][b]);
      const auto back = geometry::inverse_pose(s_from_t[i][b].to(torch::kFloat64));
      Rb[i] = top_left(back);
      tb[i] = column3(back);  // also the centre of s in t's frame
    }
    const float* pd = dt.data_ptr<float>() + b * H * W;
    std::vector<const float*> ps(S);
    for (size_t i = 0; i < S; ++i) ps[i] = ds[i].data_ptr<float>() + b * H * W;
    float* px = out.inv_depth.data_ptr<float>() + b * H * W;
    float* ptau = out.tau2.data_ptr<float>() + b * H * W;
    bool* pvalid = out.valid.data_ptr<bool>() + b * H * W;
    int64_t* pcount = out.num_consistent.data_ptr<int64_t>() + b * H * W;
    at::parallel_for(0, H, 8, [&](int64_t row_begin, int64_t row_end) {
      for (int64_t v = row_begin; v < row_end; ++v) {
        for (int64_t u = 0; u < W; ++u) {
          const int64_t idx = v * W + u;
          const double d = pd[idx];
          if (!(d > 0)) continue;
          const double pix[3] = {static_cast<double>(u), static_cast<double>(v), 1.0};
          double r[3];
          ki.apply(pix, r);
          const double rn = std::sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
          double sum_inv = 1.0 / d, sum_tau2 = 0, sum_rel2 = 0;
          int64_t count = 0;
          for (size_t i = 0; i < S; ++i) {
            // t -> s
            const double X[3] = {d * r[0], d * r[1], d * r[2]};
            double Y[3];
            R[i].apply(X, Y);
            for (int c = 0; c < 3; ++c) Y[c] += t[i][c];
            if (!(Y[2] > 1e-6)) continue;
            double q[3];
            k.apply(Y, q);
            const double xs = q[0] / (q[2] + 1e-7), ys = q[1] / (q[2] + 1e-7);
            // Bilinear sample of D_s (zeros outside; every neighbour with weight must be valid).
            const double fx0 = std::floor(xs), fy0 = std::floor(ys);
            if (!(fx0 >= -1 && fx0 <= W && fy0 >= -1 && fy0 <= H)) continue;
            const int64_t x0 = static_cast<int64_t>(fx0), y0 = static_cast<int64_t>(fy0);
            const double wx = xs - fx0, wy = ys - fy0;
            double sampled = 0, support = 0;
            for (int dy = 0; dy < 2; ++dy) {
              for (int dx = 0; dx < 2; ++dx) {
                const int64_t xx = x0 + dx, yy = y0 + dy;
                const double wgt = (dx ? wx : 1 - wx) * (dy ? wy : 1 - wy);
                if (xx < 0 || xx >= W || yy < 0 || yy >= H) continue;
                const double val = ps[i][yy * W + xx];
                sampled += wgt * val;
                if (val > 0) support += wgt;
              }
            }
            if (!(support > 0.999)) continue;
            // s -> t with the sampled depth.
            const double ps_h[3] = {xs, ys, 1.0};
            double rs[3];
            ki.apply(ps_h, rs);
            const double Xs[3] = {sampled * rs[0], sampled * rs[1], sampled * rs[2]};
            double Z[3];
            Rb[i].apply(Xs, Z);
            for (int c = 0; c < 3; ++c) Z[c] += tb[i][c];
            if (!(Z[2] > 1e-6)) continue;
            double q2[3];
            k.apply(Z, q2);
            const double ub = q2[0] / (q2[2] + 1e-7), vb = q2[1] / (q2[2] + 1e-7);
            const double e_dist = std::sqrt((ub - u) * (ub - u) + (vb - v) * (vb - v));
            const double e_diff = std::abs(Z[2] - d) / d;
            if (!(e_dist < o.max_reprojection_error && e_diff < o.max_relative_depth_error)) continue;
            // SVO's tau along the baseline c (the centre of s in t).
            const double* c = tb[i].data();
            const double cn = std::max(std::sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]), 1e-12);
            const double f_hat[3] = {r[0] / rn, r[1] / rn, r[2] / rn};
            const double z_r = d * rn;
            const double cos_a = std::clamp((f_hat[0] * c[0] + f_hat[1] * c[1] + f_hat[2] * c[2]) / cn, -1.0, 1.0);
            const double av[3] = {f_hat[0] * z_r - c[0], f_hat[1] * z_r - c[1], f_hat[2] * z_r - c[2]};
            const double an = std::max(std::sqrt(av[0] * av[0] + av[1] * av[1] + av[2] * av[2]), 1e-12);
            const double cos_b = std::clamp(-(av[0] * c[0] + av[1] * c[1] + av[2] * c[2]) / (cn * an), -1.0, 1.0);
            const double sin_a = std::sqrt(1 - cos_a * cos_a), sin_b = std::sqrt(1 - cos_b * cos_b);
            const double sin_bp = sin_b * cd + cos_b * sd, cos_bp = cos_b * cd - sin_b * sd;
            const double sin_gp = sin_a * cos_bp + cos_a * sin_bp;  // sin(pi - alpha - beta+)
            // gamma+ > 0 <=> alpha + beta+ < pi (beta+ >= px_err > 0): the sign of sin(gamma+)
            // is that test except at alpha + beta+ = 0, which beta+ > 0 rules out.
            double svo;
            if (sin_gp > 1e-9) {
              const double tau = cn * sin_bp / sin_gp - z_r;
              svo = 0.5 * (1.0 / std::max(z_r - tau, 1e-7) - 1.0 / (z_r + tau)) * rn;
            } else {
              svo = 0.5 * 1e7 * rn;
            }
            sum_inv += 1.0 / std::max(Z[2], 1e-12);
            sum_tau2 += svo * svo * (1.0 + e_dist * e_dist);
            sum_rel2 += e_diff * e_diff;
            ++count;
          }
          pcount[idx] = count;
          const double n = static_cast<double>(count), nn = std::max(n, 1.0);
          const double x = sum_inv / (n + 1.0);
          const double tau2 = sum_tau2 / nn + sum_rel2 / nn * x * x;
          if (count >= o.min_consistent_views && std::isfinite(tau2) && tau2 > 0 && tau2 < x * x) {
            pvalid[idx] = true;
            px[idx] = static_cast<float>(x);
            ptau[idx] = static_cast<float>(tau2);
          }
        }
      }
    });
  }
  return out;
}

}  // namespace

Observation check_consistency(const torch::Tensor& depth_t, const std::vector<torch::Tensor>& depth_sources,
                              const torch::Tensor& K, const torch::Tensor& inv_K,
                              const std::vector<torch::Tensor>& s_from_t, const ConsistencyOptions& options) {
  options.Check();
  check_depth(depth_t, "check_consistency: depth_t");
  FD_CHECK_ARG(!depth_sources.empty() && depth_sources.size() == s_from_t.size(),
               "check_consistency: need one pose per source depth, got ", depth_sources.size(), " depths and ",
               s_from_t.size(), " poses");
  bool cpu = depth_t.device().is_cpu() && depth_t.scalar_type() == torch::kFloat32;
  for (const auto& d : depth_sources) {
    check_depth(d, "check_consistency: source depth");
    FD_CHECK_ARG(d.sizes() == depth_t.sizes(), "check_consistency: source depth ", d.sizes(), " and depth_t ",
                 depth_t.sizes(), " must have the same shape");
    cpu = cpu && d.device().is_cpu() && d.scalar_type() == torch::kFloat32;
  }
  if (cpu) return check_consistency_cpu(depth_t, depth_sources, K, inv_K, s_from_t, options);
  // Elsewhere (CUDA, or other dtypes) the tensor version, in double as the CPU kernel computes, so
  // that pixels near a threshold are decided alike far more often than in float32 (not always:
  // acos/sin, grid_sample and matmul there, sines and cosines and its own bilinear sampling in
  // the kernel); the outputs keep depth_t's dtype. [B,1,H,W] maps: little work even in float64
  // (not timed on a GPU).
  const auto f64 = [](const torch::Tensor& t) { return t.to(torch::kFloat64); };
  std::vector<torch::Tensor> sources, poses;
  for (size_t i = 0; i < depth_sources.size(); ++i) {
    sources.push_back(f64(depth_sources[i]));
    poses.push_back(f64(s_from_t[i]));
  }
  Observation o = detail::check_consistency_tensor(f64(depth_t), sources, f64(K), f64(inv_K), poses, options);
  o.inv_depth = o.inv_depth.to(depth_t.scalar_type());
  o.tau2 = o.tau2.to(depth_t.scalar_type());
  return o;
}

Observation detail::check_consistency_tensor(const torch::Tensor& depth_t, const std::vector<torch::Tensor>& depth_sources,
                                             const torch::Tensor& K, const torch::Tensor& inv_K,
                                             const std::vector<torch::Tensor>& s_from_t,
                                             const ConsistencyOptions& options) {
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
    const auto zero = torch::zeros_like(inv_t);  // where(): non-finite values of rejected pixels stay out
    sum_inv = sum_inv + torch::where(agree, 1.0 / pc.depth_reprojected.clamp_min(1e-12), zero);
    const auto e2 = torch::where(agree, pc.reprojection_error * pc.reprojection_error, zero);
    sum_tau2_svo = sum_tau2_svo + torch::where(agree, svo * svo, zero) * (1.0 + e2);
    sum_rel2 = sum_rel2 + torch::where(agree, pc.relative_depth_error * pc.relative_depth_error, zero);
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
