#include <gtest/gtest.h>
#include <torch/torch.h>

#include <array>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <random>

#include "fusiondepth/eval/fusion_eval.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/fusion/consistency.h"
#include "fusiondepth/fusion/depth_filter.h"
#include "fusiondepth/fusion/fusion.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/train/fusion_trainer.h"
#include "fusiondepth/train/mono_trainer.h"
#include "fusiondepth/train/mvs_trainer.h"
#include "test_utils.h"

namespace fd::fusion {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;
using fd::testing::tiny_driving_dataset;

// The update exactly as REFERENCE.md writes it, one pixel, in double precision.
struct Scalar {
  double mu, sigma2, a, b, zmin, zmax;
};
Scalar scalar_update(Scalar s, double x, double tau2, bool subtract_new_mean = true) {
  const double s2 = 1.0 / (1.0 / s.sigma2 + 1.0 / tau2);
  const double m = s2 * (s.mu / s.sigma2 + x / tau2);
  const double var = s.sigma2 + tau2;
  double c1 = s.a / (s.a + s.b) * std::exp(-0.5 * (x - s.mu) * (x - s.mu) / var) / std::sqrt(2 * M_PI * var);
  double c2 = s.b / (s.a + s.b) / (s.zmax - s.zmin);
  const double n = c1 + c2;
  c1 /= n;
  c2 /= n;
  const double ab = s.a + s.b;
  const double f = c1 * (s.a + 1) / (ab + 1) + c2 * s.a / (ab + 1);
  const double e = c1 * (s.a + 1) * (s.a + 2) / ((ab + 1) * (ab + 2)) + c2 * s.a * (s.a + 1) / ((ab + 1) * (ab + 2));
  const double mu_new = c1 * m + c2 * s.mu;
  const double sub = subtract_new_mean ? mu_new : s.mu;
  Scalar out = s;
  out.sigma2 = c1 * (s2 + m * m) + c2 * (s.sigma2 + s.mu * s.mu) - sub * sub;
  out.mu = mu_new;
  out.a = (e - f) / (f - e / f);
  out.b = out.a * (1 - f) / f;
  return out;
}

DepthFilterState state_of(const std::vector<Scalar>& px) {
  auto col = [&](auto get) {
    std::vector<float> v;
    for (const auto& p : px) v.push_back(static_cast<float>(get(p)));
    return torch::tensor(v).view({1, 1, 1, static_cast<int64_t>(px.size())});
  };
  DepthFilterState s;
  s.mu = col([](const Scalar& p) { return p.mu; });
  s.sigma2 = col([](const Scalar& p) { return p.sigma2; });
  s.a = col([](const Scalar& p) { return p.a; });
  s.b = col([](const Scalar& p) { return p.b; });
  s.z_min = col([](const Scalar& p) { return p.zmin; });
  s.z_max = col([](const Scalar& p) { return p.zmax; });
  return s;
}

TEST(DepthFilter, MatchesAScalarImplementationOnRandomStates) {
  std::mt19937 gen(7);
  std::uniform_real_distribution<double> u(0, 1);
  std::vector<Scalar> px;
  std::vector<float> xs, taus;
  for (int i = 0; i < 500; ++i) {
    const double mu = 0.01 + 0.5 * u(gen);
    const double sigma = mu * (0.02 + 0.3 * u(gen));
    px.push_back({mu, sigma * sigma, 1 + 20 * u(gen), 1 + 20 * u(gen), std::max(mu - sigma, 1e-6), mu + sigma});
    xs.push_back(static_cast<float>(mu + sigma * 3 * (u(gen) - 0.5)));
    const double tau = mu * (0.01 + 0.2 * u(gen));
    taus.push_back(static_cast<float>(tau * tau));
  }
  auto s = state_of(px);
  const auto x = torch::tensor(xs).view_as(s.mu), tau2 = torch::tensor(taus).view_as(s.mu);
  const auto updated = update_depth_filter_masked(s, x, tau2, torch::ones_like(x, torch::kBool));
  EXPECT_TRUE(updated.all().item<bool>());
  for (size_t i = 0; i < px.size(); ++i) {
    const auto r = scalar_update(px[i], xs[i], taus[i]);
    const auto k = static_cast<int64_t>(i);
    EXPECT_NEAR(s.mu[0][0][0][k].item<double>(), r.mu, 1e-5 * r.mu) << i;
    EXPECT_NEAR(s.sigma2[0][0][0][k].item<double>(), r.sigma2, 2e-3 * r.sigma2) << i;
    EXPECT_NEAR(s.a[0][0][0][k].item<double>(), r.a, 1e-3 * r.a) << i;
    EXPECT_NEAR(s.b[0][0][0][k].item<double>(), r.b, 1e-3 * r.b) << i;
  }
}

TEST(DepthFilter, VarianceUpdateIsTheExactPosteriorVarianceNotPaperEq10) {
  // Posterior of z after one observation, integrated numerically on a fine grid:
  // p(z | x) ~ N(z; mu, sigma2) [E[rho] N(x; z, tau2) + E[1-rho] U(x)].
  const Scalar s{0.1, 0.02 * 0.02, 10, 10, 0.08, 0.12};
  const double x = 0.11, tau2 = 0.01 * 0.01;
  double w = 0, m1 = 0, m2 = 0;
  for (int i = 0; i <= 200000; ++i) {
    const double z = -0.1 + 0.4 * i / 200000.0;
    const double prior = std::exp(-0.5 * (z - s.mu) * (z - s.mu) / s.sigma2);
    const double like = 0.5 * std::exp(-0.5 * (x - z) * (x - z) / tau2) / std::sqrt(2 * M_PI * tau2) +
                        0.5 / (s.zmax - s.zmin);
    const double p = prior * like;
    w += p;
    m1 += p * z;
    m2 += p * z * z;
  }
  const double mean = m1 / w, var = m2 / w - mean * mean;
  const auto svo = scalar_update(s, x, tau2, true);
  const auto paper = scalar_update(s, x, tau2, false);
  EXPECT_NEAR(svo.mu, mean, 1e-7);
  EXPECT_NEAR(svo.sigma2, var, 1e-3 * var);
  EXPECT_GT(std::abs(paper.sigma2 - var), 0.05 * var);  // eq. 9 as printed is off
  // And the tensor filter gives the exact one.
  auto t = state_of({s});
  update_depth_filter(t, torch::full_like(t.mu, x), torch::full_like(t.mu, tau2), torch::ones_like(t.mu, torch::kBool));
  EXPECT_NEAR(t.sigma2.item<double>(), var, 2e-3 * var);
}

TEST(DepthFilter, ConvergesToTheTrueInverseDepthFromNoisyInliers) {
  const double truth = 0.1, tau = 0.005;
  auto depth = torch::full({1, 1, 4, 8}, 1.0 / 0.11);
  auto s = init_depth_filter(depth, torch::full_like(depth, 0.02), DepthFilterOptions());
  EXPECT_NEAR(s.z_max.mean().item<double>(), 0.13, 1e-6);
  EXPECT_NEAR(s.z_min.mean().item<double>(), 0.09, 1e-6);
  torch::manual_seed(3);
  std::vector<double> sigmas{std::sqrt(s.sigma2.mean().item<double>())};
  for (int i = 0; i < 60; ++i) {
    auto x = truth + tau * torch::randn_like(depth);
    update_depth_filter(s, x, torch::full_like(depth, tau * tau), torch::ones_like(depth, torch::kBool));
    sigmas.push_back(std::sqrt(s.sigma2.mean().item<double>()));
  }
  EXPECT_LT((s.mu - truth).abs().max().item<double>(), 0.003);
  EXPECT_LT(sigmas.back(), 0.1 * sigmas.front());
  EXPECT_LT(sigmas[30], sigmas[5]);
  EXPECT_GT(inlier_ratio(s).mean().item<double>(), 0.6);  // consistent observations raise it
}

TEST(DepthFilter, OutliersFromTheUniformRangeLowerTheInlierRatio) {
  auto depth = torch::full({1, 1, 16, 16}, 10.0);
  auto s = init_depth_filter(depth, torch::full_like(depth, 0.02), DepthFilterOptions());
  const double r0 = inlier_ratio(s).mean().item<double>();
  EXPECT_NEAR(r0, 0.5, 1e-6);
  torch::manual_seed(5);
  for (int i = 0; i < 30; ++i) {
    auto x = s.z_min + (s.z_max - s.z_min) * torch::rand_like(depth);
    update_depth_filter(s, x, torch::full_like(depth, 1e-6), torch::ones_like(depth, torch::kBool));
  }
  EXPECT_LT(inlier_ratio(s).mean().item<double>(), 0.35);
  EXPECT_NEAR(s.mu.mean().item<double>(), 0.1, 0.01);  // the mean hardly moves
}

TEST(DepthFilter, SkipsInvalidAndNonFiniteObservations) {
  auto depth = torch::full({1, 1, 2, 2}, 5.0);
  auto s = init_depth_filter(depth, torch::full_like(depth, 0.01), DepthFilterOptions());
  const auto mu0 = s.mu.clone(), a0 = s.a.clone();
  auto x = torch::tensor({0.21f, NAN, 0.19f, INFINITY}).view({1, 1, 2, 2});
  auto valid = torch::tensor({false, true, true, true}).view({1, 1, 2, 2});
  const auto updated = update_depth_filter_masked(s, x, torch::full_like(x, 1e-4), valid);
  EXPECT_FALSE(updated.flatten()[0].item<bool>());  // not valid
  EXPECT_FALSE(updated.flatten()[1].item<bool>());  // NaN
  EXPECT_TRUE(updated.flatten()[2].item<bool>());
  EXPECT_FALSE(updated.flatten()[3].item<bool>());  // inf
  EXPECT_TRUE(torch::isfinite(s.mu).all().item<bool>());
  EXPECT_EQ(s.mu.flatten()[0].item<float>(), mu0.flatten()[0].item<float>());
  EXPECT_EQ(s.a.flatten()[1].item<float>(), a0.flatten()[1].item<float>());
  EXPECT_NE(s.mu.flatten()[2].item<float>(), mu0.flatten()[2].item<float>());
  EXPECT_NE(error_of([&] { update_depth_filter(s, x.view({4}), x, valid); }).find("shape"), std::string::npos);
}

torch::Tensor intrinsics(int64_t h, int64_t w) {
  auto K = torch::eye(4).unsqueeze(0);
  K[0][0][0] = 0.6 * w;
  K[0][1][1] = 0.6 * w;
  K[0][0][2] = 0.5 * w - 0.5;
  K[0][1][2] = 0.5 * h - 0.5;
  return K;
}

torch::Tensor translation(double x, double y, double z) {  // s_from_t for camera s at (x,y,z) in t
  auto T = torch::eye(4).unsqueeze(0);
  T[0][0][3] = -x;
  T[0][1][3] = -y;
  T[0][2][3] = -z;
  return T;
}

TEST(Consistency, AcceptsExactDepthPairsAndRejectsPerturbedOnes) {
  const int64_t h = 48, w = 160;
  const auto K = intrinsics(h, w), inv_K = torch::inverse(K);
  // A fronto-parallel wall 10 m ahead; camera s is 2 m to the right and 1 m forward, so the
  // wall is 9 m from it everywhere.
  const auto d_t = torch::full({1, 1, h, w}, 10.0f);
  const auto d_s = torch::full({1, 1, h, w}, 9.0f);
  const auto T = translation(2, 0, 1);
  const auto pc = check_pair(d_t, d_s, K, inv_K, T);
  const auto inner = pc.valid.sum().item<int64_t>();
  EXPECT_GT(inner, h * w / 2);
  EXPECT_LT(inner, h * w);  // pixels that leave the source image are not checked
  EXPECT_LT(pc.reprojection_error.masked_select(pc.valid).max().item<double>(), 1e-3);
  EXPECT_LT(pc.relative_depth_error.masked_select(pc.valid).max().item<double>(), 1e-5);
  EXPECT_NEAR(pc.depth_reprojected.masked_select(pc.valid).mean().item<double>(), 10.0, 1e-4);
  // 1 % too deep in s: the round trip misses (depth and pixel) and the paper's e2 rejects it.
  const auto bad = check_pair(d_t, d_s * 1.01, K, inv_K, T);
  EXPECT_GT(bad.relative_depth_error.masked_select(bad.valid).min().item<double>(), 0.005);
  ConsistencyOptions co;  // e1 = 1 px, e2 = 0.001
  const auto obs = check_consistency(d_t, {d_s, d_s * 1.01}, K, inv_K, {T, T}, co);
  EXPECT_EQ(obs.num_consistent.max().item<int64_t>(), 1);
  EXPECT_EQ(obs.valid.sum().item<int64_t>(), inner);
  EXPECT_NEAR(obs.inv_depth.masked_select(obs.valid).mean().item<double>(), 0.1, 1e-5);
  EXPECT_TRUE((obs.tau2.masked_select(obs.valid) > 0).all().item<bool>());
  co.min_consistent_views = 2;
  EXPECT_EQ(check_consistency(d_t, {d_s, d_s * 1.01}, K, inv_K, {T, T}, co).valid.sum().item<int64_t>(), 0);
  co.min_consistent_views = 2;
  EXPECT_EQ(check_consistency(d_t, {d_s, d_s}, K, inv_K, {T, T}, co).valid.sum().item<int64_t>(), inner);
}

TEST(Consistency, FusedCpuKernelMatchesTheTensorImplementation) {
  const int64_t h = 40, w = 120;
  const auto K = intrinsics(h, w), inv_K = torch::inverse(K);
  torch::manual_seed(11);
  // A ground plane below the horizon and a wall above, seen from t and from two cameras that
  // moved forward (and a little sideways); the source depths carry 0.2 % noise.
  auto v = torch::arange(h, torch::kFloat32).view({1, 1, h, 1}).expand({1, 1, h, w});
  auto scene = [&](double forward) {
    auto ground = 1.6 * K[0][1][1].item<double>() / (v - K[0][1][2].item<double>()).clamp_min(0.3);
    return torch::minimum(ground, torch::full_like(ground, 25.0 - forward));  // the wall comes closer
  };
  const auto d_t = scene(0);
  std::vector<torch::Tensor> ds{scene(-1) * (1 + 0.002 * torch::randn({1, 1, h, w})),
                                scene(1) * (1 + 0.002 * torch::randn({1, 1, h, w}))};
  std::vector<torch::Tensor> T{translation(0.1, 0, -1), translation(-0.1, 0, 1)};
  ConsistencyOptions co;
  co.max_relative_depth_error = 0.01;
  const auto fast = check_consistency(d_t, ds, K, inv_K, T, co);
  const auto ref = detail::check_consistency_tensor(d_t, ds, K, inv_K, T, co);
  const auto both = fast.valid & ref.valid;
  EXPECT_GT(both.sum().item<int64_t>(), h * w / 10);
  // Pixels right at a threshold may fall either way (double against float arithmetic).
  EXPECT_LE((fast.valid ^ ref.valid).sum().item<int64_t>(), h * w / 200);
  EXPECT_LT(((fast.inv_depth - ref.inv_depth).abs() / ref.inv_depth).masked_select(both).max().item<double>(), 1e-4);
  EXPECT_LT(((fast.tau2 - ref.tau2).abs() / ref.tau2).masked_select(both).max().item<double>(), 1e-3);
  EXPECT_TRUE(fast.num_consistent.masked_select(both).equal(ref.num_consistent.masked_select(both)));

  // Off the CPU kernel's inputs (CUDA; here float64 inputs take that branch) check_consistency
  // runs the tensor version in double, as the kernel computes: the same pixels, the same values
  // to rounding (SVO's angles through acos/sin there, sines and cosines in the kernel).
  std::vector<torch::Tensor> ds64, T64;
  for (size_t i = 0; i < ds.size(); ++i) {
    ds64.push_back(ds[i].to(torch::kFloat64));
    T64.push_back(T[i].to(torch::kFloat64));
  }
  const auto dbl = check_consistency(d_t.to(torch::kFloat64), ds64, K.to(torch::kFloat64),
                                     inv_K.to(torch::kFloat64), T64, co);
  ASSERT_EQ(dbl.inv_depth.scalar_type(), torch::kFloat64);
  EXPECT_TRUE(dbl.valid.equal(fast.valid));
  EXPECT_TRUE(dbl.num_consistent.equal(fast.num_consistent));
  const auto f = fast.valid;
  EXPECT_LT(((dbl.inv_depth.to(torch::kFloat32) - fast.inv_depth).abs() / fast.inv_depth).masked_select(f).max().item<double>(),
            3e-7);
  EXPECT_LT(((dbl.tau2.to(torch::kFloat32) - fast.tau2).abs() / fast.tau2).masked_select(f).max().item<double>(), 1e-5);

  // The branch CUDA takes, with float32 maps: one float64 source leaves the kernel's inputs, so
  // the float32 depth_t goes through the double tensor version and back to float32.
  const auto mixed = check_consistency(d_t, {ds[0].to(torch::kFloat64), ds[1]}, K, inv_K, T, co);
  ASSERT_EQ(mixed.inv_depth.scalar_type(), torch::kFloat32);
  ASSERT_EQ(mixed.tau2.scalar_type(), torch::kFloat32);
  EXPECT_TRUE(mixed.valid.equal(fast.valid));
  EXPECT_TRUE(mixed.num_consistent.equal(fast.num_consistent));
  EXPECT_TRUE(mixed.inv_depth.masked_select(~f).eq(0).all().item<bool>());
  EXPECT_TRUE(mixed.tau2.masked_select(~f).eq(1).all().item<bool>());
  EXPECT_LT(((mixed.inv_depth - fast.inv_depth).abs() / fast.inv_depth).masked_select(f).max().item<double>(), 3e-7);
}

// Four updates of `kernel` (the CPU kernel's inputs: a float32 CPU state) and of `other` (by
// `update`) with the same random observations; after each, the same pixels are updated and the
// states agree within rtol and atol (mu, sigma2, a, b), `other` compared in float32.
template <typename Update>
void expect_same_updates(DepthFilterState kernel, DepthFilterState other, Update update,
                         const std::array<double, 4>& rtol, const std::array<double, 4>& atol) {
  for (int i = 0; i < 4; ++i) {
    SCOPED_TRACE("update " + std::to_string(i));
    const auto x = kernel.mu * (1 + 0.3 * torch::randn_like(kernel.mu));
    const auto tau2 = (0.05 * kernel.mu).pow(2) * torch::rand_like(kernel.mu);
    const auto valid = torch::rand_like(kernel.mu) > 0.2;
    const auto a = update_depth_filter_masked(kernel, x, tau2, valid);
    const auto b = update(other, x, tau2, valid);
    EXPECT_TRUE(a.equal(b));
    const auto f32 = [](const torch::Tensor& t) { return t.to(torch::kFloat32); };
    EXPECT_TRUE(torch::allclose(f32(other.mu), kernel.mu, rtol[0], atol[0]));
    EXPECT_TRUE(torch::allclose(f32(other.sigma2), kernel.sigma2, rtol[1], atol[1]));
    EXPECT_TRUE(torch::allclose(f32(other.a), kernel.a, rtol[2], atol[2]));
    EXPECT_TRUE(torch::allclose(f32(other.b), kernel.b, rtol[3], atol[3]));
  }
}

TEST(DepthFilter, CpuKernelMatchesTheTensorImplementation) {
  torch::manual_seed(2);
  const auto depth = 1 + 30 * torch::rand({2, 1, 8, 16});
  const auto prior = [&] { return init_depth_filter(depth, 0.2 / depth * torch::rand_like(depth), DepthFilterOptions()); };
  // The tensor version in float32.
  auto s = prior();
  expect_same_updates(s, s, detail::update_depth_filter_tensor, {1e-4, 1e-3, 1e-3, 1e-3}, {1e-7, 1e-10, 1e-5, 1e-5});

  // Off the CPU kernel's inputs (CUDA; here a float64 state takes that branch) the update runs
  // the tensor version in double, as the kernel computes: the same pixels updated, and the
  // kernel's float32 state to each step's rounding (the float64 state is not rounded).
  const auto f64 = [](const torch::Tensor& t) { return t.to(torch::kFloat64); };
  s = prior();
  DepthFilterState d{f64(s.mu), f64(s.sigma2), f64(s.a), f64(s.b), f64(s.z_min), f64(s.z_max)};
  // (`other` is taken by value: check the updated state's dtype inside the update.)
  expect_same_updates(s, d, [](DepthFilterState& st, const torch::Tensor& x, const torch::Tensor& t2,
                               const torch::Tensor& v) {
    auto ok = update_depth_filter_masked(st, x, t2, v);
    EXPECT_EQ(st.mu.scalar_type(), torch::kFloat64);
    return ok;
  }, {1e-5, 1e-5, 1e-5, 1e-5}, {1e-9, 1e-12, 1e-7, 1e-7});

  // The branch CUDA takes, with a float32 state: a float64 outlier range leaves the kernel's
  // inputs; mu, sigma2, a, b come back float32 and equal to the kernel's to one rounding.
  s = prior();
  auto w = s;
  w.z_min = f64(s.z_min);
  w.z_max = f64(s.z_max);
  DepthFilterState after = w;
  expect_same_updates(s, w, [&](DepthFilterState& st, const torch::Tensor& x, const torch::Tensor& t2,
                                const torch::Tensor& v) {
    auto ok = update_depth_filter_masked(st, x, t2, v);
    after = st;
    return ok;
  }, {2e-7, 2e-7, 2e-7, 2e-7}, {0, 0, 0, 0});
  EXPECT_EQ(after.mu.scalar_type(), torch::kFloat32);
}

TEST(Consistency, SvoVarianceMatchesStereoTriangulation) {
  // Lateral baseline b at the principal point: inverse depth std ~ px / (f b) for a 1-px match.
  const int64_t h = 21, w = 401;
  const auto K = intrinsics(h, w), inv_K = torch::inverse(K);
  const double f = K[0][0][0].item<double>(), b = 1.0;  // 48 px of disparity at 5 m
  const auto depth = torch::full({1, 1, h, w}, 5.0);
  const auto std = svo_inverse_depth_std(depth, inv_K, torch::tensor({{b, 0.0, 0.0}}), f, 1.0);
  // The triangle by hand: alpha = pi/2 at the reference, beta at the other camera, law of sines.
  const double z = 5, px = 2 * std::atan(1 / (2 * f));
  const double beta = std::acos(b / std::sqrt(b * b + z * z)) + px;
  const double z_plus = b * std::sin(beta) / std::sin(M_PI / 2 - beta);
  const double tau = z_plus - z, expected = 0.5 * (1 / (z - tau) - 1 / (z + tau));
  EXPECT_NEAR(std[0][0][h / 2][w / 2].item<double>(), expected, 1e-4 * expected);
  EXPECT_NEAR(expected, 1.0 / (f * b), 0.1 / (f * b));  // ~ one pixel of disparity
  // Pure forward motion: the principal point is the epipole, where triangulation fails.
  const auto fwd = svo_inverse_depth_std(depth, inv_K, torch::tensor({{0.0, 0.0, 1.0}}), f, 1.0);
  EXPECT_GT(fwd[0][0][h / 2][w / 2].item<double>(), 100 * fwd[0][0][0][0].item<double>());
}

TEST(FusionSchedule, PaperViewSetsNeedTwelveDistinctRunsAndSharedRunsAreReused) {
  FusionOptions o;
  const auto runs = schedule_runs(o.view_sets);
  EXPECT_EQ(runs.size(), 12u);
  for (size_t i = 0; i < runs.size(); ++i) {
    for (size_t j = i + 1; j < runs.size(); ++j) EXPECT_FALSE(runs[i] == runs[j]);
  }
  EXPECT_EQ(o.offsets(), (std::vector<int>{-2, -1, 1, 2}));
  // {t-1,t+1} twice, and {t+1,t-1}: the same three runs.
  EXPECT_EQ(schedule_runs({{-1, 1}, {1, -1}, {-1, 1}}).size(), 3u);
  o.view_sets = {{-1, 0}};
  EXPECT_NE(error_of([&] { o.Check(); }).find("fusion.view_sets[0]"), std::string::npos);
}

// run_mvs computes each frame's pyramid once for all runs (5 frames for the paper's 12 runs) and
// gives what one forward per run gives, for every sample of the batch and any max_batch.
TEST(FusionSchedule, RunMvsSharesPyramidsAndMatchesOneForwardPerRun) {
  torch::manual_seed(3);
  nets::CascadeMvsOptions m;
  m.num_depths = {8, 4, 2};
  nets::CascadeMvsNet net(m);
  net->eval();
  const int64_t h = 32, w = 64;
  std::vector<data::Sample> samples(2);
  for (size_t i = 0; i < samples.size(); ++i) {
    auto& s = samples[i];
    s.frame_ids = {0, -1, 1, -2, 2};
    s.K = torch::tensor({40.0f, 0.0f, 32.0f, 0.0f, 0.0f, 40.0f, 16.0f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f, 0.0f, 1.0f})
              .reshape({4, 4});
    for (int f : s.frame_ids) {
      s.images.push_back(torch::rand({3, h, w}));
      auto pose = torch::eye(4, torch::kFloat64);
      pose[0][3] = 0.1 * f + 0.03 * static_cast<double>(i);
      pose[2][3] = 0.5 * f;
      s.poses.push_back(pose);
    }
  }
  const auto batch = data::collate(samples);
  FusionOptions o;
  const auto runs = schedule_runs(o.view_sets);
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> expected;
  for (const auto& run : runs) {
    std::vector<torch::Tensor> srcs, poses;
    for (int src : run.sources) {
      srcs.push_back(batch.image(src));
      poses.push_back(geometry::relative_pose(batch.poses[batch.slot(src)], batch.poses[batch.slot(run.ref)])
                          .to(torch::kFloat32));
    }
    expected.push_back(net->forward(batch.image(run.ref), srcs, batch.K, poses).stages.back().depth);
  }
  for (int max_batch : {1, 5, 24}) {
    const auto depths = run_mvs(*net, batch, runs, max_batch);
    ASSERT_EQ(depths.size(), runs.size());
    for (size_t r = 0; r < runs.size(); ++r) {
      EXPECT_TRUE(torch::allclose(depths[r], expected[r], 1e-4, 1e-4))
          << "run " << r << ", max_batch " << max_batch << ": max |diff| "
          << (depths[r] - expected[r]).abs().max().item<double>();
    }
  }
}

TEST(Fusion, AlignsScaleAndRefinesTowardsObservations) {
  const int64_t h = 8, w = 8;
  const auto truth = torch::full({1, 1, h, w}, 10.0f);
  Observation o;
  o.inv_depth = 1.0 / truth;
  o.tau2 = torch::full_like(truth, 1e-6);
  o.valid = torch::ones_like(truth, torch::kBool);
  o.valid[0][0][0] = false;  // one row never observed
  const auto mono = truth * 2.5;  // up to scale
  const auto r = fuse(mono, torch::full_like(mono, 0.004), {o, o}, DepthFilterOptions(), /*align_scale=*/true);
  EXPECT_NEAR(r.scale.item<double>(), 0.4, 1e-5);
  EXPECT_TRUE(r.aligned.item<bool>());
  EXPECT_NEAR(r.prior_depth.mean().item<double>(), 10.0, 1e-3);
  // An image without any observation keeps scale 1 and says it was not aligned.
  Observation none = o;
  none.valid = torch::zeros_like(o.valid);
  const auto unaligned = fuse(mono, torch::full_like(mono, 0.004), {none}, DepthFilterOptions(), true);
  EXPECT_EQ(unaligned.scale.item<double>(), 1.0);
  EXPECT_FALSE(unaligned.aligned.item<bool>());
  EXPECT_FALSE(fuse(mono, torch::full_like(mono, 0.004), {o}, DepthFilterOptions(), false).aligned.item<bool>());
  EXPECT_EQ(r.inliers, (std::vector<int64_t>{h * w - w, h * w - w}));
  EXPECT_EQ(r.refined.sum().item<int64_t>(), h * w - w);
  // Two exact observations with tau = 1e-3 against a prior sigma of 0.01: the narrow outlier
  // range of eq. 10 (mu0 +- sigma0) keeps C2 large, so sigma shrinks by less than 2x here.
  EXPECT_TRUE((r.sigma.masked_select(r.refined) < 0.008).all().item<bool>());
  EXPECT_TRUE(((r.depth - 10).abs().masked_select(r.refined) < 1e-3).all().item<bool>());
  EXPECT_NEAR(r.sigma[0][0][0][0].item<double>(), 0.004 / 0.4, 1e-6);  // the prior, rescaled
  const auto packed = pack_observations({o});
  EXPECT_EQ(packed.size(1), 3);
  const auto back = unpack_observations(packed);
  EXPECT_TRUE(back[0].valid.equal(o.valid));
  EXPECT_TRUE(back[0].inv_depth.equal(o.inv_depth));
}

// One row of valid observations per depth (metres), w pixels wide, each with variance tau2.
Observation rows_of_observations(const std::vector<double>& depths, int64_t w, double tau2) {
  const int64_t h = static_cast<int64_t>(depths.size());
  Observation o;
  o.inv_depth = torch::empty({1, 1, h, w});
  for (int64_t i = 0; i < h; ++i) o.inv_depth[0][0][i].fill_(1.0 / depths[static_cast<size_t>(i)]);
  o.tau2 = torch::full_like(o.inv_depth, tau2);
  o.valid = torch::ones_like(o.inv_depth, torch::kBool);
  return o;
}

TEST(Fusion, DepthRatioGateKeepsThePriorWhereTheObservationIsFarOff) {
  // Prior 10 m everywhere; one row of observations per depth. With k = 3 the gate passes depths
  // in [10/3, 30] m: 10, 25 and 3.5 m pass; 40 and 3 m (and 100 m) do not.
  const std::vector<double> depths = {10.0, 25.0, 3.5, 40.0, 3.0, 100.0};
  const std::vector<bool> pass = {true, true, true, false, false, false};
  const int64_t h = static_cast<int64_t>(depths.size()), w = 4;
  const auto prior = torch::full({1, 1, h, w}, 10.0f);
  auto o = rows_of_observations(depths, w, 1e-6);
  o.valid[0][0][0][0] = false;  // one inconsistent observation stays unused either way
  DepthFilterOptions fo;
  fo.outlier_range_sigmas = 1000;  // so that the uniform term alone would take every observation
  fo.max_depth_ratio = 3;
  const auto prior_std = torch::full_like(prior, 0.1);  // the synthetic config's floor
  const auto gated = fuse(prior, prior_std, {o, o}, fo, /*align_scale=*/false);
  fo.max_depth_ratio = 0;
  const auto open = fuse(prior, prior_std, {o, o}, fo, /*align_scale=*/false);
  ASSERT_EQ(gated.used.size(), 2u);
  EXPECT_TRUE(open.used[0].equal(o.valid));
  EXPECT_EQ(open.gated, (std::vector<int64_t>{0, 0}));
  EXPECT_EQ(gated.gated, (std::vector<int64_t>{3 * w, 3 * w}));
  EXPECT_EQ(gated.inliers, (std::vector<int64_t>{3 * w - 1, 3 * w - 1}));
  for (int64_t i = 0; i < h; ++i) {
    const bool in = pass[static_cast<size_t>(i)];
    const auto row = gated.used[1][0][0][i];
    EXPECT_EQ(row.slice(0, 1).all().item<bool>(), in) << "depth " << depths[static_cast<size_t>(i)];
    const auto d = gated.depth[0][0][i].slice(0, 1);
    if (in) {
      // Refined: pulled from the prior to the (exact, tau = 1e-3) observation.
      EXPECT_TRUE(((d - depths[static_cast<size_t>(i)]).abs() < 0.02 * depths[static_cast<size_t>(i)]).all().item<bool>())
          << depths[static_cast<size_t>(i)];
    } else {
      // Gated: the prior, untouched; without the gate the filter takes the observation.
      EXPECT_TRUE(d.equal(torch::full_like(d, 10.0f))) << depths[static_cast<size_t>(i)];
      EXPECT_FALSE(gated.refined[0][0][i].slice(0, 1).any().item<bool>());
      EXPECT_TRUE(open.refined[0][0][i].slice(0, 1).all().item<bool>());
    }
  }
  // The disagreement term: the depth stays, sigma^2 gains c (mu - mu0)^2.
  fo.max_depth_ratio = 3;
  fo.disagreement_weight = 0.25;
  const auto hedged = fuse(prior, prior_std, {o, o}, fo, /*align_scale=*/false);
  EXPECT_TRUE(hedged.depth.equal(gated.depth));
  const auto expected = (gated.sigma.square() + 0.25 * (1.0 / gated.depth - 0.1).square()).sqrt();
  EXPECT_TRUE(hedged.sigma.allclose(expected, 1e-5, 1e-7));
  // The 25 m row moved by 0.06 in inverse depth: its sigma is at least 0.5 * 0.06.
  EXPECT_TRUE((hedged.sigma[0][0][1].slice(0, 1) > 0.0299).all().item<bool>());
  EXPECT_TRUE((gated.sigma[0][0][1].slice(0, 1) < 0.002).all().item<bool>());
  fo.disagreement_weight = -1;
  EXPECT_NE(error_of([&] { fo.Check(); }).find("fusion.filter.disagreement_weight"), std::string::npos);
  fo.disagreement_weight = 0;
  fo.max_depth_ratio = 0.5;
  EXPECT_NE(error_of([&] { fo.Check(); }).find("fusion.filter.max_depth_ratio"), std::string::npos);
  fo.max_depth_ratio = 1.0;
  EXPECT_NE(error_of([&] { fo.Check(); }).find("must be 0 (off) or > 1"), std::string::npos);
}

TEST(Fusion, GaussianReportedSigmaKeepsTheDepthNetsUnflooredSigma) {
  // Prior 10 m with sigma0 0.002 / 0.004 (1/m) per row, both below the 0.1 floor; rows 2-3 have two
  // observations at 12 m with tau^2 = 1e-5 each, rows 0-1 none.
  const std::vector<double> depths = {12.0, 12.0, 12.0, 12.0};
  const std::vector<double> sigma0 = {0.002, 0.004, 0.002, 0.004};
  const int64_t h = 4, w = 3;
  const auto prior = torch::full({1, 1, h, w}, 10.0f);
  const auto prior_std = torch::tensor(sigma0).to(torch::kFloat32).view({1, 1, h, 1}).expand({1, 1, h, w}).contiguous();
  auto o = rows_of_observations(depths, w, 1e-5);
  o.valid.slice(2, 0, 2).fill_(false);
  DepthFilterOptions fo;
  fo.min_sigma = 0.1;
  const auto filter = fuse(prior, prior_std, {o, o}, fo, /*align_scale=*/false);
  fo.reported_sigma = "gaussian";
  const auto gaussian = fuse(prior, prior_std, {o, o}, fo, /*align_scale=*/false);
  EXPECT_TRUE(gaussian.depth.equal(filter.depth));
  EXPECT_TRUE(gaussian.refined.equal(filter.refined));
  for (int64_t i = 0; i < h; ++i) {
    const double s0 = sigma0[static_cast<size_t>(i)];
    const auto got = gaussian.sigma[0][0][i];
    if (i < 2) {
      // Unobserved: the filter reports the floor for both rows, "gaussian" the DepthNet's sigma0.
      EXPECT_TRUE(filter.sigma[0][0][i].allclose(torch::full_like(got, 0.1))) << "row " << i;
      EXPECT_TRUE(got.allclose(torch::full_like(got, s0), 1e-6, 1e-9)) << "row " << i;
    } else {
      EXPECT_TRUE(filter.refined[0][0][i].all().item<bool>()) << "row " << i;
      const double expected = 1.0 / std::sqrt(1.0 / (s0 * s0) + 2.0 / 1e-5);  // 0.00149 and 0.00195
      EXPECT_TRUE(got.allclose(torch::full_like(got, expected), 1e-5, 1e-9)) << "row " << i;
    }
  }
  // With the disagreement term: sigma^2 + c (mu - mu0)^2 on top of the Gaussian variance.
  fo.disagreement_weight = 0.25;
  const auto hedged = fuse(prior, prior_std, {o, o}, fo, /*align_scale=*/false);
  const auto expected = (gaussian.sigma.square() + 0.25 * (1.0 / gaussian.depth - 0.1).square()).sqrt();
  EXPECT_TRUE(hedged.sigma.allclose(expected, 1e-5, 1e-9));
  fo.reported_sigma = "floored";
  EXPECT_NE(error_of([&] { fo.Check(); }).find("fusion.filter.reported_sigma"), std::string::npos);
}

TEST(Fusion, CheckHeadsNamesTheModelHeadTheOptionsNeed) {
  FusionOptions opts;
  EXPECT_NE(error_of([&] { opts.CheckHeads(false, true); }).find("model.depth.uncertainty"), std::string::npos);
  EXPECT_EQ(error_of([&] { opts.CheckHeads(true, false); }), "");
  opts.consistency.uncertainty_weight = 1.5;
  EXPECT_NE(error_of([&] { opts.CheckHeads(true, false); }).find("model.mvs.uncertainty"), std::string::npos);
  EXPECT_EQ(error_of([&] { opts.CheckHeads(true, true); }), "");
}

TEST(Fusion, NllMaskLeavesOutThePixelsWhereFusedAndPriorDepthDisagree) {
  // Prior 10 m; one row of exact observations per depth, the last row without any. With k = 1.5
  // the NLL learns fused depths in [10/1.5, 15] m: 10, 14 and 7 m; not 16 and 6.5 m, nor the
  // unrefined row.
  const std::vector<double> depths = {10.0, 14.0, 16.0, 6.5, 7.0, 10.0};
  const std::vector<bool> learned = {true, true, false, false, true, false};
  const int64_t h = static_cast<int64_t>(depths.size()), w = 3;
  const auto prior = torch::full({1, 1, h, w}, 10.0f);
  auto o = rows_of_observations(depths, w, 1e-8);
  o.valid[0][0][h - 1].fill_(false);
  DepthFilterOptions fo;
  fo.outlier_range_sigmas = 1000;
  const auto fused = fuse(prior, torch::full_like(prior, 0.1), {o}, fo, /*align_scale=*/false);
  ASSERT_TRUE(fused.refined[0][0].slice(0, 0, h - 1).all().item<bool>());
  const auto mask = nll_mask(fused, 1.5);
  ASSERT_EQ(mask.sizes(), prior.sizes());
  for (int64_t i = 0; i < h; ++i) {
    const bool want = learned[static_cast<size_t>(i)];
    const double depth = depths[static_cast<size_t>(i)];
    EXPECT_EQ(mask[0][0][i].all().item<bool>(), want) << "depth " << depth;
    EXPECT_EQ(mask[0][0][i].any().item<bool>(), want) << "depth " << depth;
  }
  // Off: every refined pixel.
  EXPECT_TRUE(nll_mask(fused, 0).equal(fused.refined));
  EXPECT_NE(error_of([&] { nll_mask(fused, 1.0); }).find("max_depth_ratio"), std::string::npos);
  FusionOptions opts;
  opts.nll_max_depth_ratio = 0.8;
  EXPECT_NE(error_of([&] { opts.Check(); }).find("fusion.nll_max_depth_ratio"), std::string::npos);
  opts.nll_max_depth_ratio = 1.5;
  EXPECT_EQ(error_of([&] { opts.Check(); }), "");
}

// A textured wall 10 m ahead seen by five cameras (frames 0, -1, 1, -2, 2) 0.4 m apart along x:
// 12 pixels of disparity per step, so camera f's image is the texture shifted by 12 f pixels.
data::Batch textured_wall_batch(int64_t h, int64_t w) {
  torch::manual_seed(5);
  const auto texture = torch::avg_pool2d(torch::rand({1, 3, h + 2, w + 50}), 3, 1);  // [1,3,h,w+48]
  data::Sample s;
  s.frame_ids = {0, -1, 1, -2, 2};
  s.K = torch::eye(4);
  s.K[0][0] = 300.0, s.K[1][1] = 300.0, s.K[0][2] = (w - 1) / 2.0, s.K[1][2] = (h - 1) / 2.0;
  for (int f : s.frame_ids) {
    s.images.push_back(texture[0].slice(2, 24 + 12 * f, 24 + 12 * f + w).clone());
    auto pose = torch::eye(4, torch::kFloat64);
    pose[0][3] = 0.4 * f;  // world_from_cam
    s.poses.push_back(pose);
  }
  return data::collate({s});
}

TEST(Fusion, PhotometricGateKeepsTheDepthThatExplainsTheNeighbours) {
  const int64_t h = 24, w = 128;
  const auto batch = textured_wall_batch(h, w);
  const auto at = [&](double depth) { return torch::full({1, 1, h, w}, static_cast<float>(depth)); };
  // Columns every source sees (camera +-2 shifts by 24 pixels).
  const auto inside = [&](const torch::Tensor& t) { return t.slice(3, 28, w - 28); };
  const auto right = reprojection_error(batch, at(10.0)), wrong = reprojection_error(batch, at(14.0));
  EXPECT_LT(inside(right).max().item<double>(), 1e-4);  // 10 m explains every neighbour
  EXPECT_GT(inside(wrong).min().item<double>(), 0.02);
  auto observation = [&](double depth) {
    Observation o;
    o.inv_depth = at(1.0 / depth);
    o.tau2 = at(1e-6);
    o.valid = torch::ones({1, 1, h, w}, torch::kBool);
    return o;
  };
  DepthFilterOptions fo;
  fo.outlier_range_sigmas = 1000;
  fo.photometric_gate = true;
  const auto prior_std = at(0.1);
  // The prior right: the wrong observation is not used, the right one is.
  auto r = fuse(at(10.0), prior_std, {observation(14.0), observation(10.0)}, fo, false, &batch);
  EXPECT_FALSE(inside(r.used[0]).any().item<bool>());
  EXPECT_TRUE(inside(r.used[1]).all().item<bool>());
  EXPECT_EQ(r.gated[0] + r.inliers[0], h * w);
  EXPECT_GE(r.gated[0], h * (w - 56));
  EXPECT_LT(inside(r.depth - 10.0).abs().max().item<double>(), 1e-3);
  // The prior wrong: the right observation is used and corrects it.
  r = fuse(at(14.0), prior_std, {observation(10.0)}, fo, false, &batch);
  EXPECT_TRUE(inside(r.used[0]).all().item<bool>());
  EXPECT_LT(inside(r.depth - 10.0).abs().max().item<double>(), 0.05);
  // A margin larger than the wrong depth's error lets it through; off, it is not looked at.
  fo.photometric_margin = 1.0;
  r = fuse(at(10.0), prior_std, {observation(14.0)}, fo, false, &batch);
  EXPECT_TRUE(r.used[0].all().item<bool>());
  fo.photometric_margin = 0;
  EXPECT_NE(error_of([&] { fuse(at(10.0), prior_std, {observation(14.0)}, fo, false); })
                .find("fusion.filter.photometric_gate"),
            std::string::npos);
  fo.photometric_gate = false;
  EXPECT_TRUE(fuse(at(10.0), prior_std, {observation(14.0)}, fo, false).used[0].all().item<bool>());
  fo.photometric_margin = -0.1;
  EXPECT_NE(error_of([&] { fo.Check(); }).find("fusion.filter.photometric_margin"), std::string::npos);
}

// Stage 1 (a few steps each) -> train_fusion -> evaluate --mode fused, on a tiny synthetic set.
TEST(TrainFusion, TinyRunTrainsResumesAndEvaluates) {
  const auto dir = temp_dir();
  tiny_driving_dataset(dir + "/data", 9, 6);
  data::DatasetOptions d;
  d.root = dir + "/data";
  d.height = 64;
  d.width = 192;
  d.train_sequences = {"00"};
  d.test_sequences = {"09"};
  d.num_workers = 1;
  train::TrainOptions t;
  t.batch_size = 2;
  t.num_steps = 2;
  t.device = "cpu";
  t.threads = 2;
  train::MonoTrainerOptions mono;
  mono.data = d;
  mono.depth.init_depth = 10;
  mono.pose.source = "gt";
  mono.train = t;
  mono.train.out_dir = dir + "/mono";
  const auto m = train::train_mono(mono);
  train::MvsTrainerOptions mvs;
  mvs.data = d;
  mvs.mvs.num_depths = {16, 8, 4};
  mvs.train = t;
  mvs.train.out_dir = dir + "/mvs";
  const auto v = train::train_mvs(mvs);

  train::FusionTrainerOptions o;
  o.data = d;
  o.data.frame_ids = {0, -1, 1, -2, 2};
  o.depth = mono.depth;
  o.pose.source = "gt";
  o.mvs = mvs.mvs;
  o.fusion.depth_checkpoint = m.checkpoint;
  o.fusion.mvs_checkpoint = v.checkpoint;
  o.fusion.consistency.max_relative_depth_error = 0.05;  // an untrained MVSNet agrees with little
  o.train = t;
  o.train.num_steps = 3;
  o.train.checkpoint_every = 2;
  o.train.out_dir = dir + "/fusion";
  auto part = o;
  part.train.num_steps = 2;
  train::train_fusion(part);
  const size_t cached = static_cast<size_t>(std::distance(std::filesystem::directory_iterator(dir + "/fusion/observations"),
                                                          std::filesystem::directory_iterator{}));
  EXPECT_GE(cached, 2u);
  o.train.resume = true;
  const auto r = train::train_fusion(o);
  EXPECT_EQ(r.steps, 3);
  EXPECT_TRUE(std::isfinite(r.final_loss));
  std::ifstream log(dir + "/fusion/log.csv");
  std::string header;
  std::getline(log, header);
  EXPECT_NE(header.find("nll"), std::string::npos);
  EXPECT_NE(header.find("refined"), std::string::npos);

  eval::FusedEvalOptions eo;
  eo.data = o.data;
  eo.depth = o.depth;
  eo.mvs = o.mvs;
  eo.fusion = o.fusion;
  eo.depth_checkpoint = r.checkpoint;
  eo.mvs_checkpoint = v.checkpoint;
  eo.device = "cpu";
  eo.out_dir = dir + "/eval";
  const auto ev = eval::evaluate_fused(eo);
  EXPECT_EQ(ev.fused.frames.size(), 5u);  // frames 2..6 of 9 have t-2 and t+2
  EXPECT_TRUE(std::isfinite(ev.fused.mean.abs_rel));
  EXPECT_TRUE(std::isfinite(ev.mono.abs_rel));
  EXPECT_TRUE(std::isfinite(ev.after.ause.at("abs_rel")));
  EXPECT_GE(ev.refined_fraction, 0.0);
  EXPECT_FALSE(ev.aligned);
  EXPECT_TRUE(std::filesystem::exists(dir + "/eval/sparsification_abs_rel.png"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/eval/frames.csv"));
  const auto json = eval::fused_json(ev);
  EXPECT_EQ(json.at("inliers_per_frame").get<double>(), ev.inliers_per_frame);
  EXPECT_EQ(json.at("gated_per_frame").get<double>(), ev.gated_per_frame);
  EXPECT_GE(ev.gated_per_frame, 0.0);
  EXPECT_TRUE(json.at("ause_after").is_object());
  EXPECT_EQ(json.at("filter_inputs").begin().key(), "prior_sigma");
  EXPECT_TRUE(json.at("filter_inputs").contains("prior_error_rms"));
  EXPECT_EQ(json.at("scaling"), ev.fused_scaling());
  EXPECT_EQ(json.at("mono").at("scaling"), ev.mono_scaling());
  // The text written to --json parses back to the same document.
  EXPECT_EQ(io::Json::parse(io::json_text(json)), json);
  const auto& fi = ev.filter_inputs;
  for (double v : {fi.prior_sigma, fi.tau, fi.innovation, fi.prior_error, fi.observation_error, fi.prior_error_rms,
                   fi.observation_error_rms}) {
    EXPECT_TRUE(std::isfinite(v) && v >= 0) << v;
  }
  EXPECT_GE(fi.outside_outlier_range, 0.0);
  EXPECT_LE(fi.outside_outlier_range, 1.0);
  if (ev.refined_fraction > 0) {
    EXPECT_GT(fi.tau, 0);
    EXPECT_GT(fi.prior_sigma, 0);
  }

  eval::FusedInferOptions io;
  io.eval = eo;
  io.ply = true;
  // Every frame is written: 2..6 fused, 0, 1, 7, 8 (no full window) with the DepthNet's depth.
  EXPECT_EQ(eval::infer_fused(dir + "/infer", io), 9);
  EXPECT_TRUE(std::filesystem::exists(dir + "/infer/09/000002.png"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/infer/09/000000.png"));
  EXPECT_TRUE(std::filesystem::exists(dir + "/infer/09/000002_std.png"));
  {
    std::ifstream csv(dir + "/infer/09/frames.csv");
    std::string line;
    int fused_rows = 0, rows = 0;
    std::getline(csv, line);
    EXPECT_EQ(line, "index,name,fused,refined_fraction,scale,seconds");
    while (std::getline(csv, line)) {
      ++rows;
      const auto a = line.find(',');
      const auto b = line.find(',', a + 1);
      fused_rows += line.substr(b + 1, 1) == "1";
    }
    EXPECT_EQ(rows, 9);
    EXPECT_EQ(fused_rows, 5);
  }
  EXPECT_TRUE(std::filesystem::exists(dir + "/infer/fused_points.ply"));

  // Missing view-set frames are named.
  auto bad = o;
  bad.data.frame_ids = {0, -1, 1};
  EXPECT_NE(error_of([&] { bad.Check(); }).find("frame offset -2"), std::string::npos);
}

}  // namespace
}  // namespace fd::fusion
