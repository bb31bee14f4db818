#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "fusiondepth/eval/evaluate.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/eval/metrics.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/npy.h"
#include "fusiondepth/io/text.h"
#include "test_utils.h"

namespace fd::eval {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;

TEST(DepthErrors, HandComputedValues) {
  // gt = [2, 4, 5, 10], pred = [1, 4, 10, 8]; a 0 and a 90 in gt are invalid (cap 80).
  auto gt = torch::tensor({{2.0, 4.0, 0.0}, {5.0, 10.0, 90.0}});
  auto pred = torch::tensor({{1.0, 4.0, 3.0}, {10.0, 8.0, 1.0}});
  const auto e = compute_depth_errors(pred, gt, {});
  EXPECT_EQ(e.num_pixels, 4);
  // |gt-pred|/gt = 0.5, 0, 1, 0.2
  EXPECT_NEAR(e.abs_rel, (0.5 + 0 + 1 + 0.2) / 4, 1e-12);
  // (gt-pred)^2/gt = 0.5, 0, 5, 0.4
  EXPECT_NEAR(e.sq_rel, (0.5 + 0 + 5 + 0.4) / 4, 1e-12);
  EXPECT_NEAR(e.rmse, std::sqrt((1 + 0 + 25 + 4) / 4.0), 1e-12);
  const double l = std::log(2.0), m = std::log(0.5), n = std::log(10.0 / 8.0);
  EXPECT_NEAR(e.rmse_log, std::sqrt((l * l + 0 + m * m + n * n) / 4), 1e-12);
  // thresh = 2, 1, 2, 1.25 -> a1 counts < 1.25 strictly: only 1 -> 0.25
  EXPECT_NEAR(e.a1, 0.25, 1e-12);
  EXPECT_NEAR(e.a2, 0.5, 1e-12);   // < 1.5625: 1, 1.25
  EXPECT_NEAR(e.a3, 0.5, 1e-12);   // < 1.953: 1, 1.25 (2 is not)
}

TEST(DepthErrors, MedianScalingUsesNumpysMedian) {
  // Even count: median(gt) = (4+5)/2 = 4.5, median(pred) = (2+3)/2 = 2.5.
  auto gt = torch::tensor({{2.0, 4.0}, {5.0, 10.0}});
  auto pred = torch::tensor({{1.0, 2.0}, {3.0, 5.0}});
  DepthErrorOptions o;
  o.median_scaling = true;
  const auto e = compute_depth_errors(pred, gt, o);
  EXPECT_NEAR(e.scale, 4.5 / 2.5, 1e-12);
  const double s = 1.8;
  const double abs_rel = (std::abs(2 - s) / 2 + std::abs(4 - 2 * s) / 4 + std::abs(5 - 3 * s) / 5 +
                          std::abs(10 - 5 * s) / 10) / 4;
  EXPECT_NEAR(e.abs_rel, abs_rel, 1e-12);
  // A prediction that is gt up to scale is perfect after median scaling.
  auto perfect = compute_depth_errors(gt * 0.1, gt, o);  // float32 inputs: 1e-7 relative
  EXPECT_NEAR(perfect.abs_rel, 0, 1e-6);
  EXPECT_NEAR(perfect.rmse, 0, 1e-6);
  EXPECT_EQ(perfect.a1, 1.0);
}

TEST(DepthErrors, ClampsPredictionsAndRejectsEmptyOrMismatchedInput) {
  auto gt = torch::tensor({{10.0, 20.0}});
  auto pred = torch::tensor({{0.0, 500.0}});  // clamped to 1e-3 and 80
  const auto e = compute_depth_errors(pred, gt, {});
  EXPECT_NEAR(e.rmse, std::sqrt(((10 - 1e-3) * (10 - 1e-3) + 60.0 * 60.0) / 2), 1e-9);
  EXPECT_THROW(compute_depth_errors(pred, torch::zeros({1, 2}), {}), std::invalid_argument);
  EXPECT_THROW(compute_depth_errors(torch::zeros({2, 2}), gt, {}), c10::Error);
  auto nan_pred = torch::tensor({{std::nan(""), 1.0}});
  EXPECT_NE(error_of([&] { compute_depth_errors(nan_pred, gt, {}); }).find("non-finite"), std::string::npos);
}

TEST(DepthErrors, AccumulatorAveragesPerImage) {
  ErrorAccumulator acc;
  DepthErrors a, b;
  a.abs_rel = 0.1;
  b.abs_rel = 0.3;
  a.a1 = 1.0;
  acc.add(a);
  acc.add(b);
  EXPECT_NEAR(acc.mean().abs_rel, 0.2, 1e-12);
  EXPECT_NEAR(acc.mean().a1, 0.5, 1e-12);
  EXPECT_THROW(ErrorAccumulator().mean(), std::invalid_argument);
  auto json = errors_json(acc.mean(), 2, true);
  json["mean_inliers"] = 5;
  const std::string text = io::json_text(json);
  EXPECT_EQ(text.rfind("{\"abs_rel\":0.2,\"sq_rel\":", 0), 0u) << text;
  EXPECT_NE(text.find("\"frames\":2"), std::string::npos) << text;
  EXPECT_NE(text.find("\"median_scaling\":true,\"scaling\":\"median\""), std::string::npos) << text;
  EXPECT_NE(text.find(",\"mean_inliers\":5}\n"), std::string::npos) << text;
  // Not finite -> null; a label that is not UTF-8 does not throw.
  DepthErrors bad;
  bad.rmse = std::nan("");
  EXPECT_TRUE(std::isnan(errors_json(bad, 0, false).at("rmse").get<double>()));
  EXPECT_NE(io::json_text(errors_json(bad, 0, false)).find("\"rmse\":null"), std::string::npos);
  EXPECT_NE(io::json_text(io::Json{{"label", "\xff"}}).find("\"label\":\"\xef\xbf\xbd\""), std::string::npos);
  EXPECT_NE(table_header().find("abs_rel"), std::string::npos);
  EXPECT_NE(table_row(acc.mean(), "x").find("0.200"), std::string::npos);
}

TEST(EvaluateDirectories, MatchesFilesByNameAndResizesPredictions) {
  const auto dir = temp_dir();
  auto gt = torch::full({8, 16}, 10.0);
  gt[0][0] = 0;
  io::write_depth_png(dir + "/gt/000000.png", gt);
  io::write_depth_png(dir + "/gt/000001.png", gt * 2);
  io::write_depth_png(dir + "/gt/000002.png", torch::zeros({8, 16}));  // no valid GT
  io::write_depth_png(dir + "/pred/000000.png", torch::full({4, 8}, 10.0));
  io::write_npy(dir + "/pred/000001.npy", torch::full({8, 16}, 10.0));
  io::write_npy(dir + "/pred/000002.npy", torch::full({8, 16}, 10.0));
  const auto r = evaluate_directories(dir + "/pred", dir + "/gt", {});
  ASSERT_EQ(r.frames.size(), 2u);
  EXPECT_EQ(r.skipped_no_gt, 1);
  EXPECT_NEAR(r.frames[0].errors.abs_rel, 0, 1e-6);
  EXPECT_NEAR(r.frames[1].errors.abs_rel, 0.5, 1e-6);
  EXPECT_NEAR(r.mean.abs_rel, 0.25, 1e-6);
  write_frame_csv(dir + "/frames.csv", r.frames);
  EXPECT_EQ(io::read_lines(dir + "/frames.csv").size(), 3u);
  DepthErrorOptions median;
  median.median_scaling = true;
  EXPECT_NEAR(evaluate_directories(dir + "/pred", dir + "/gt", median).mean.abs_rel, 0, 1e-6);
  // A GT file without its prediction names both.
  io::write_depth_png(dir + "/gt/000003.png", gt);
  auto msg = error_of([&] { evaluate_directories(dir + "/pred", dir + "/gt", {}); });
  EXPECT_NE(msg.find("gt/000003.png"), std::string::npos) << msg;
  EXPECT_NE(msg.find("pred/000003.npy"), std::string::npos) << msg;
  msg = error_of([&] { evaluate_directories(dir + "/none", dir + "/gt", {}); });
  EXPECT_NE(msg.find("prediction folder not found: " + dir + "/none"), std::string::npos) << msg;
}

}  // namespace
}  // namespace fd::eval
