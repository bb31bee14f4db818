#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdint>
#include <functional>
#include <set>
#include <stdexcept>
#include <string>
#include <vector>

#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/options.h"
#include "fusiondepth/train/loop.h"
#include "test_utils.h"

namespace fd::nets {
namespace {

using fd::testing::error_of;
using torch::indexing::Slice;

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

std::vector<int64_t> dims(const torch::Tensor& t) { return t.sizes().vec(); }

double max_abs(const torch::Tensor& t) { return t.abs().max().item<double>(); }

torch::Tensor batch_K(double fx, double fy, double cx, double cy) {
  return geometry::make_intrinsics(fx, fy, cx, cy).unsqueeze(0);
}

torch::Tensor row3(double x, double y, double z) {
  return torch::tensor({x, y, z}, torch::kFloat64).to(torch::kFloat32).view({1, 3});
}

// [1,D,h,w] planes at the given depths.
torch::Tensor planes(const std::vector<double>& depths, int64_t h, int64_t w) {
  auto out = torch::empty({1, static_cast<int64_t>(depths.size()), h, w});
  for (size_t j = 0; j < depths.size(); ++j) {
    out.select(1, static_cast<int64_t>(j)).fill_(depths[j]);
  }
  return out;
}

CascadeMvsOptions tiny_options() {
  CascadeMvsOptions o;
  o.num_depths = {8, 4, 2};
  o.interval_ratios = {4, 2, 1};
  o.depth_min = 2.0;
  o.depth_max = 80.0;
  return o;
}

// Hypotheses along D (at one pixel) as doubles.
std::vector<double> along_d(const torch::Tensor& hyp, int64_t v, int64_t u) {
  auto col = hyp.index({0, Slice(), v, u}).to(torch::kFloat64).contiguous();
  return std::vector<double>(col.data_ptr<double>(), col.data_ptr<double>() + col.numel());
}

// Runs `net` (in eval mode) on a random reference and two sources (0.3 m to the right and at
// `second`) with fast(true), then with fast(false), and expects the same probabilities and depths
// at every stage: a faster path against the one it replaces.
void expect_same_forward(CascadeMvsNet& net, int64_t H, int64_t W, const torch::Tensor& second,
                         const std::function<void(bool)>& fast) {
  net->eval();
  const auto K = batch_K(30.0, 30.0, 0.5 * (W - 1), 0.5 * (H - 1));
  const auto ref = torch::rand({1, 3, H, W});
  const std::vector<torch::Tensor> srcs = {torch::rand({1, 3, H, W}), torch::rand({1, 3, H, W})};
  const std::vector<torch::Tensor> poses = {geometry::translation_pose(row3(0.3, 0.0, 0.0)),
                                            geometry::translation_pose(second)};
  torch::NoGradGuard no_grad;
  fast(true);
  const auto a = net->forward(ref, srcs, K, poses);
  fast(false);
  const auto b = net->forward(ref, srcs, K, poses);
  fast(true);
  ASSERT_EQ(a.stages.size(), b.stages.size());
  for (size_t k = 0; k < a.stages.size(); ++k) {
    const auto& p = a.stages[k].probability;
    const auto& q = b.stages[k].probability;
    EXPECT_TRUE(torch::allclose(p, q, 1e-4, 1e-5)) << "stage " << k << ": max |diff| " << max_abs(p - q);
    EXPECT_TRUE(torch::allclose(a.stages[k].depth, b.stages[k].depth, 1e-4, 1e-4)) << "stage " << k;
  }
}

// ---------------------------------------------------------------------------------------------
// homography_warp

TEST(CascadeMvsWarp, FrontoParallelPlaneShiftsByFocalTimesBaselineOverDepth) {
  const int64_t c = 3, h = 8, w = 16;
  auto src = torch::rand({1, c, h, w});
  auto K = batch_K(8.0, 8.0, 7.5, 3.5);
  // The source camera sits at x = -1 in the reference frame: a reference point X appears at
  // X + (1,0,0) there, i.e. at u + fx * 1 / Z: shifts of 4, 2 and 1 pixels at Z = 2, 4, 8.
  auto src_from_ref = geometry::translation_pose(row3(1.0, 0.0, 0.0));
  const std::vector<double> depths = {2.0, 4.0, 8.0};
  auto warped = homography_warp(src, K, K, src_from_ref, planes(depths, h, w));
  ASSERT_EQ(dims(warped), (std::vector<int64_t>{1, c, 3, h, w}));
  for (size_t j = 0; j < depths.size(); ++j) {
    const auto shift = static_cast<int64_t>(std::lround(8.0 * 1.0 / depths[j]));
    auto plane = warped.select(2, static_cast<int64_t>(j));  // [1,C,h,w]
    EXPECT_LT(max_abs(plane.slice(3, 0, w - shift) - src.slice(3, shift, w)), 1e-4)
        << "plane " << j << " (shift " << shift << ")";
    // Beyond the source's right border: zero padding.
    EXPECT_LT(max_abs(plane.slice(3, w - shift, w)), 1e-4) << "plane " << j;
  }
}

TEST(CascadeMvsWarp, IdentityPoseReturnsTheFeatureAtAnyDepth) {
  const int64_t h = 8, w = 16;
  auto src = torch::rand({2, 4, h, w});
  auto K = batch_K(10.0, 12.0, 7.0, 4.0).expand({2, 4, 4}).contiguous();
  auto identity = torch::eye(4).unsqueeze(0).expand({2, 4, 4}).contiguous();
  auto hyp = torch::rand({2, 5, h, w}) * 9.0 + 1.0;
  auto warped = homography_warp(src, K, K, identity, hyp);
  ASSERT_EQ(dims(warped), (std::vector<int64_t>{2, 4, 5, h, w}));
  for (int64_t j = 0; j < 5; ++j) {
    EXPECT_LT(max_abs(warped.select(2, j) - src), 1e-5) << "plane " << j;
  }
}

// Against the per-pixel depth warp of projection.h (zeros padding), one plane at a time, with a
// rotation, a translation and different intrinsics for the two cameras.
TEST(CascadeMvsWarp, MatchesDepthWarpForEachHypothesis) {
  const int64_t h = 8, w = 16;
  auto src = torch::rand({1, 3, h, w});
  auto K_ref = batch_K(10.0, 11.0, 7.5, 3.5);
  auto K_src = batch_K(9.0, 10.0, 8.0, 4.0);
  auto pose = geometry::pose_from_axis_angle(row3(0.02, -0.03, 0.01), row3(0.3, -0.1, 0.05));
  auto hyp = torch::rand({1, 3, h, w}) * 4.0 + 2.0;
  auto warped = homography_warp(src, K_src, K_ref, pose, hyp);
  auto inv_K_ref = torch::linalg_inv(K_ref.to(torch::kFloat64)).to(torch::kFloat32);
  for (int64_t j = 0; j < 3; ++j) {
    auto depth = hyp.slice(1, j, j + 1).contiguous();
    auto expected = geometry::warp_to_target(src, depth, inv_K_ref, K_src, pose, "zeros").image;
    EXPECT_LT(max_abs(warped.select(2, j) - expected), 1e-4) << "plane " << j;
  }
}

// ---------------------------------------------------------------------------------------------
// regress_depth, probability_entropy

TEST(CascadeMvsRegress, OneHotSelectsTheHypothesisUniformGivesTheMean) {
  auto hyp = torch::rand({2, 5, 3, 4}) * 10.0 + 1.0;
  auto index = torch::randint(0, 5, {2, 1, 3, 4}, torch::kLong);
  auto one_hot = torch::zeros({2, 5, 3, 4}).scatter_(1, index, 1.0);
  auto depth = regress_depth(one_hot, hyp);
  ASSERT_EQ(dims(depth), (std::vector<int64_t>{2, 1, 3, 4}));
  EXPECT_TRUE(torch::equal(depth, hyp.gather(1, index)));
  auto uniform = torch::full({2, 5, 3, 4}, 0.2);
  EXPECT_LT(max_abs(regress_depth(uniform, hyp) - hyp.mean(1, /*keepdim=*/true)), 1e-4);
}

TEST(CascadeMvsEntropy, UniformOneHotAndHandComputedCases) {
  const int64_t d = 6;
  auto uniform = torch::full({1, d, 2, 3}, 1.0 / d);
  auto e = probability_entropy(uniform);
  ASSERT_EQ(dims(e), (std::vector<int64_t>{1, 1, 2, 3}));
  EXPECT_LT(max_abs(e - std::log(static_cast<double>(d))), 1e-5);

  auto index = torch::randint(0, d, {1, 1, 2, 3}, torch::kLong);
  auto one_hot = torch::zeros({1, d, 2, 3}).scatter_(1, index, 1.0).requires_grad_(true);
  auto e0 = probability_entropy(one_hot);
  EXPECT_FALSE(torch::isnan(e0).any().item<bool>());
  EXPECT_LT(max_abs(e0), 1e-7);
  e0.sum().backward();
  EXPECT_TRUE(torch::isfinite(one_hot.grad()).all().item<bool>());

  auto p = torch::tensor({0.5, 0.25, 0.25}, torch::kFloat64).view({1, 3, 1, 1});
  // 0.5 ln 2 + 2 * 0.25 ln 4 = 1.5 ln 2
  EXPECT_NEAR(probability_entropy(p).item<double>(), 1.5 * std::log(2.0), 1e-12);
}

// ---------------------------------------------------------------------------------------------
// Depth hypotheses

TEST(CascadeMvsHypotheses, InitialSpansTheRangeUniformlyInTheSampledQuantity) {
  auto inv = depth_hypotheses_initial(2, 5, 3, 4, 2.0, 80.0, "inverse", torch::kFloat32);
  ASSERT_EQ(dims(inv), (std::vector<int64_t>{2, 5, 3, 4}));
  EXPECT_EQ(inv.scalar_type(), torch::kFloat32);
  EXPECT_EQ(max_abs(inv - inv.index({Slice(0, 1), Slice(), Slice(0, 1), Slice(0, 1)})), 0.0)
      << "the same at every pixel";
  auto v = along_d(inv, 2, 3);
  EXPECT_NEAR(v.front(), 2.0, 1e-5);
  EXPECT_NEAR(v.back(), 80.0, 1e-4);
  const double inv_step = (1.0 / 80.0 - 1.0 / 2.0) / 4.0;
  for (size_t j = 1; j < v.size(); ++j) {
    EXPECT_NEAR(1.0 / v[j] - 1.0 / v[j - 1], inv_step, 1e-6) << j;
  }

  auto uni = depth_hypotheses_initial(1, 5, 2, 2, 2.0, 80.0, "uniform", torch::kFloat32);
  auto u = along_d(uni, 1, 0);
  EXPECT_NEAR(u.front(), 2.0, 1e-5);
  EXPECT_NEAR(u.back(), 80.0, 1e-4);
  for (size_t j = 1; j < u.size(); ++j) EXPECT_NEAR(u[j] - u[j - 1], 19.5, 1e-4) << j;

  EXPECT_TRUE(contains(error_of([] {
                         depth_hypotheses_initial(1, 5, 2, 2, 2.0, 80.0, "log", torch::kFloat32);
                       }),
                       "sampling"));
}

TEST(CascadeMvsHypotheses, AroundIsCentredOnThePreviousDepth) {
  auto prev = torch::full({1, 1, 2, 3}, 30.0);
  // Even D, uniform: prev lies halfway between the two middle hypotheses.
  auto even = depth_hypotheses_around(prev, 4, 0.5, 2.0, 80.0, "uniform");
  ASSERT_EQ(dims(even), (std::vector<int64_t>{1, 4, 2, 3}));
  const std::vector<double> expected = {29.25, 29.75, 30.25, 30.75};
  const auto e = along_d(even, 1, 2);
  for (size_t j = 0; j < 4; ++j) EXPECT_NEAR(e[j], expected[j], 1e-5) << j;
  // Odd D: the middle hypothesis is prev.
  const auto odd = along_d(depth_hypotheses_around(prev, 5, 0.5, 2.0, 80.0, "uniform"), 0, 0);
  EXPECT_NEAR(odd[2], 30.0, 1e-5);
  EXPECT_NEAR(odd[3] - odd[2], 0.5, 1e-5);
  // Inverse: steps of the interval in 1/d around 1/prev, depth increasing.
  const auto inv = along_d(depth_hypotheses_around(prev, 4, 0.002, 2.0, 80.0, "inverse"), 0, 1);
  for (size_t j = 0; j < 4; ++j) {
    EXPECT_NEAR(1.0 / inv[j], 1.0 / 30.0 + (1.5 - static_cast<double>(j)) * 0.002, 1e-6) << j;
  }
  // A different centre per pixel (mean over D = prev for uniform sampling).
  auto prevs = torch::rand({2, 1, 3, 4}) * 40.0 + 10.0;
  auto hyp = depth_hypotheses_around(prevs, 6, 1.0, 2.0, 80.0, "uniform");
  EXPECT_LT(max_abs(hyp.mean(1, /*keepdim=*/true) - prevs), 1e-4);
}

TEST(CascadeMvsHypotheses, AroundShiftsTheWindowInsideTheRange) {
  const double dmin = 2.0, dmax = 80.0;
  for (const std::string sampling : {"uniform", "inverse"}) {
    const double interval = sampling == "uniform" ? 2.0 : 0.01;
    auto prev = torch::tensor({2.0, 2.1, 40.0, 79.9, 80.0}, torch::kFloat64)
                    .to(torch::kFloat32)
                    .view({1, 1, 1, 5});
    auto hyp = depth_hypotheses_around(prev, 8, interval, dmin, dmax, sampling);
    ASSERT_EQ(dims(hyp), (std::vector<int64_t>{1, 8, 1, 5}));
    EXPECT_GE(hyp.min().item<double>(), dmin) << sampling;
    EXPECT_LE(hyp.max().item<double>(), dmax) << sampling;
    auto steps = hyp.slice(1, 1, 8) - hyp.slice(1, 0, 7);
    EXPECT_GT(steps.min().item<double>(), 1e-4) << sampling << ": 8 distinct increasing values";
    // At the ends the window starts (ends) at the range's bound.
    EXPECT_NEAR(along_d(hyp, 0, 0).front(), dmin, 1e-4) << sampling;
    EXPECT_NEAR(along_d(hyp, 0, 4).back(), dmax, 1e-3) << sampling;
    // Inside the range it keeps its full width: (D-1) intervals.
    const auto mid = along_d(hyp, 0, 2);
    const double width = sampling == "uniform" ? mid.back() - mid.front()
                                               : 1.0 / mid.front() - 1.0 / mid.back();
    EXPECT_NEAR(width, 7 * interval, 1e-4) << sampling;
  }
  // A window longer than the range is shrunk to the range.
  auto wide = depth_hypotheses_around(torch::full({1, 1, 1, 1}, 40.0), 8, 20.0, dmin, dmax,
                                      "uniform");
  const auto v = along_d(wide, 0, 0);
  EXPECT_NEAR(v.front(), dmin, 1e-4);
  EXPECT_NEAR(v.back(), dmax, 1e-4);
}

// ---------------------------------------------------------------------------------------------
// The network

void expect_valid_output(const MvsOutput& out, const CascadeMvsOptions& o, int64_t b, int64_t H,
                         int64_t W) {
  ASSERT_EQ(out.stages.size(), 3u);
  for (size_t k = 0; k < 3; ++k) {
    const auto& st = out.stages[k];
    const int64_t scale = int64_t{4} >> k;  // 4, 2, 1
    const int64_t h = H / scale, w = W / scale, d = o.num_depths[k];
    const std::vector<int64_t> map = {b, 1, h, w}, volume = {b, d, h, w};
    EXPECT_EQ(dims(st.depth), map) << "stage " << k;
    EXPECT_EQ(dims(st.entropy), map) << "stage " << k;
    EXPECT_EQ(dims(st.confidence), map) << "stage " << k;
    EXPECT_EQ(dims(st.probability), volume) << "stage " << k;
    EXPECT_EQ(dims(st.hypotheses), volume) << "stage " << k;
    ASSERT_TRUE(st.log_var.defined()) << "stage " << k;
    EXPECT_EQ(dims(st.log_var), map) << "stage " << k;
    EXPECT_TRUE(torch::isfinite(st.log_var).all().item<bool>()) << "stage " << k;
    EXPECT_GE(st.depth.min().item<double>(), o.depth_min - 1e-3) << "stage " << k;
    EXPECT_LE(st.depth.max().item<double>(), o.depth_max + 1e-3) << "stage " << k;
    EXPECT_LT(max_abs(st.probability.sum(1) - 1.0), 1e-5) << "stage " << k;
    EXPECT_GE(st.hypotheses.min().item<double>(), o.depth_min) << "stage " << k;
    EXPECT_LE(st.hypotheses.max().item<double>(), o.depth_max) << "stage " << k;
    auto steps = st.hypotheses.slice(1, 1, d) - st.hypotheses.slice(1, 0, d - 1);
    EXPECT_GT(steps.min().item<double>(), 0.0) << "stage " << k;
    EXPECT_GE(st.entropy.min().item<double>(), -1e-6) << "stage " << k;
    EXPECT_LE(st.entropy.max().item<double>(), std::log(static_cast<double>(d)) + 1e-4)
        << "stage " << k;
    EXPECT_GE(st.confidence.min().item<double>(), 0.0) << "stage " << k;
    EXPECT_LE(st.confidence.max().item<double>(), 1.0 + 1e-5) << "stage " << k;
  }
}

TEST(CascadeMvsNet, ForwardShapesWithOneAndTwoSources) {
  const auto o = tiny_options();
  CascadeMvsNet net(o);
  const int64_t b = 1, H = 32, W = 64;
  auto K = batch_K(40.0, 40.0, 31.5, 15.5);
  auto ref = torch::rand({b, 3, H, W});
  const std::vector<torch::Tensor> srcs = {torch::rand({b, 3, H, W}), torch::rand({b, 3, H, W})};
  const std::vector<torch::Tensor> poses = {geometry::translation_pose(row3(0.3, 0.0, 0.0)),
                                            geometry::translation_pose(row3(-0.3, 0.0, 0.1))};
  torch::NoGradGuard no_grad;
  {
    SCOPED_TRACE("S = 1, training mode");
    net->train();
    expect_valid_output(net->forward(ref, {srcs[0]}, K, {poses[0]}), o, b, H, W);
  }
  {
    SCOPED_TRACE("S = 2, eval mode");
    net->eval();
    expect_valid_output(net->forward(ref, srcs, K, poses), o, b, H, W);
  }
}

// In inference on CPU the 3D U-Net runs on oneDNN at any batch size (its convolutions, and the
// transposed ones as eight convolutions by output parity); with oneDNN switched off, ATen's own
// kernels give the same volumes. Odd volume sizes (9x13 at 1/4 of 36x52) exercise the crops.
TEST(CascadeMvsNet, OneDnnInferenceMatchesAtensKernels) {
  torch::manual_seed(7);
  auto o = tiny_options();
  o.num_depths = {12, 6, 4};
  CascadeMvsNet net(o);
  expect_same_forward(net, 36, 52, row3(-0.3, 0.0, 0.1), [](bool on) { at::globalContext().setUserEnabledMkldnn(on); });
}

TEST(CascadeMvsCostVolume, FusedKernelMatchesTheCompositionBehindAndOutsideTheSource) {
  torch::manual_seed(11);
  const int64_t B = 2, C = 5, h = 7, w = 11, D = 6;
  const auto ref = torch::randn({B, C, h, w});
  const std::vector<torch::Tensor> sources = {torch::randn({B, C, h, w}), torch::randn({B, C, h, w})};
  auto K = torch::cat({batch_K(9.0, 8.0, 5.0, 3.0), batch_K(7.0, 7.5, 4.5, 3.5)}, 0);
  // Source 0 sideways and rotated about y; source 1 three metres ahead, so that hypotheses
  // nearer than 3 m fall behind it.
  auto rot = torch::eye(4).unsqueeze(0).repeat({B, 1, 1});
  const double a = 0.2;
  rot.index_put_({Slice(), 0, 0}, std::cos(a));
  rot.index_put_({Slice(), 0, 2}, std::sin(a));
  rot.index_put_({Slice(), 2, 0}, -std::sin(a));
  rot.index_put_({Slice(), 2, 2}, std::cos(a));
  rot.index_put_({Slice(), 0, 3}, 0.4);
  const std::vector<torch::Tensor> poses = {rot, geometry::translation_pose(row3(0.1, 0.0, -3.0)).repeat({B, 1, 1})};
  const auto hyp = 0.5 + 19.5 * torch::rand({B, D, h, w});
  ASSERT_GT((hyp < 3.0).sum().item<int64_t>(), 0);
  torch::NoGradGuard no_grad;
  const auto fused = variance_volume(ref, sources, K, poses, hyp);
  const auto composite = variance_volume(ref, sources, K, poses, hyp, /*fused=*/false);
  ASSERT_EQ(dims(fused), (std::vector<int64_t>{B, C, D, h, w}));
  EXPECT_TRUE(torch::allclose(fused, composite, 1e-4, 1e-5)) << "max |diff| " << max_abs(fused - composite);
  // The composition is homography_warp's: check one entry by hand too (sample 1, source 1 behind
  // at a near hypothesis contributes zero).
  auto near = hyp.clone();
  near.fill_(1.0);
  const auto v = variance_volume(ref, {sources[1]}, K, {poses[1]}, near);
  const auto r = ref.unsqueeze(2).expand({B, C, D, h, w});
  EXPECT_TRUE(torch::allclose(v, r.pow(2) / 4, 1e-5, 1e-6));  // values (f, 0): variance f^2 / 4
}

TEST(CascadeMvsCostVolume, IdentityPoseGivesTheHandComputedVariance) {
  torch::manual_seed(12);
  const int64_t C = 3, h = 6, w = 9;
  const auto ref = torch::randn({1, C, h, w});
  const auto K = batch_K(8.0, 8.0, 4.0, 2.5);
  const auto eye = torch::eye(4).unsqueeze(0);
  const auto hyp = planes({1.0, 4.0, 30.0}, h, w);
  torch::NoGradGuard no_grad;
  // Views f and f + 2: variance ((1)^2 + (1)^2) / 2 = 1 everywhere, at every depth.
  auto v = variance_volume(ref, {ref + 2.0}, K, {eye}, hyp);
  EXPECT_LT(max_abs(v - 1.0), 1e-4);
  // Views f, f, f + 3: mean f + 1, variance (1 + 1 + 4) / 3 = 2.
  v = variance_volume(ref, {ref, ref + 3.0}, K, {eye, eye}, hyp);
  EXPECT_LT(max_abs(v - 2.0), 1e-4);
  // With gradients the composition runs and the volume is differentiable in the features.
  torch::GradMode::set_enabled(true);
  auto leaf = ref.clone().requires_grad_(true);
  auto g = variance_volume(leaf, {ref + 2.0}, K, {eye}, hyp);
  EXPECT_TRUE(g.requires_grad());
  torch::GradMode::set_enabled(false);
}

TEST(CascadeMvsNet, FusedCostVolumeGivesTheSameForward) {
  torch::manual_seed(13);
  CascadeMvsNet net(tiny_options());
  expect_same_forward(net, 32, 44, row3(-0.2, 0.0, -1.0), [&](bool on) { net->set_fused_cost_volume(on); });
}

TEST(CascadeMvsNet, GradientsReachThePyramidTheRegulariserAndTheHead) {
  CascadeMvsNet net(tiny_options());
  net->train();
  const int64_t H = 32, W = 64;
  auto K = batch_K(40.0, 40.0, 31.5, 15.5);
  auto out = net->forward(torch::rand({1, 3, H, W}), {torch::rand({1, 3, H, W})}, K,
                          {geometry::translation_pose(row3(0.3, 0.0, 0.0))});
  const auto& last = out.stages.back();
  (last.depth.mean() + last.log_var.mean()).backward();
  bool feature = false, cost_reg = false, head = false;
  for (const auto& item : net->named_parameters()) {
    const auto& grad = item.value().grad();
    if (!grad.defined()) continue;
    ASSERT_TRUE(torch::isfinite(grad).all().item<bool>()) << item.key();
    const bool nonzero = grad.abs().sum().item<double>() > 0;
    const auto& key = item.key();
    if (key.rfind("feature.", 0) == 0) feature = feature || nonzero;
    if (key.rfind("cost_reg_2.", 0) == 0) cost_reg = cost_reg || nonzero;
    if (key.rfind("uncertainty_2.", 0) == 0) head = head || nonzero;
  }
  EXPECT_TRUE(feature);
  EXPECT_TRUE(cost_reg);
  EXPECT_TRUE(head);
}

// The plane-sweep warp keeps its geometry in the feature's dtype under autocast: the same bits as
// without (a bfloat16 matmul of the rays would move the samples by up to a pixel).
TEST(CascadeMvsWarp, AutocastLeavesTheWarpInFloat32) {
  torch::manual_seed(5);
  auto feature = torch::rand({1, 4, 12, 20});
  auto K = batch_K(17.3, 17.9, 9.7, 5.3);
  auto pose = geometry::pose_from_axis_angle(torch::tensor({{0.03f, -0.05f, 0.02f}}),
                                             torch::tensor({{0.31f, -0.07f, 0.13f}}), false);
  auto hyp = planes({2.7, 5.3, 11.9}, 12, 20);
  const auto plain = homography_warp(feature, K, K, pose, hyp);
  torch::Tensor cast;
  {
    train::AutocastGuard autocast(true, torch::Device(torch::kCPU));
    ASSERT_EQ(torch::matmul(K, K).scalar_type(), torch::kBFloat16);  // autocast is on
    cast = homography_warp(feature, K, K, pose, hyp);
  }
  EXPECT_EQ(cast.scalar_type(), torch::kFloat32);
  EXPECT_TRUE(torch::equal(cast, plain));
}

// train.autocast: bf16 runs the pyramid and the cost regularisation's convolutions in bfloat16
// and the rest in float32: every output is float32 and valid (a bfloat16 softmax would miss a sum
// of 1 by ~1e-3), the depth differs from the float32 run's (the convolutions did run in bfloat16)
// by little, and every stage's gradient reaches the pyramid, the regulariser and the head.
TEST(CascadeMvsNet, Bf16AutocastRunsTheConvolutionsInBf16AndTheRestInFloat32) {
  const auto o = tiny_options();
  CascadeMvsNet net(o);
  net->train();  // batch statistics: a fresh network's running ones give a flat first-stage cost
  const int64_t b = 2, H = 32, W = 64;
  auto K = batch_K(40.0, 40.0, 31.5, 15.5).expand({b, -1, -1}).contiguous();
  torch::manual_seed(3);
  auto ref = torch::rand({b, 3, H, W});
  const std::vector<torch::Tensor> srcs = {torch::rand({b, 3, H, W})};
  const std::vector<torch::Tensor> poses = {
      geometry::translation_pose(row3(0.3, 0.0, 0.0)).expand({b, -1, -1}).contiguous()};
  MvsOutput f32, bf16;
  {
    torch::NoGradGuard no_grad;
    f32 = net->forward(ref, srcs, K, poses);
    train::AutocastGuard autocast(true, torch::Device(torch::kCPU));
    bf16 = net->forward(ref, srcs, K, poses);
  }
  expect_valid_output(bf16, o, b, H, W);
  for (size_t k = 0; k < bf16.stages.size(); ++k) {
    const auto& st = bf16.stages[k];
    for (const auto* t :
         {&st.depth, &st.probability, &st.hypotheses, &st.entropy, &st.log_var, &st.confidence}) {
      EXPECT_EQ(t->scalar_type(), torch::kFloat32) << "stage " << k;
    }
  }
  const auto diff = (bf16.stages.back().depth - f32.stages.back().depth).abs();
  EXPECT_GT(diff.max().item<double>(), 0.0) << "the convolutions did not run in bfloat16";
  // Depth lies in [2, 80]: bfloat16 logits (8 bits of mantissa) move it by a fraction of that.
  EXPECT_LT(diff.mean().item<double>(), 0.02 * (o.depth_max - o.depth_min));

  torch::Tensor loss = torch::zeros({});
  {
    train::AutocastGuard autocast(true, torch::Device(torch::kCPU));
    const auto out = net->forward(ref, srcs, K, poses);
    for (const auto& st : out.stages) loss = loss + st.depth.mean() + st.log_var.mean();
  }
  EXPECT_EQ(loss.scalar_type(), torch::kFloat32);
  loss.backward();
  std::set<std::string> reached;
  for (const auto& item : net->named_parameters()) {
    const auto& grad = item.value().grad();
    if (!grad.defined()) continue;
    EXPECT_TRUE(torch::isfinite(grad).all().item<bool>()) << item.key();
    if (grad.abs().sum().item<double>() > 0) reached.insert(item.key().substr(0, item.key().find('.')));
  }
  for (const char* module : {"feature", "cost_reg_0", "cost_reg_1", "cost_reg_2", "uncertainty_0",
                             "uncertainty_1", "uncertainty_2"}) {
    EXPECT_EQ(reached.count(module), 1u) << module;
  }
}

TEST(CascadeMvsNet, WithoutUncertaintyAndBadInputs) {
  auto o = tiny_options();
  o.uncertainty = false;
  CascadeMvsNet net(o);
  for (const auto& item : net->named_parameters()) {
    EXPECT_FALSE(contains(item.key(), "uncertainty")) << item.key();
  }
  auto K = batch_K(40.0, 40.0, 31.5, 15.5);
  auto pose = geometry::translation_pose(row3(0.3, 0.0, 0.0));
  torch::NoGradGuard no_grad;
  net->eval();
  const auto out =
      net->forward(torch::rand({1, 3, 32, 32}), {torch::rand({1, 3, 32, 32})}, K, {pose});
  ASSERT_EQ(out.stages.size(), 3u);
  for (const auto& st : out.stages) EXPECT_FALSE(st.log_var.defined());

  EXPECT_TRUE(contains(error_of([&] {
                         net->forward(torch::rand({1, 3, 30, 32}), {torch::rand({1, 3, 30, 32})},
                                      K, {pose});
                       }),
                       "multiples of 4"));
  EXPECT_TRUE(contains(error_of([&] { net->forward(torch::rand({1, 3, 32, 32}), {}, K, {}); }),
                       "at least one source"));
  EXPECT_TRUE(contains(error_of([&] {
                         net->forward(torch::rand({1, 3, 32, 32}), {torch::rand({1, 3, 32, 32})},
                                      K, {});
                       }),
                       "poses"));
}

// ---------------------------------------------------------------------------------------------
// Options

TEST(CascadeMvsOptions, CheckRejectsBadValuesNamingTheKey) {
  EXPECT_NO_THROW(CascadeMvsOptions().Check());
  EXPECT_NO_THROW(tiny_options().Check());
  const auto expect_rejected = [](const CascadeMvsOptions& o, const std::string& key) {
    EXPECT_THROW(o.Check(), std::invalid_argument) << key;
    const auto message = error_of([&] { o.Check(); });
    EXPECT_TRUE(contains(message, "model.mvs." + key)) << message;
  };
  CascadeMvsOptions o;
  o.interval_ratios = {4, 2};
  expect_rejected(o, "interval_ratios");
  o = CascadeMvsOptions();
  o.num_depths = {48, 32};
  o.interval_ratios = {4, 2};
  expect_rejected(o, "num_depths");
  o = CascadeMvsOptions();
  o.num_depths = {48, 1, 8};
  expect_rejected(o, "num_depths");
  o = CascadeMvsOptions();
  o.interval_ratios = {4, 0, 1};
  expect_rejected(o, "interval_ratios");
  o = CascadeMvsOptions();
  o.depth_min = 80.0;
  o.depth_max = 80.0;
  expect_rejected(o, "depth_max");
  o = CascadeMvsOptions();
  o.depth_min = 0.0;
  expect_rejected(o, "depth_min");
  o = CascadeMvsOptions();
  o.sampling = "log";
  expect_rejected(o, "sampling");
  o = CascadeMvsOptions();
  o.base_channels = 0;
  expect_rejected(o, "base_channels");

  // The constructor checks its options before building anything.
  o = CascadeMvsOptions();
  o.sampling = "linear";
  EXPECT_TRUE(contains(error_of([&] { CascadeMvsNet net(o); }), "model.mvs.sampling"));
}

}  // namespace
}  // namespace fd::nets
