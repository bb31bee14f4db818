#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>

#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/rigid.h"
#include "fusiondepth/geometry/se3.h"

namespace fd::geometry {
namespace {

using torch::indexing::Slice;

torch::Tensor batch_of(const torch::Tensor& m, int64_t b) { return m.unsqueeze(0).expand({b, 4, 4}).clone(); }

TEST(Intrinsics, ScalingIsExactUnderThePixelCentreConvention) {
  auto K = make_intrinsics(700, 710, 620.5, 180.25);
  auto S = scale_intrinsics(K, 1240, 376, 620, 188);
  EXPECT_FLOAT_EQ(S[0][0].item<float>(), 350.0f);
  EXPECT_FLOAT_EQ(S[1][1].item<float>(), 355.0f);
  EXPECT_FLOAT_EQ(S[0][2].item<float>(), (620.5f + 0.5f) * 0.5f - 0.5f);
  EXPECT_FLOAT_EQ(S[1][2].item<float>(), (180.25f + 0.5f) * 0.5f - 0.5f);
  // The image centre stays the image centre: cx = (W-1)/2 maps to (W'-1)/2.
  auto C = scale_intrinsics(make_intrinsics(100, 100, 639.0 / 2, 191.0 / 2), 640, 192, 320, 96);
  EXPECT_NEAR(C[0][2].item<float>(), 319.0 / 2, 1e-5);
  EXPECT_NEAR(C[1][2].item<float>(), 95.0 / 2, 1e-5);
  // Batched and round trip.
  auto B = scale_intrinsics(batch_of(K, 3), 1240, 376, 620, 188);
  EXPECT_TRUE(torch::allclose(B[2], S));
  EXPECT_TRUE(torch::allclose(scale_intrinsics(S, 620, 188, 1240, 376), K, 1e-4, 1e-4));
}

TEST(Intrinsics, Monodepth2FixedKAndFlip) {
  auto K = monodepth2_kitti_intrinsics(640, 192);
  EXPECT_FLOAT_EQ(K[0][0].item<float>(), 0.58f * 640);
  EXPECT_FLOAT_EQ(K[1][1].item<float>(), 1.92f * 192);
  EXPECT_FLOAT_EQ(K[0][2].item<float>(), 320.0f);
  auto F = flip_intrinsics(make_intrinsics(100, 100, 10, 20), 64);
  EXPECT_FLOAT_EQ(F[0][2].item<float>(), 53.0f);
  EXPECT_FLOAT_EQ(F[1][2].item<float>(), 20.0f);
}

TEST(SE3, RodriguesMatchesKnownRotations) {
  auto aa = torch::tensor({{0.0, 0.0, M_PI / 2}, {0.0, 0.0, 0.0}, {1e-9, 0.0, 0.0}}, torch::kFloat64);
  auto R = axis_angle_to_matrix(aa);
  auto Rz = torch::tensor({{0.0, -1.0, 0.0}, {1.0, 0.0, 0.0}, {0.0, 0.0, 1.0}}, torch::kFloat64);
  EXPECT_TRUE(torch::allclose(R[0], Rz, 1e-12, 1e-12));
  EXPECT_TRUE(torch::allclose(R[1], torch::eye(3, torch::kFloat64)));
  EXPECT_TRUE(torch::allclose(R[2], torch::eye(3, torch::kFloat64), 1e-8, 1e-8));
}

TEST(SE3, AxisAngleRoundTripsAndRotationsAreOrthonormal) {
  auto axis = torch::randn({64, 3}, torch::kFloat64);
  axis = axis / axis.norm(2, 1, true);
  auto angle = torch::rand({64, 1}, torch::kFloat64) * (M_PI - 1e-3);
  angle[0] = 1e-8;
  angle[1] = M_PI - 1e-5;  // near pi
  auto aa = axis * angle;
  auto R = axis_angle_to_matrix(aa);
  auto RtR = torch::bmm(R.transpose(1, 2), R);
  EXPECT_TRUE(torch::allclose(RtR, torch::eye(3, torch::kFloat64).expand_as(RtR), 1e-10, 1e-10));
  EXPECT_TRUE(torch::allclose(torch::linalg_det(R), torch::ones({64}, torch::kFloat64), 1e-10, 1e-10));
  auto back = matrix_to_axis_angle(R);
  EXPECT_TRUE(torch::allclose(axis_angle_to_matrix(back), R, 1e-7, 1e-7));
  EXPECT_TRUE(torch::allclose(back.index({Slice(2)}), aa.index({Slice(2)}), 1e-8, 1e-8));
}

TEST(SE3, RodriguesGradientMatchesFiniteDifferences) {
  auto aa = torch::tensor({{0.3, -0.2, 0.5}}, torch::kFloat64).requires_grad_(true);
  auto weights = torch::randn({1, 3, 3}, torch::kFloat64);
  auto f = [&](const torch::Tensor& x) { return (axis_angle_to_matrix(x) * weights).sum(); };
  f(aa).backward();
  auto grad = aa.grad().clone();
  const double h = 1e-6;
  for (int i = 0; i < 3; ++i) {
    auto p = aa.detach().clone(), m = aa.detach().clone();
    p[0][i] += h;
    m[0][i] -= h;
    const double fd = (f(p).item<double>() - f(m).item<double>()) / (2 * h);
    EXPECT_NEAR(grad[0][i].item<double>(), fd, 1e-7);
  }
}

TEST(SE3, InverseRelativeAndInvertedParameters) {
  auto aa = torch::tensor({{0.1, 0.2, -0.3}, {0.0, 0.5, 0.0}}, torch::kFloat64);
  auto t = torch::tensor({{1.0, -2.0, 0.5}, {0.0, 0.0, 3.0}}, torch::kFloat64);
  auto T = pose_from_axis_angle(aa, t);
  auto Ti = pose_from_axis_angle(aa, t, /*invert=*/true);
  auto I = torch::eye(4, torch::kFloat64).expand({2, 4, 4});
  EXPECT_TRUE(torch::allclose(torch::bmm(T, Ti), I, 1e-12, 1e-12));
  EXPECT_TRUE(torch::allclose(inverse_pose(T), Ti, 1e-12, 1e-12));
  // relative_pose(world_from_src, world_from_tgt) maps target points into the source frame.
  auto world_from_tgt = T[0], world_from_src = T[1];
  auto src_from_tgt = relative_pose(world_from_src, world_from_tgt);
  auto X_tgt = torch::tensor({0.3, -0.4, 5.0, 1.0}, torch::kFloat64);
  auto X_world = torch::matmul(world_from_tgt, X_tgt);
  auto X_src = torch::linalg_solve(world_from_src, X_world.unsqueeze(1), true).squeeze(1);
  EXPECT_TRUE(torch::allclose(torch::matmul(src_from_tgt, X_tgt), X_src, 1e-12, 1e-12));
  auto Tt = translation_pose(torch::tensor({{1.0, 2.0, 3.0}}, torch::kFloat64));
  EXPECT_DOUBLE_EQ(Tt[0][1][3].item<double>(), 2.0);
  EXPECT_DOUBLE_EQ(Tt[0][0][0].item<double>(), 1.0);
}

TEST(Rigid, InverseRigidInvertsAndMatchesInversePose) {
  torch::manual_seed(7);
  const Mat4d identity = mat4_identity();
  for (int trial = 0; trial < 8; ++trial) {
    // A random rotation and translation, as a kFloat64 pose tensor and as a row-major Mat4d.
    const auto aa = torch::randn({1, 3}, torch::kFloat64);
    const auto t = 5.0 * torch::randn({1, 3}, torch::kFloat64);
    const auto pose = pose_from_axis_angle(aa, t)[0].contiguous();
    Mat4d m;
    std::copy(pose.data_ptr<double>(), pose.data_ptr<double>() + 16, m.begin());
    const Mat4d inv = inverse_rigid(m);
    const Mat4d product = mat4_mul(inv, m);
    const auto expected = inverse_pose(pose).contiguous();
    const double* e = expected.data_ptr<double>();
    for (int k = 0; k < 16; ++k) {
      EXPECT_NEAR(product[k], identity[k], 1e-12) << "trial " << trial << ", entry " << k;
      EXPECT_NEAR(inv[k], e[k], 1e-12) << "trial " << trial << ", entry " << k;
    }
  }
}

TEST(Projection, NormalisationMatchesGridSampleConvention) {
  const int64_t h = 5, w = 8;
  auto pix = torch::tensor({{0.0, 0.0}, {7.0, 4.0}}, torch::kFloat32);
  auto n = normalize_pixels(pix, h, w, /*align_corners=*/false);
  EXPECT_NEAR(n[0][0].item<float>(), -1.0 + 1.0 / w, 1e-6);
  EXPECT_NEAR(n[1][0].item<float>(), 1.0 - 1.0 / w, 1e-6);
  EXPECT_NEAR(n[1][1].item<float>(), 1.0 - 1.0 / h, 1e-6);
  auto a = normalize_pixels(pix, h, w, /*align_corners=*/true);
  EXPECT_NEAR(a[0][0].item<float>(), -1.0, 1e-6);
  EXPECT_NEAR(a[1][0].item<float>(), 1.0, 1e-6);
  // Sampling at the integer pixel grid with either convention returns the image exactly.
  namespace F = torch::nn::functional;
  auto image = torch::rand({1, 3, h, w});
  auto grid_pix = pixel_grid(h, w).index({Slice(0, 2)}).t().reshape({1, h, w, 2});
  for (bool align : {false, true}) {
    auto grid = normalize_pixels(grid_pix, h, w, align);
    auto out = F::grid_sample(image, grid, F::GridSampleFuncOptions().align_corners(align));
    EXPECT_TRUE(torch::allclose(out, image, 1e-5, 1e-5)) << "align_corners=" << align;
  }
}

TEST(Projection, BackprojectThenProjectIsIdentity) {
  const int64_t b = 2, h = 6, w = 10;
  auto K = batch_of(make_intrinsics(20, 22, 4.5, 2.5), b);
  auto depth = torch::rand({b, 1, h, w}) * 10 + 1;
  auto points = backproject(depth, torch::linalg_inv(K));
  EXPECT_TRUE(torch::allclose(points.index({Slice(), Slice(2, 3)}).reshape({b, 1, h, w}), depth));
  auto proj = project(points, K, torch::eye(4).expand({b, 4, 4}), h, w);
  auto expected = pixel_grid(h, w).index({Slice(0, 2)}).t().reshape({1, h, w, 2}).expand({b, h, w, 2});
  EXPECT_TRUE(torch::allclose(proj.pixels, expected, 1e-4, 1e-4));
  EXPECT_TRUE(torch::allclose(proj.depth, depth, 1e-5, 1e-5));
}

TEST(Projection, IdentityPoseWarpReturnsTheImageForAnyDepth) {
  const int64_t b = 2, h = 12, w = 16;
  auto K = batch_of(make_intrinsics(15, 15, 7.5, 5.5), b);
  auto image = torch::rand({b, 3, h, w});
  auto depth = torch::rand({b, 1, h, w}) * 50 + 0.5;
  auto out = warp_to_target(image, depth, torch::linalg_inv(K), K, torch::eye(4).expand({b, 4, 4}));
  EXPECT_TRUE(torch::allclose(out.image, image, 1e-4, 1e-4));
  EXPECT_TRUE(out.valid.all().item<bool>());
}

TEST(Projection, FrontoParallelPlaneShiftsByDisparity) {
  // A plane at depth Z seen by a camera translated by tx: pixels move by fx * tx / Z.
  const int64_t h = 8, w = 32;
  const double fx = 40, Z = 10, tx = 0.5;
  auto K = make_intrinsics(fx, fx, 15.5, 3.5).unsqueeze(0);
  auto depth = torch::full({1, 1, h, w}, Z);
  auto src_from_tgt = translation_pose(torch::tensor({{tx, 0.0, 0.0}})).to(torch::kFloat32);
  // Source image: a horizontal ramp, so a shift is a known change in value.
  auto ramp = torch::arange(w, torch::kFloat32).view({1, 1, 1, w}).expand({1, 1, h, w}).contiguous();
  auto out = warp_to_target(ramp, depth, torch::linalg_inv(K), K, src_from_tgt, "zeros");
  const double shift = fx * tx / Z;  // 2 px
  auto expected_pix = torch::arange(w, torch::kFloat32) + shift;
  EXPECT_TRUE(torch::allclose(out.pixels[0][3].select(-1, 0), expected_pix, 1e-4, 1e-4));
  // Inside the source, the sampled ramp equals u + shift; beyond the border it is invalid.
  auto valid = out.valid[0][0][3];
  EXPECT_FALSE(valid[w - 1].item<bool>());
  EXPECT_TRUE(valid[0].item<bool>());
  EXPECT_NEAR(out.image[0][0][3][5].item<float>(), 5 + shift, 1e-4);
}

TEST(Projection, WarpWithRaysEqualsWarpToTargetInValueAndGradients) {
  // A source at another resolution than the target (its own intrinsics), a general pose, and
  // depths that send some pixels past the border: the image and the gradients in depth and in
  // the pose's parameters agree with warp_to_target's (float64, so rounding does not hide a
  // missing term).
  const int64_t b = 2, h = 12, w = 20, hs = 18, ws = 30;
  const auto f64 = torch::kFloat64;
  auto K_tgt = batch_of(make_intrinsics(14, 15, 9.5, 5.5), b).to(f64);
  auto K_src = batch_of(make_intrinsics(21, 22.5, 14.5, 8.5), b).to(f64);
  auto inv_K = torch::linalg_inv(K_tgt);
  torch::manual_seed(3);
  auto source = torch::rand({b, 3, hs, ws}, f64);
  auto axis_angle = (0.05 * torch::randn({b, 3}, f64)).requires_grad_();
  auto translation = torch::tensor({{0.3, -0.1, 0.5}, {-0.4, 0.2, -0.3}}, f64).requires_grad_();
  auto depth = (1.5 + 8 * torch::rand({b, 1, h, w}, f64)).requires_grad_();
  auto weights = torch::rand({b, 3, h, w}, f64);
  auto run = [&](bool with_rays) {
    auto pose = pose_from_axis_angle(axis_angle, translation, true);
    auto image = with_rays ? warp_with_rays(source, depth, warp_rays(inv_K, K_src, pose, h, w, hs, ws))
                           : warp_to_target(source, depth, inv_K, K_src, pose, "border").image;
    auto grads = torch::autograd::grad({(image * weights).sum()}, {depth, axis_angle, translation});
    return std::make_pair(image.detach(), grads);
  };
  auto [expected, expected_grads] = run(false);
  auto [actual, actual_grads] = run(true);
  // Some pixels leave the source (border padding in both), most do not.
  const auto px = project(backproject(depth.detach(), inv_K), K_src,
                          pose_from_axis_angle(axis_angle.detach(), translation.detach(), true), h, w)
                      .pixels.select(-1, 0);
  const double outside = ((px < -0.5) | (px > ws - 0.5)).to(f64).mean().item<double>();
  EXPECT_GT(outside, 0.0);
  EXPECT_LT(outside, 0.5);
  EXPECT_TRUE(torch::allclose(actual, expected, 1e-9, 1e-9)) << (actual - expected).abs().max();
  for (size_t i = 0; i < 3; ++i) {
    EXPECT_TRUE(torch::allclose(actual_grads[i], expected_grads[i], 1e-7, 1e-9))
        << "gradient " << i << ": " << (actual_grads[i] - expected_grads[i]).abs().max();
  }
  EXPECT_GT(actual_grads[1].abs().sum().item<double>(), 0.0);
}

TEST(Projection, FusedWarpGridEqualsTheCompositionInValueAndGradients) {
  // warp_grid's CPU kernel against warp_grid_composite, in float32 and float64, with every
  // input requiring a gradient, with none but the depth, and on more pixels than one task's
  // chunk (8192) with a ragged last chunk.
  for (auto dtype : {torch::kFloat64, torch::kFloat32}) {
    for (bool pose_grad : {true, false}) {
      const int64_t b = 2, h = 70, w = 150;
      torch::manual_seed(5);
      auto K = batch_of(make_intrinsics(90, 95, 74.5, 34.5), b).to(dtype);
      auto axis_angle = (0.05 * torch::randn({b, 3}, dtype)).requires_grad_(pose_grad);
      auto translation = (0.3 * torch::randn({b, 3}, dtype)).requires_grad_(pose_grad);
      auto depth = (2 + 20 * torch::rand({b, 1, h, w}, dtype)).requires_grad_();
      auto weights = torch::randn({b, h, w, 2}, dtype);
      auto run = [&](bool fused) {
        auto rays = warp_rays(torch::linalg_inv(K), K, pose_from_axis_angle(axis_angle, translation), h, w, h, w);
        auto grid = fused ? warp_grid(depth, rays) : warp_grid_composite(depth, rays);
        std::vector<torch::Tensor> inputs = {depth};
        if (pose_grad) inputs.insert(inputs.end(), {axis_angle, translation});
        return std::make_pair(grid.detach(), torch::autograd::grad({(grid * weights).sum()}, inputs));
      };
      auto [expected, expected_grads] = run(false);
      auto [actual, actual_grads] = run(true);
      const double tol = dtype == torch::kFloat64 ? 1e-10 : 1e-4;
      EXPECT_TRUE(torch::allclose(actual, expected, tol, tol)) << (actual - expected).abs().max();
      for (size_t i = 0; i < expected_grads.size(); ++i) {
        EXPECT_TRUE(torch::allclose(actual_grads[i], expected_grads[i], tol, tol))
            << dtype << " pose_grad " << pose_grad << " gradient " << i << ": "
            << (actual_grads[i] - expected_grads[i]).abs().max();
      }
    }
  }
}

}  // namespace
}  // namespace fd::geometry
