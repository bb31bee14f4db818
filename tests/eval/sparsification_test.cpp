#include <gtest/gtest.h>
#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "fusiondepth/eval/metrics.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/eval/sparsification.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/text.h"
#include "test_utils.h"

namespace fd::eval {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;

struct Scene {
  torch::Tensor gt, pred;
};

// gt in [1, 50) with ~20% invalid (0) pixels, pred = gt * (1 +- 40%) (never clamped).
Scene make_scene(uint64_t seed, int64_t h = 24, int64_t w = 32) {
  auto gen = at::detail::createCPUGenerator(seed);
  auto gt = torch::rand({h, w}, gen, torch::kFloat64) * 49.0 + 1.0;
  auto noise = (torch::rand({h, w}, gen, torch::kFloat64) - 0.5) * 0.8;
  auto pred = gt * (noise + 1.0);
  gt.masked_fill_(torch::rand({h, w}, gen, torch::kFloat64) < 0.2, 0.0);
  return {gt, pred};
}

// The true abs rel error (inf/nan where gt is 0: those pixels are not valid).
torch::Tensor abs_rel_error(const Scene& s) { return (s.gt - s.pred).abs() / s.gt; }

double trapezoid(const std::vector<double>& x, const std::vector<double>& y) {
  double area = 0;
  for (size_t i = 0; i + 1 < x.size(); ++i) area += 0.5 * (x[i + 1] - x[i]) * (y[i] + y[i + 1]);
  return area;
}

std::vector<double> minus(const std::vector<double>& a, const std::vector<double>& b) {
  std::vector<double> d(a.size());
  for (size_t i = 0; i < a.size(); ++i) d[i] = a[i] - b[i];
  return d;
}

TEST(Sparsification, UncertaintyEqualToTheErrorMatchesTheOracle) {
  const auto s = make_scene(1);
  const auto c = sparsification(s.pred, s.gt, abs_rel_error(s), {});
  ASSERT_EQ(c.curve.at("abs_rel").size(), c.fractions.size());
  for (size_t i = 0; i < c.fractions.size(); ++i) {
    EXPECT_NEAR(c.curve.at("abs_rel")[i], c.oracle.at("abs_rel")[i], 1e-12) << i;
  }
  EXPECT_NEAR(c.ause.at("abs_rel"), 0.0, 1e-9);
  // A good ranking beats chance.
  EXPECT_GT(c.aurg.at("abs_rel"), 0.0);
  EXPECT_EQ(c.frames, 1);
}

TEST(Sparsification, WorstRankingIncreasesAndStartsAtTheImageErrors) {
  const auto s = make_scene(2);
  const auto worst = -abs_rel_error(s);
  const auto c = sparsification(s.pred, s.gt, worst, {});
  const auto& curve = c.curve.at("abs_rel");
  for (size_t i = 0; i + 1 < curve.size(); ++i) EXPECT_GE(curve[i + 1], curve[i] - 1e-12) << i;
  EXPECT_GT(curve.back(), curve.front());
  EXPECT_GT(c.ause.at("abs_rel"), 0.0);
  EXPECT_LT(c.aurg.at("abs_rel"), 0.0);  // worse than chance

  // At fraction 0 every curve is the full image's error, with and without median scaling and
  // with clamped predictions.
  auto pred = s.pred * 3.0;
  auto gt = s.gt.clone();
  gt[0][0] = 10.0;
  gt[0][1] = 20.0;
  pred[0][0] = 500.0;  // clamped to 80 (also after median scaling)
  pred[0][1] = 1e-5;   // clamped to 1e-3
  const auto u = torch::rand({24, 32}, torch::kFloat64);  // finite at the pixels made valid
  DepthErrorOptions median;
  median.median_scaling = true;
  for (const auto& options : {DepthErrorOptions{}, median}) {
    const auto e = compute_depth_errors(pred, gt, options);
    const auto r = sparsification(pred, gt, u, options);
    for (const auto* curves : {&r.curve, &r.oracle, &r.random}) {
      EXPECT_NEAR(curves->at("abs_rel").front(), e.abs_rel, 1e-6);
      EXPECT_NEAR(curves->at("rmse").front(), e.rmse, 1e-6);
      EXPECT_NEAR(curves->at("one_minus_a1").front(), 1.0 - e.a1, 1e-6);
    }
  }
}

TEST(Sparsification, FractionsAndOracleShape) {
  const auto s = make_scene(3);
  const auto c = sparsification(s.pred, s.gt, torch::rand({24, 32}), {});
  ASSERT_EQ(c.fractions.size(), 50u);
  for (size_t i = 0; i < 50; ++i) EXPECT_NEAR(c.fractions[i], 0.02 * static_cast<double>(i), 1e-12);
  EXPECT_NEAR(c.fractions.back(), 0.98, 1e-12);
  for (const std::string metric : {"abs_rel", "rmse"}) {
    const auto& oracle = c.oracle.at(metric);
    for (size_t i = 0; i + 1 < oracle.size(); ++i) {
      EXPECT_LE(oracle[i + 1], oracle[i] + 1e-9) << metric << " " << i;
    }
    EXPECT_LT(oracle.back(), oracle.front()) << metric;
  }
  // The oracle is the best ranking: never above the curve or the random curve.
  for (const auto& metric : sparsification_metrics()) {
    for (size_t i = 0; i < c.fractions.size(); ++i) {
      EXPECT_LE(c.oracle.at(metric)[i], c.curve.at(metric)[i] + 1e-9) << metric << " " << i;
      EXPECT_LE(c.oracle.at(metric)[i], c.random.at(metric)[i] + 1e-9) << metric << " " << i;
    }
    EXPECT_GE(c.ause.at(metric), 0.0) << metric;
    EXPECT_NEAR(c.ause.at(metric),
                trapezoid(c.fractions, minus(c.curve.at(metric), c.oracle.at(metric))), 1e-12);
    EXPECT_NEAR(c.aurg.at(metric),
                trapezoid(c.fractions, minus(c.random.at(metric), c.curve.at(metric))), 1e-12);
  }
  // A coarser step: 0, 0.1, ..., 0.9.
  EXPECT_EQ(sparsification(s.pred, s.gt, torch::rand({24, 32}), {}, 0.1).fractions.size(), 10u);
}

TEST(Sparsification, HandComputedCurves) {
  // Valid pixels (row-major): gt = 2, 4, 5, 10; pred = 1, 4, 10, 8; gt 0 and 90 are invalid
  // (their uncertainty, even NaN, is ignored).
  //   abs rel = 0.5, 0, 1, 0.2   squared = 1, 0, 25, 4
  //   thresh = 2, 1, 2, 1.25 (1.25 is not < 1.25, so 1 - a1 = 3/4)
  auto gt = torch::tensor({{2.0, 4.0, 0.0}, {5.0, 10.0, 90.0}});
  auto pred = torch::tensor({{1.0, 4.0, 3.0}, {10.0, 8.0, 1.0}});
  auto u = torch::tensor({{0.1, 0.4, std::nan("")}, {0.3, 0.2, -1e6}});
  // Step 0.25 -> fractions 0, 0.25, 0.5, 0.75; removal order by uncertainty: pixels 1, 2, 3, 0.
  const auto c = sparsification(pred, gt, u, {}, 0.25);
  ASSERT_EQ(c.fractions, (std::vector<double>{0, 0.25, 0.5, 0.75}));
  const std::vector<double> abs_rel = {1.7 / 4, 1.7 / 3, 0.7 / 2, 0.5};
  const std::vector<double> rmse = {std::sqrt(30.0 / 4), std::sqrt(30.0 / 3), std::sqrt(5.0 / 2),
                                    1.0};
  const std::vector<double> bad = {0.75, 1.0, 1.0, 1.0};
  // Oracles: remove by abs rel (2, 0, 3, 1), by squared error (2, 3, 0, 1), by thresh (0|2, 3, 1).
  const std::vector<double> oracle_abs_rel = {1.7 / 4, 0.7 / 3, 0.1, 0.0};
  const std::vector<double> oracle_rmse = {std::sqrt(30.0 / 4), std::sqrt(5.0 / 3),
                                           std::sqrt(0.5), 0.0};
  const std::vector<double> oracle_bad = {0.75, 2.0 / 3, 0.5, 0.0};
  for (size_t i = 0; i < 4; ++i) {
    EXPECT_NEAR(c.curve.at("abs_rel")[i], abs_rel[i], 1e-12) << i;
    EXPECT_NEAR(c.curve.at("rmse")[i], rmse[i], 1e-12) << i;
    EXPECT_NEAR(c.curve.at("one_minus_a1")[i], bad[i], 1e-12) << i;
    EXPECT_NEAR(c.oracle.at("abs_rel")[i], oracle_abs_rel[i], 1e-12) << i;
    EXPECT_NEAR(c.oracle.at("rmse")[i], oracle_rmse[i], 1e-12) << i;
    EXPECT_NEAR(c.oracle.at("one_minus_a1")[i], oracle_bad[i], 1e-12) << i;
  }
  // curve - oracle = 0, 1/3, 0.25, 0.5 -> 0.25 * (1/6 + 7/24 + 3/8) = 5/24.
  EXPECT_NEAR(c.ause.at("abs_rel"), 5.0 / 24, 1e-12);
  // The uncertainty equal to the abs rel error is the oracle ranking: AUSE 0.
  auto by_error = torch::tensor({{0.5, 0.0, 0.0}, {1.0, 0.2, 0.0}});
  EXPECT_NEAR(sparsification(pred, gt, by_error, {}, 0.25).ause.at("abs_rel"), 0.0, 1e-15);
}

TEST(Sparsification, RandomCurveIsDeterministicPerSeed) {
  const auto s = make_scene(4);
  const auto u = abs_rel_error(s);
  const auto a = sparsification(s.pred, s.gt, u, {}, 0.02, 7);
  const auto b = sparsification(s.pred, s.gt, u, {}, 0.02, 7);
  const auto other = sparsification(s.pred, s.gt, u, {}, 0.02, 8);
  EXPECT_EQ(a.random.at("abs_rel"), b.random.at("abs_rel"));
  EXPECT_EQ(a.aurg.at("rmse"), b.aurg.at("rmse"));
  EXPECT_NE(a.random.at("abs_rel"), other.random.at("abs_rel"));
  EXPECT_EQ(a.curve.at("abs_rel"), other.curve.at("abs_rel"));
}

TEST(Sparsification, RejectsBadInput) {
  const auto s = make_scene(5);
  EXPECT_THROW(sparsification(s.pred, s.gt, torch::zeros({24, 31}), {}), c10::Error);
  EXPECT_THROW(sparsification(s.pred, s.gt, torch::zeros({24 * 32}), {}), c10::Error);
  EXPECT_THROW(sparsification(s.pred, torch::zeros({24, 32}), torch::zeros({24, 32}), {}),
               std::invalid_argument);
  for (double step : {0.0, 1.0, -0.02}) {
    EXPECT_THROW(sparsification(s.pred, s.gt, torch::zeros({24, 32}), {}, step),
                 std::invalid_argument);
  }
  auto u = torch::zeros({24, 32}, torch::kFloat64);
  u.masked_fill_(s.gt > 0, std::nan(""));
  EXPECT_NE(error_of([&] { sparsification(s.pred, s.gt, u, {}); }).find("uncertainty"),
            std::string::npos);
}

TEST(Sparsification, AccumulatorAveragesImages) {
  const auto s1 = make_scene(6);
  const auto s2 = make_scene(7);
  const auto a = sparsification(s1.pred, s1.gt, torch::rand({24, 32}) + abs_rel_error(s1), {});
  const auto b = sparsification(s2.pred, s2.gt, -abs_rel_error(s2), {});
  SparsificationAccumulator acc;
  EXPECT_THROW(acc.mean(), std::invalid_argument);
  acc.add(a);
  acc.add(b);
  EXPECT_EQ(acc.count(), 2);
  const auto m = acc.mean();
  EXPECT_EQ(m.frames, 2);
  EXPECT_EQ(m.fractions, a.fractions);
  for (const auto& metric : sparsification_metrics()) {
    EXPECT_NEAR(m.ause.at(metric), 0.5 * (a.ause.at(metric) + b.ause.at(metric)), 1e-12) << metric;
    EXPECT_NEAR(m.aurg.at(metric), 0.5 * (a.aurg.at(metric) + b.aurg.at(metric)), 1e-12) << metric;
    for (size_t i = 0; i < m.fractions.size(); ++i) {
      EXPECT_NEAR(m.curve.at(metric)[i], 0.5 * (a.curve.at(metric)[i] + b.curve.at(metric)[i]),
                  1e-12);
      EXPECT_NEAR(m.oracle.at(metric)[i], 0.5 * (a.oracle.at(metric)[i] + b.oracle.at(metric)[i]),
                  1e-12);
    }
  }
  // Another fraction grid cannot be averaged in; incomplete curves are rejected.
  EXPECT_THROW(acc.add(sparsification(s1.pred, s1.gt, abs_rel_error(s1), {}, 0.1)),
               std::invalid_argument);
  EXPECT_THROW(acc.add(SparsificationCurves{}), std::invalid_argument);
  EXPECT_EQ(acc.count(), 2);
}

TEST(Sparsification, JsonHasEveryField) {
  const auto s = make_scene(8);
  const auto c = sparsification(s.pred, s.gt, abs_rel_error(s), {});
  const auto json = io::json_text(sparsification_json(c));
  EXPECT_EQ(json.front(), '{');
  EXPECT_EQ(json.back(), '\n');
  EXPECT_EQ(json.rfind("{\"ause\":{\"abs_rel\":", 0), 0u) << json;
  for (const char* key : {"\"aurg\":{\"abs_rel\":", "\"curve\":{\"abs_rel\":[",
                          "\"oracle\":{\"abs_rel\":[", "\"random\":{\"abs_rel\":[",
                          "\"one_minus_a1\":[", "\"rmse\":", "\"fractions\":[0.0,0.02,0.04,",
                          ",\"frames\":1}"}) {
    EXPECT_NE(json.find(key), std::string::npos) << key << "\n" << json;
  }
  const auto start = json.find("\"fractions\":[");
  const auto end = json.find(']', start);
  const auto fractions = json.substr(start, end - start);
  EXPECT_EQ(std::count(fractions.begin(), fractions.end(), ','), 49) << fractions;
  EXPECT_NE(fractions.find(",0.98"), std::string::npos) << fractions;
}

TEST(Sparsification, PlotWritesPngAndCsv) {
  const auto dir = temp_dir();
  const auto s1 = make_scene(9);
  const auto s2 = make_scene(10);
  const auto a = sparsification(s1.pred, s1.gt, abs_rel_error(s1), {});
  const auto b = sparsification(s2.pred, s2.gt, torch::rand({24, 32}), {});
  const std::string png = dir + "/plots/abs_rel.png";
  write_sparsification_plot(png, {{"good", &a}, {"rand", &b}}, "abs_rel");
  ASSERT_TRUE(std::filesystem::exists(png));
  const auto size = io::read_image_size(png);
  EXPECT_EQ(size.width, 640);
  EXPECT_EQ(size.height, 400);
  const auto image = io::read_rgb(png);
  EXPECT_EQ(image[0][0][0].item<float>(), 1.0f);  // white background outside the axes
  EXPECT_LT(image.min().item<float>(), 0.5f);    // something was drawn
  const auto lines = io::read_lines(dir + "/plots/abs_rel.csv");
  ASSERT_EQ(lines.size(), 51u);
  EXPECT_EQ(lines[0],
            "fraction,good_curve,good_oracle,good_random,rand_curve,rand_oracle,rand_random");
  EXPECT_EQ(lines[1].rfind("0,", 0), 0u) << lines[1];
  EXPECT_EQ(lines[50].rfind("0.98,", 0), 0u) << lines[50];
  EXPECT_EQ(std::count(lines[25].begin(), lines[25].end(), ','), 6) << lines[25];
  write_sparsification_plot(dir + "/one_minus_a1.png", {{"good", &a}}, "one_minus_a1");
  EXPECT_TRUE(std::filesystem::exists(dir + "/one_minus_a1.csv"));

  EXPECT_THROW(write_sparsification_plot(dir + "/x.png", {{"good", &a}}, "a1"),
               std::invalid_argument);
  EXPECT_THROW(write_sparsification_plot(dir + "/x.png", {}, "rmse"), std::invalid_argument);
  const auto coarse = sparsification(s1.pred, s1.gt, abs_rel_error(s1), {}, 0.1);
  EXPECT_THROW(
      write_sparsification_plot(dir + "/x.png", {{"good", &a}, {"coarse", &coarse}}, "rmse"),
      std::invalid_argument);
}

}  // namespace
}  // namespace fd::eval
