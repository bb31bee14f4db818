// fusion.consistency.spread_weight: the spread between the view sets' observations of a pixel as
// part of each observation's variance.
#include <gtest/gtest.h>
#include <torch/torch.h>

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

// The whole observation path: a wall 10 m ahead seen by five cameras side by side, every MVS depth
// exact except view set {t-1, t+2}'s three runs, which put the wall 5 % further (consistently, so
// the check keeps it). Its observation's variance grows by the weight times its squared deviation
// from the other three; theirs do not change.
TEST(ViewSetSpread, ObservationVarianceGrowsWithAnErrorInjectedIntoOneViewSet) {
  const int64_t h = 24, w = 128;
  data::Sample s;
  s.frame_ids = {0, -1, 1, -2, 2};
  s.K = torch::tensor({300.0f, 0.0f, 63.5f, 0.0f, 0.0f, 300.0f, 11.5f, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f, 0.0f, 0.0f, 0.0f, 1.0f})
            .reshape({4, 4});
  for (int f : s.frame_ids) {
    s.images.push_back(torch::zeros({3, h, w}));
    auto pose = torch::eye(4, torch::kFloat64);
    pose[0][3] = 0.4 * f;  // world_from_cam: 0.4 m apart along x, 12 pixels of disparity at 10 m
    s.poses.push_back(pose);
  }
  const auto batch = data::collate({s});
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

}  // namespace
}  // namespace fd::fusion
