// Moving objects on a rendered driving sequence: the moving cars' static-world multi-view depth is
// consistent across views but wrong (the car ahead, a little faster than the camera, triangulates
// too far; the oncoming ones too near), so the consistency check keeps it. The depth-ratio gate
// (fusion.filter.max_depth_ratio) keeps it from the filter, while the static surfaces around the
// cars keep their observations.
//
// The MVS depths come from a classical plane sweep on the rendered images (what any multi-view
// matcher that assumes a static scene computes), the prior from the rendered ground truth (a
// DepthNet that is right about the cars). No network is trained.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <vector>

#include "fusiondepth/data/sample.h"
#include "fusiondepth/data/synthetic.h"
#include "fusiondepth/fusion/fusion.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/nets/cas_mvsnet.h"

namespace fd::fusion {
namespace {

constexpr int kHeight = 96, kWidth = 320;
constexpr double kNear = 2.0, kFar = 100.0;

torch::Tensor pose_tensor(const data::Mat4d& m) {
  return torch::tensor(std::vector<double>(m.begin(), m.end()), torch::kFloat64).reshape({4, 4});
}

// Plane sweep of one MVS run: per plane (160, uniform in inverse depth over [kNear, kFar]), the
// variance of the reference and source colours (nets::variance_volume on RGB) summed over the
// channels and averaged over a 7x7 window; the depth of the cheapest plane.
torch::Tensor plane_sweep(const data::Batch& batch, const MvsRun& run) {
  const int64_t d = 160;
  const auto inv = torch::linspace(1.0 / kNear, 1.0 / kFar, d);
  const auto hypotheses = (1.0 / inv).view({1, d, 1, 1}).expand({1, d, kHeight, kWidth}).contiguous();
  std::vector<torch::Tensor> sources, src_from_ref;
  for (int s : run.sources) {
    sources.push_back(batch.image(s));
    src_from_ref.push_back(
        geometry::relative_pose(batch.poses[batch.slot(s)], batch.poses[batch.slot(run.ref)]).to(torch::kFloat32));
  }
  const auto variance = nets::variance_volume(batch.image(run.ref), sources, batch.K, src_from_ref, hypotheses);
  const auto cost = torch::avg_pool2d(variance.sum(1), 7, 1, 3);  // [1,D,H,W]
  return hypotheses.gather(1, cost.argmin(1, /*keepdim=*/true));
}

struct RenderedWindow {
  data::Batch batch;
  torch::Tensor depth;   // [1,1,H,W] ground truth of the target (0: sky)
  torch::Tensor moving;  // [1,1,H,W] bool: the target's moving-car pixels
};

// Frames t-2 .. t+2 of a driving sequence, t the frame where moving cars cover most pixels
// nearer than 40 m.
RenderedWindow render_window() {
  data::SceneConfig config;
  config.seed = 3;
  config.sequence = "09";
  config.frames = 40;
  config.height = kHeight;
  config.width = kWidth;
  config.low_texture_grain = 0.4f;
  const data::SyntheticScene scene(config);
  const auto moving_label = static_cast<uint8_t>(data::SyntheticLabel::kMovingCar);
  int best = -1;
  int64_t best_count = 0;
  for (int t = 2; t < config.frames - 2; ++t) {
    const auto f = scene.render(t);
    int64_t count = 0;
    for (size_t i = 0; i < f.label.size(); ++i) count += f.label[i] == moving_label && f.depth[i] < 40.f;
    if (count > best_count) best_count = count, best = t;
  }
  EXPECT_GT(best_count, 200) << "no moving car near the camera in the rendered sequence";
  RenderedWindow w;
  data::Sample s;
  s.frame_ids = {0, -1, 1, -2, 2};
  const auto& k = scene.intrinsics();
  s.K = torch::eye(4);
  s.K[0][0] = k.fx, s.K[0][2] = k.cx, s.K[1][1] = k.fy, s.K[1][2] = k.cy;
  for (int id : s.frame_ids) {
    const auto f = scene.render(best + id);
    s.images.push_back(torch::tensor(f.rgb).view({kHeight, kWidth, 3}).permute({2, 0, 1}).contiguous());
    s.poses.push_back(pose_tensor(scene.world_from_cam2(best + id)));
    if (id == 0) {
      w.depth = torch::tensor(f.depth).view({1, 1, kHeight, kWidth});
      const std::vector<int64_t> labels(f.label.begin(), f.label.end());
      w.moving = torch::tensor(labels).view({1, 1, kHeight, kWidth}) == static_cast<int64_t>(moving_label);
    }
  }
  w.batch = data::collate({s});
  return w;
}

TEST(MovingCar, RenderedMovingCarsAreGatedWhileTheStaticSurfacesAroundThemAreKept) {
  const auto w = render_window();
  FusionOptions o;  // the check and filter of configs/synthetic/fusion.yaml
  o.consistency.max_relative_depth_error = 0.05;
  o.consistency.pixel_noise = 0.125;
  o.filter.min_sigma = 0.1;
  o.filter.outlier_range_sigmas = 20.0;
  const auto runs = schedule_runs(o.view_sets);
  std::vector<torch::Tensor> depths;
  for (const auto& run : runs) depths.push_back(plane_sweep(w.batch, run));
  const auto observations = observe(w.batch, runs, depths, o);

  const auto gt = w.depth;
  const auto surface = gt > 0;
  // The static surfaces around the cars: 5 to 16 pixels from a moving-car pixel (nearer, the
  // sweep's 7x7 window and the car's occlusion of the sources blur the two).
  auto dilate = [&](int64_t r) { return torch::max_pool2d(w.moving.to(torch::kFloat32), 2 * r + 1, 1, r) > 0.5; };
  const auto around = dilate(16) & ~dilate(4) & surface;
  const auto prior_depth = torch::where(surface, gt, torch::full_like(gt, kFar));
  const auto prior_std = torch::full_like(gt, 0.1);

  // The failure mode: the cars' consistent observations are wrong by a large factor, both ways;
  // those of the static surfaces around them are right.
  std::vector<torch::Tensor> car_ratio, around_ratio;
  for (const auto& obs : observations) {
    const auto ratio = (1.0 / obs.inv_depth) / prior_depth;
    car_ratio.push_back(ratio.masked_select(obs.valid & w.moving));
    around_ratio.push_back(ratio.masked_select(obs.valid & around));
  }
  const auto car = torch::cat(car_ratio), static_around = torch::cat(around_ratio);
  ASSERT_GT(car.numel(), 100) << "the check kept too few of the moving cars' observations to test";
  ASSERT_GT(static_around.numel(), 100);
  auto fraction = [](const torch::Tensor& mask) { return mask.to(torch::kFloat64).mean().item<double>(); };
  EXPECT_GT(fraction(car.log().abs() > std::log(1.5)), 0.6) << "median ratio " << car.median().item<float>();
  EXPECT_GT(fraction(car > 1.5), 0.2);      // the car ahead, too far
  EXPECT_GT(fraction(car < 1 / 1.5), 0.2);  // the oncoming ones, too near
  EXPECT_LT(fraction(static_around.log().abs() > std::log(1.5)), 0.15);

  // Without the gate the filter follows the cars' wrong observations; with it (1.5x either way)
  // the cars keep the prior, and the surfaces around them keep the MVS depth.
  auto fused = [&](double gate) {
    o.filter.max_depth_ratio = gate;
    return fuse(prior_depth, prior_std, observations, o.filter, /*align_scale=*/false);
  };
  auto car_error = [&](const FusionResult& r) {
    return ((r.depth - gt).abs() / gt).masked_select(w.moving).mean().item<double>();
  };
  const double car_ungated = car_error(fused(0.0));
  const auto gated = fused(1.5);
  EXPECT_GT(car_ungated, 0.2);
  EXPECT_LT(car_error(gated), 0.5 * car_ungated);
  int64_t car_valid = 0, car_used = 0, around_valid = 0, around_used = 0;
  for (size_t v = 0; v < observations.size(); ++v) {
    car_valid += (observations[v].valid & w.moving).sum().item<int64_t>();
    car_used += (gated.used[v] & w.moving).sum().item<int64_t>();
    around_valid += (observations[v].valid & around).sum().item<int64_t>();
    around_used += (gated.used[v] & around).sum().item<int64_t>();
  }
  EXPECT_LT(car_used, 0.4 * car_valid) << car_used << " of " << car_valid;
  EXPECT_GT(around_used, 0.8 * around_valid) << around_used << " of " << around_valid;
}

}  // namespace
}  // namespace fd::fusion
