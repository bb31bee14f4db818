// The observation-variance levers of fusion.consistency: spread_weight (the spread between the
// view sets' observations of a pixel) and uncertainty_weight (the MVSNet's own log-variance).
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "fusiondepth/data/sample.h"
#include "fusiondepth/fusion/fusion.h"
#include "test_utils.h"

namespace fd::fusion {
namespace {

Observation observation(const std::vector<float>& x, const std::vector<bool>& valid, float tau2) {
  Observation o;
  const int64_t n = static_cast<int64_t>(x.size());
  o.inv_depth = torch::tensor(x).view({1, 1, 1, n});
  o.tau2 = torch::full({1, 1, 1, n}, tau2);
  auto v = torch::zeros({1, 1, 1, n}, torch::kBool);
  for (int64_t i = 0; i < n; ++i) v[0][0][0][i] = static_cast<bool>(valid[static_cast<size_t>(i)]);
  o.valid = v;
  return o;
}

// Four view sets over four pixels: pixel 0 all agree; pixel 1 view set 2 is off by 0.02; pixel 2
// only view sets 0 and 1 see it (0.10 and 0.12: the median is their mean); pixel 3 only view set 0.
TEST(ViewSetSpread, AddsTheSquaredDeviationFromTheMedianTimesTheWeight) {
  const float t = 1e-6f;
  std::vector<Observation> obs = {observation({0.1f, 0.1f, 0.10f, 0.1f}, {true, true, true, true}, t),
                                  observation({0.1f, 0.1f, 0.12f, 0.1f}, {true, true, true, false}, t),
                                  observation({0.1f, 0.12f, 0.5f, 0.1f}, {true, true, false, false}, t),
                                  observation({0.1f, 0.1f, 0.5f, 0.1f}, {true, true, false, false}, t)};
  const auto before = obs;
  add_view_set_spread(obs, 2.0);
  auto tau2 = [&](size_t v, int64_t p) { return obs[v].tau2[0][0][0][p].item<double>(); };
  for (size_t v = 0; v < 4; ++v) EXPECT_NEAR(tau2(v, 0), t, 1e-9) << v;  // agreement adds nothing
  EXPECT_NEAR(tau2(2, 1), t + 2.0 * 0.02 * 0.02, 1e-8);                    // the one that is off
  for (size_t v : {0u, 1u, 3u}) EXPECT_NEAR(tau2(v, 1), t, 1e-9) << v;    // the median is 0.1
  EXPECT_NEAR(tau2(0, 2), t + 2.0 * 0.01 * 0.01, 1e-8);                    // two: both +-0.01
  EXPECT_NEAR(tau2(1, 2), t + 2.0 * 0.01 * 0.01, 1e-8);
  EXPECT_NEAR(tau2(2, 2), t, 1e-9);  // invalid: untouched (its 0.5 is not counted either)
  EXPECT_NEAR(tau2(0, 3), t, 1e-9);  // one view set: no spread to measure
  for (size_t v = 0; v < 4; ++v) EXPECT_TRUE(obs[v].inv_depth.equal(before[v].inv_depth));
  // Weight 0 or one view set: nothing changes.
  auto one = std::vector<Observation>{before[1]};
  add_view_set_spread(one, 2.0);
  EXPECT_TRUE(one[0].tau2.equal(before[1].tau2));
}

constexpr int64_t kWallHeight = 24, kWallWidth = 128;

// A wall 10 m ahead seen by five cameras side by side (frames 0, -1, 1, -2, 2), 0.4 m apart along
// x: 12 pixels of disparity per step at 10 m.
data::Batch five_camera_batch() {
  data::Sample s;
  s.frame_ids = {0, -1, 1, -2, 2};
  s.K = torch::tensor({300.0f, 0.0f, 63.5f, 0.0f, 0.0f, 300.0f, 11.5f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f, 0.0f, 1.0f})
            .reshape({4, 4});
  for (int f : s.frame_ids) {
    s.images.push_back(torch::zeros({3, kWallHeight, kWallWidth}));
    auto pose = torch::eye(4, torch::kFloat64);
    pose[0][3] = 0.4 * f;  // world_from_cam
    s.poses.push_back(pose);
  }
  return data::collate({s});
}

// The whole observation path on the five cameras' wall, every MVS depth exact except view set
// {t-1, t+2}'s three runs, which put the wall 5 % further (consistently, so the check keeps it).
// Its observation's variance grows by the weight times its squared deviation from the other
// three; theirs do not change.
TEST(ViewSetSpread, ObservationVarianceGrowsWithAnErrorInjectedIntoOneViewSet) {
  const int64_t h = kWallHeight, w = kWallWidth;
  const auto batch = five_camera_batch();
  FusionOptions o;
  const auto runs = schedule_runs(o.view_sets);
  std::vector<torch::Tensor> depths(runs.size(), torch::full({1, 1, h, w}, 10.0f));
  const size_t bad_set = 2;  // {-1, 2}
  const auto& set = o.view_sets[bad_set];
  depths[run_index(runs, make_run(0, set))] = torch::full({1, 1, h, w}, 10.5f);
  depths[run_index(runs, make_run(-1, {0, 2}))] = torch::full({1, 1, h, w}, 10.5f);
  depths[run_index(runs, make_run(2, {-1, 0}))] = torch::full({1, 1, h, w}, 10.5f);
  const auto base = observe(batch, runs, depths, o);
  o.consistency.spread_weight = 1.0;
  const auto spread = observe(batch, runs, depths, o);
  ASSERT_EQ(spread.size(), 4u);
  const auto seen = base[0].valid & base[1].valid & base[2].valid & base[3].valid;
  ASSERT_GT(seen.sum().item<int64_t>(), h * w / 4);
  const auto x_bad = base[bad_set].inv_depth.masked_select(seen);
  const auto x_good = base[0].inv_depth.masked_select(seen);
  const auto gain = (spread[bad_set].tau2 - base[bad_set].tau2).masked_select(seen);
  // The median of 3 exact and 1 off is exact: the gain is the whole squared deviation, 0.43 of
  // the SVO variance (12 pixels of disparity, 1 pixel of matching error) here.
  EXPECT_TRUE(torch::allclose(gain, (x_bad - x_good).square(), 1e-3, 1e-12));
  EXPECT_NEAR(x_bad.mean().item<double>(), 1 / 10.5, 1e-5);  // the injected error shows in x
  EXPECT_GT(gain.min().item<double>(), 0.1 * base[bad_set].tau2.masked_select(seen).max().item<double>());
  for (size_t v : {0u, 1u, 3u}) {
    EXPECT_TRUE(torch::allclose(spread[v].tau2, base[v].tau2)) << "view set " << v;
  }
}

// Two images, four pixels each. Image 0: U = -10, -9, -6 where valid (median -9), 5 where not;
// image 1: U = -2, -2, 0, 0 (even count: the lower middle value, -2, is its median).
TEST(MvsUncertaintyWeight, ScalesTauSquaredByTheLogVarianceAboveTheImageMedian) {
  const float t = 1e-6f;
  Observation o;
  o.inv_depth = torch::full({2, 1, 1, 4}, 0.1f);
  o.tau2 = torch::full({2, 1, 1, 4}, t);
  o.valid = torch::tensor({true, true, true, false, true, true, true, true}).view({2, 1, 1, 4});
  const auto u = torch::tensor({-10.0f, -9.0f, -6.0f, 5.0f, -2.0f, -2.0f, 0.0f, 0.0f}).view({2, 1, 1, 4});
  for (const double beta : {1.0, 0.5}) {
    std::vector<Observation> obs = {o};
    scale_by_mvs_uncertainty(obs, {u}, beta);
    auto tau2 = [&](int64_t i, int64_t p) { return obs[0].tau2[i][0][0][p].item<double>(); };
    EXPECT_NEAR(tau2(0, 0), t * std::exp(-beta), 1e-6 * t) << beta;
    EXPECT_NEAR(tau2(0, 1), t, 1e-6 * t) << beta;  // the median pixel keeps its variance
    EXPECT_NEAR(tau2(0, 2), t * std::exp(3 * beta), 1e-5 * t) << beta;
    EXPECT_NEAR(tau2(0, 3), t, 1e-9) << beta;  // invalid: untouched
    EXPECT_NEAR(tau2(1, 0), t, 1e-6 * t) << beta;
    EXPECT_NEAR(tau2(1, 2), t * std::exp(2 * beta), 1e-5 * t) << beta;
    EXPECT_TRUE(obs[0].inv_depth.equal(o.inv_depth));
  }
  std::vector<Observation> obs = {o};
  scale_by_mvs_uncertainty(obs, {u}, 0.0);
  EXPECT_TRUE(obs[0].tau2.equal(o.tau2));
  // A huge log-variance saturates at e^30 instead of overflowing.
  scale_by_mvs_uncertainty(obs, {u * 100}, 1.0);
  EXPECT_TRUE(torch::isfinite(obs[0].tau2).all().item<bool>());
  EXPECT_NEAR(obs[0].tau2[0][0][0][2].item<double>() / t, std::exp(30.0), 1e-4 * std::exp(30.0));
  EXPECT_THROW(scale_by_mvs_uncertainty(obs, {}, 1.0), std::invalid_argument);
  EXPECT_THROW(scale_by_mvs_uncertainty(obs, {u.view({2, 4})}, 1.0), std::invalid_argument);
}

// Through observe: the five cameras' wall, exact depths everywhere; the target-reference run of
// view set {t-2, t+1} is unsure (U = -5 instead of -9) on a strip of 16 columns. Only that
// observation's variance grows, only on the strip, by exp(beta * 4); the source runs' U does not
// enter. Without log-variances observe refuses the setting.
TEST(MvsUncertaintyWeight, ObservationVarianceFollowsTheTargetRunsLogVariance) {
  const int64_t h = kWallHeight, w = kWallWidth;
  const auto batch = five_camera_batch();
  FusionOptions o;
  const auto runs = schedule_runs(o.view_sets);
  const std::vector<torch::Tensor> depths(runs.size(), torch::full({1, 1, h, w}, 10.0f));
  std::vector<torch::Tensor> log_vars(runs.size(), torch::full({1, 1, h, w}, -9.0f));
  const size_t unsure_set = 1;  // {-2, 1}
  auto unsure = torch::full({1, 1, h, w}, -9.0f);
  unsure.slice(3, 56, 72).fill_(-5.0f);
  log_vars[run_index(runs, make_run(0, o.view_sets[unsure_set]))] = unsure;
  log_vars[run_index(runs, make_run(1, {-2, 0}))] = torch::full({1, 1, h, w}, 3.0f);  // a source run
  const auto base = observe(batch, runs, depths, o, log_vars);  // weight 0: log-variances unused
  o.consistency.uncertainty_weight = 0.5;
  const auto scaled = observe(batch, runs, depths, o, log_vars);
  ASSERT_EQ(scaled.size(), 4u);
  for (size_t v = 0; v < 4; ++v) {
    ASSERT_TRUE(scaled[v].valid.equal(base[v].valid)) << v;
    ASSERT_GT(base[v].valid.sum().item<int64_t>(), h * w / 4) << v;
    if (v != unsure_set) EXPECT_TRUE(torch::allclose(scaled[v].tau2, base[v].tau2)) << "view set " << v;
  }
  const auto ratio = scaled[unsure_set].tau2 / base[unsure_set].tau2;
  const auto strip = torch::zeros({1, 1, h, w}, torch::kBool);
  strip.slice(3, 56, 72).fill_(true);
  const auto seen = base[unsure_set].valid;
  ASSERT_GT((seen & strip).sum().item<int64_t>(), 0);
  EXPECT_TRUE(torch::allclose(ratio.masked_select(seen & strip), torch::full({1}, std::exp(2.0f)), 1e-4));
  EXPECT_TRUE(torch::allclose(ratio.masked_select(seen & ~strip), torch::ones({1}), 1e-5));
  try {
    observe(batch, runs, depths, o);
    ADD_FAILURE() << "observe took uncertainty_weight without log-variances";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("fusion.consistency.uncertainty_weight"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace fd::fusion
