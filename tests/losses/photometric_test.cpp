#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/losses/photometric.h"

namespace fd::losses {
namespace {

// Plain per-pixel SSIM loss with explicit reflection padding, in double.
double reference_ssim_loss(const torch::Tensor& x, const torch::Tensor& y, int64_t b, int64_t c, int64_t i,
                           int64_t j) {
  const int64_t h = x.size(2), w = x.size(3);
  auto reflect = [](int64_t k, int64_t n) { return k < 0 ? -k : (k >= n ? 2 * n - 2 - k : k); };
  double mx = 0, my = 0, xx = 0, yy = 0, xy = 0;
  for (int di = -1; di <= 1; ++di) {
    for (int dj = -1; dj <= 1; ++dj) {
      const double a = x[b][c][reflect(i + di, h)][reflect(j + dj, w)].item<double>();
      const double bb = y[b][c][reflect(i + di, h)][reflect(j + dj, w)].item<double>();
      mx += a / 9;
      my += bb / 9;
      xx += a * a / 9;
      yy += bb * bb / 9;
      xy += a * bb / 9;
    }
  }
  const double c1 = 1e-4, c2 = 9e-4;
  const double sx = xx - mx * mx, sy = yy - my * my, sxy = xy - mx * my;
  const double ssim = (2 * mx * my + c1) * (2 * sxy + c2) / ((mx * mx + my * my + c1) * (sx + sy + c2));
  return std::min(1.0, std::max(0.0, (1 - ssim) / 2));
}

TEST(Ssim, MatchesAPlainReference) {
  auto x = torch::rand({2, 3, 5, 6}, torch::kFloat64);
  auto y = (x + 0.2 * torch::rand({2, 3, 5, 6}, torch::kFloat64)).clamp(0, 1);
  auto loss = ssim_loss(x, y);
  ASSERT_EQ(loss.sizes(), x.sizes());
  for (int64_t b = 0; b < 2; ++b)
    for (int64_t c = 0; c < 3; ++c)
      for (int64_t i = 0; i < 5; ++i)
        for (int64_t j = 0; j < 6; ++j)
          ASSERT_NEAR(loss[b][c][i][j].item<double>(), reference_ssim_loss(x, y, b, c, i, j), 1e-10)
              << b << c << i << j;
  EXPECT_NEAR(ssim_loss(x, x).abs().max().item<double>(), 0, 1e-12);
}

TEST(Photometric, ErrorIsTheWeightedSumOfSsimAndL1) {
  auto x = torch::rand({1, 3, 8, 8}), y = torch::rand({1, 3, 8, 8});
  auto e = photometric_error(x, y, 0.85);
  auto expected = 0.85 * ssim_loss(x, y).mean(1, true) + 0.15 * (x - y).abs().mean(1, true);
  EXPECT_TRUE(torch::allclose(e, expected, 2e-6, 2e-6));
  EXPECT_TRUE(torch::allclose(photometric_error(x, y, 0.0), (x - y).abs().mean(1, true)));
}

// The fused CPU kernel against the tensor-op composition: values and both input gradients, on
// the smallest sizes reflection padding allows, odd sizes, and a non-contiguous input. In float64
// the two agree to rounding; in float32 both carry the cancellation of E[x^2] - E[x]^2, so the
// fused kernel must be about as close to the float64 result as the composition is (3x).
TEST(Photometric, FusedKernelMatchesTheComposition) {
  torch::manual_seed(3);
  const std::vector<std::vector<int64_t>> shapes = {{1, 3, 2, 2}, {2, 3, 2, 5}, {1, 1, 3, 2}, {2, 3, 7, 9},
                                                    {3, 2, 16, 33}};
  struct Result {
    torch::Tensor value, dx, dy;
  };
  auto run = [](bool fused, const torch::Tensor& x0, const torch::Tensor& y0, const torch::Tensor& g,
                double alpha) {
    auto x = x0.clone().requires_grad_(), y = y0.clone().requires_grad_();
    auto e = fused ? photometric_error(x, y, alpha) : photometric_error_composite(x, y, alpha);
    (e * g).sum().backward();
    return Result{e.detach().to(torch::kFloat64), x.grad().to(torch::kFloat64), y.grad().to(torch::kFloat64)};
  };
  auto max_diff = [](const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); };
  for (const auto& shape : shapes) {
    for (double alpha : {0.85, 1.0, 0.3}) {
      auto x = torch::rand(shape, torch::kFloat64);
      auto y = (0.7 * x + 0.3 * torch::rand(shape, torch::kFloat64)).clamp(0, 1);
      auto g = torch::randn({shape[0], 1, shape[2], shape[3]}, torch::kFloat64);
      const Result truth = run(false, x, y, g, alpha), fused64 = run(true, x, y, g, alpha);
      ASSERT_EQ(fused64.value.sizes(), truth.value.sizes());
      EXPECT_LE(max_diff(fused64.value, truth.value), 1e-12) << shape << " alpha " << alpha;
      EXPECT_LE(max_diff(fused64.dx, truth.dx), 1e-10) << shape << " alpha " << alpha;
      EXPECT_LE(max_diff(fused64.dy, truth.dy), 1e-10) << shape << " alpha " << alpha;
      auto xf = x.to(torch::kFloat32), yf = y.to(torch::kFloat32), gf = g.to(torch::kFloat32);
      const Result fused32 = run(true, xf, yf, gf, alpha), composite32 = run(false, xf, yf, gf, alpha);
      EXPECT_LE(max_diff(fused32.value, truth.value), 3 * max_diff(composite32.value, truth.value) + 1e-6)
          << shape << " alpha " << alpha;
      EXPECT_LE(max_diff(fused32.dx, truth.dx), 3 * max_diff(composite32.dx, truth.dx) + 2e-6)
          << shape << " alpha " << alpha;
      EXPECT_LE(max_diff(fused32.dy, truth.dy), 3 * max_diff(composite32.dy, truth.dy) + 2e-6)
          << shape << " alpha " << alpha;
    }
  }
  // A non-contiguous view, and only the first input requiring a gradient.
  auto big = torch::rand({2, 3, 10, 12});
  auto x = big.index({torch::indexing::Slice(), torch::indexing::Slice(), torch::indexing::Slice(1, 9),
                      torch::indexing::Slice(torch::indexing::None, torch::indexing::None, 2)});
  auto y = torch::rand({6, 8, 3, 2}).permute({3, 2, 1, 0});
  auto xg = x.detach().clone().requires_grad_();
  photometric_error(xg, y).sum().backward();
  auto xc = x.detach().clone().requires_grad_();
  photometric_error_composite(xc, y).sum().backward();
  EXPECT_TRUE(torch::allclose(xg.grad(), xc.grad(), 2e-6, 2e-6));
}

// Central differences of a random projection of the fused error (float64).
TEST(Photometric, FusedKernelGradientMatchesFiniteDifferences) {
  torch::manual_seed(5);
  auto x = torch::rand({2, 3, 4, 5}, torch::kFloat64), y = torch::rand({2, 3, 4, 5}, torch::kFloat64);
  auto w = torch::randn({2, 1, 4, 5}, torch::kFloat64);
  auto f = [&](const torch::Tensor& a, const torch::Tensor& b) {
    return (photometric_error(a, b, 0.85) * w).sum().item<double>();
  };
  auto xg = x.clone().requires_grad_(), yg = y.clone().requires_grad_();
  (photometric_error(xg, yg, 0.85) * w).sum().backward();
  const double eps = 1e-6;
  for (int which = 0; which < 2; ++which) {
    const auto& base = which == 0 ? x : y;
    auto grad = (which == 0 ? xg : yg).grad().flatten();
    for (int64_t k = 0; k < base.numel(); ++k) {
      auto plus = base.clone(), minus = base.clone();
      plus.view(-1)[k] += eps;
      minus.view(-1)[k] -= eps;
      const double fd = which == 0 ? (f(plus, y) - f(minus, y)) / (2 * eps) : (f(x, plus) - f(x, minus)) / (2 * eps);
      ASSERT_NEAR(grad[k].item<double>(), fd, 1e-6) << (which == 0 ? "pred" : "target") << " element " << k;
    }
  }
}

TEST(Smoothness, IsZeroForConstantDisparityAndEdgeAware) {
  auto image = torch::zeros({1, 3, 8, 8});
  EXPECT_NEAR(smoothness_loss(torch::full({1, 1, 8, 8}, 0.3), image).item<float>(), 0, 1e-9);
  auto step = torch::zeros({1, 1, 8, 8});
  step.index_put_({torch::indexing::Slice(), torch::indexing::Slice(), torch::indexing::Slice(), torch::indexing::Slice(4)}, 1.0);
  const float flat = smoothness_loss(step, image).item<float>();
  auto edge_image = step.expand({1, 3, 8, 8}).clone();  // the image has the same edge
  const float at_edge = smoothness_loss(step, edge_image).item<float>();
  EXPECT_GT(flat, 0);
  EXPECT_NEAR(at_edge, flat * std::exp(-1.0f), 1e-6);
}

struct PlaneScene {
  torch::Tensor K, inv_K, source, target, src_from_tgt, depth;
};

// A smooth texture seen by a camera translated 0.3 m along x, fronto-parallel plane at 8 m.
PlaneScene plane_scene(int64_t h, int64_t w, torch::Dtype dtype = torch::kFloat32) {
  PlaneScene s;
  s.K = geometry::make_intrinsics(0.58 * w, 0.58 * w, (w - 1) / 2.0, (h - 1) / 2.0).unsqueeze(0).to(dtype);
  s.inv_K = torch::linalg_inv(s.K);
  auto ys = torch::arange(h, dtype).view({1, 1, h, 1}), xs = torch::arange(w, dtype).view({1, 1, 1, w});
  s.source = torch::cat({0.5 + 0.4 * torch::sin(xs * 0.37 + ys * 0.11), 0.5 + 0.4 * torch::cos(xs * 0.23 - ys * 0.29),
                         0.5 + 0.3 * torch::sin(xs * 0.13 + ys * 0.41)},
                        1);
  s.depth = torch::full({1, 1, h, w}, 8.0, dtype);
  s.src_from_tgt = geometry::translation_pose(torch::tensor({{0.3, 0.0, 0.0}}, dtype));
  s.target = geometry::warp_to_target(s.source, s.depth, s.inv_K, s.K, s.src_from_tgt).image;
  return s;
}

torch::Tensor disp_for_depth(const torch::Tensor& depth, double min_depth, double max_depth) {
  const double min_disp = 1 / max_depth, max_disp = 1 / min_depth;
  return (1 / depth - min_disp) / (max_disp - min_disp);
}

TEST(MonoLoss, VanishesAtTheTrueDepthAndGrowsAwayFromIt) {
  const int64_t h = 32, w = 64;
  auto s = plane_scene(h, w);
  MonoLossOptions o;
  o.automask = false;
  o.smoothness = 0;
  auto run = [&](double depth) {
    MonoLossInputs in;
    in.target = s.target;
    in.sources = {s.source};
    in.src_from_tgt = {s.src_from_tgt};
    // Scales 0..3 at their own resolutions: the loss upsamples them to full resolution.
    for (int k = 0; k < 4; ++k) {
      in.disp.push_back(disp_for_depth(torch::full({1, 1, h >> k, w >> k}, depth), o.min_depth, o.max_depth));
    }
    in.K = s.K;
    in.inv_K = s.inv_K;
    return mono_loss(in, o);
  };
  const auto exact = run(8.0);
  EXPECT_LT(exact.total.item<float>(), 1e-4);
  EXPECT_EQ(exact.reprojection.size(), 4u);
  EXPECT_GT(run(4.0).total.item<float>(), 50 * std::max(exact.total.item<float>(), 1e-5f));
}

TEST(MonoLoss, PerPixelMinimumIgnoresASourceThatDoesNotMatch) {
  const int64_t h = 32, w = 64;
  auto s = plane_scene(h, w);
  MonoLossOptions o;
  o.automask = false;
  o.smoothness = 0;
  MonoLossInputs in;
  in.target = s.target;
  in.sources = {torch::rand_like(s.source), s.source};  // the first source is noise
  in.src_from_tgt = {s.src_from_tgt, s.src_from_tgt};
  in.disp = {disp_for_depth(torch::full({1, 1, h, w}, 8.0), o.min_depth, o.max_depth)};
  in.K = s.K;
  in.inv_K = s.inv_K;
  EXPECT_LT(mono_loss(in, o).total.item<float>(), 1e-4);
  in.sources = {torch::rand_like(s.source)};
  in.src_from_tgt = {s.src_from_tgt};
  EXPECT_GT(mono_loss(in, o).total.item<float>(), 0.1);
}

TEST(MonoLoss, AveragesScalesAndWeightsSmoothnessByScale) {
  const int64_t h = 32, w = 64;
  auto s = plane_scene(h, w);
  MonoLossOptions o;
  o.automask = false;  // no noise: the reprojection part is deterministic
  MonoLossInputs in;
  in.target = s.target;
  in.sources = {s.source};
  in.src_from_tgt = {s.src_from_tgt};
  in.K = s.K;
  in.inv_K = s.inv_K;
  auto ripple = [&](int k) {
    auto d = disp_for_depth(torch::full({1, 1, h >> k, w >> k}, 8.0), o.min_depth, o.max_depth);
    return d * (1 + 0.2 * torch::sin(torch::arange(w >> k, torch::kFloat32) * 0.7).view({1, 1, 1, -1}));
  };
  in.disp = {ripple(0), ripple(1), ripple(2)};
  o.smoothness = 0;
  const double reprojection = mono_loss(in, o).total.item<double>();
  o.smoothness = 0.5;
  const double total = mono_loss(in, o).total.item<double>();
  namespace F = torch::nn::functional;
  double expected = 0;
  for (int k = 0; k < 3; ++k) {
    auto image = k == 0 ? s.target : F::avg_pool2d(s.target, F::AvgPool2dFuncOptions(1 << k).stride(1 << k));
    auto d = in.disp[k];
    expected += 0.5 / (1 << k) * smoothness_loss(d / d.mean({2, 3}, true), image).item<double>();
  }
  expected /= 3;  // the mean over scales
  ASSERT_GT(expected, 1e-3);
  EXPECT_NEAR(total - reprojection, expected, 1e-4 * expected);
}

TEST(MonoLoss, AutomaskDropsPixelsThatAStaticSourceExplains) {
  const int64_t h = 32, w = 64;
  auto s = plane_scene(h, w);
  MonoLossInputs in;
  in.target = s.target;
  in.sources = {s.target.clone()};  // the "source" did not move: identity explains everything
  in.src_from_tgt = {s.src_from_tgt};
  in.disp = {disp_for_depth(torch::full({1, 1, h, w}, 8.0), 0.1, 100)};
  in.K = s.K;
  in.inv_K = s.inv_K;
  MonoLossOptions o;
  auto masked = mono_loss(in, o);
  EXPECT_LT(masked.automask_fraction, 0.05);
  o.automask = false;
  auto unmasked = mono_loss(in, o);
  EXPECT_GT(unmasked.total.item<float>(), masked.total.item<float>());
}

TEST(Warp, GradientWithRespectToDepthMatchesFiniteDifferences) {
  const int64_t h = 12, w = 20;
  auto s = plane_scene(h, w, torch::kFloat64);
  auto depth = (s.depth + 0.5 * torch::rand({1, 1, h, w}, torch::kFloat64)).requires_grad_(true);
  auto weights = torch::rand({1, 3, h, w}, torch::kFloat64);
  auto f = [&](const torch::Tensor& d) {
    return (geometry::warp_to_target(s.source, d, s.inv_K, s.K, s.src_from_tgt).image * weights).sum();
  };
  f(depth).backward();
  auto grad = depth.grad();
  const double eps = 1e-6;
  for (auto [i, j] : {std::pair<int, int>{3, 4}, {6, 10}, {8, 15}}) {
    auto p = depth.detach().clone(), m = depth.detach().clone();
    p[0][0][i][j] += eps;
    m[0][0][i][j] -= eps;
    const double numeric = (f(p).item<double>() - f(m).item<double>()) / (2 * eps);
    EXPECT_NEAR(grad[0][0][i][j].item<double>(), numeric, 1e-6 + 1e-4 * std::abs(numeric)) << i << "," << j;
  }
}

}  // namespace
}  // namespace fd::losses
