#include "fusiondepth/eval/metrics.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/json.h"

namespace fd::eval {

namespace {

// numpy.median: the mean of the two middle values for an even count.
double numpy_median(const torch::Tensor& values) {
  auto sorted = std::get<0>(values.sort());
  const int64_t n = sorted.size(0);
  if (n % 2 == 1) return sorted[n / 2].item<double>();
  return 0.5 * (sorted[n / 2 - 1].item<double>() + sorted[n / 2].item<double>());
}

}  // namespace

DepthErrors compute_depth_errors(const torch::Tensor& pred, const torch::Tensor& gt,
                                 const DepthErrorOptions& options) {
  TORCH_CHECK(pred.dim() == 2 && gt.dim() == 2, "pred and gt must be [H,W], got ", pred.sizes(),
              " and ", gt.sizes());
  TORCH_CHECK(pred.sizes() == gt.sizes(), "pred ", pred.sizes(), " and gt ", gt.sizes(),
              " must have the same size (resize the prediction to the ground truth first)");
  FD_CHECK_ARG(options.min_depth > 0 && options.max_depth > options.min_depth,
               "invalid depth range [", options.min_depth, ", ", options.max_depth, "]");
  auto g = gt.detach().to(torch::kCPU, torch::kFloat64);
  auto p = pred.detach().to(torch::kCPU, torch::kFloat64);
  auto mask = (g > options.min_depth) & (g < options.max_depth);
  g = g.masked_select(mask);
  p = p.masked_select(mask);
  DepthErrors e;
  e.num_pixels = g.size(0);
  FD_CHECK_ARG(e.num_pixels > 0, "no valid ground-truth pixel in (", options.min_depth, ", ",
               options.max_depth, ")");
  FD_CHECK_ARG(torch::isfinite(p).all().item<bool>(), "the prediction has non-finite values");
  if (options.median_scaling) {
    const double mp = numpy_median(p);
    FD_CHECK_ARG(mp > 0, "median scaling: the median prediction is not positive (", mp, ")");
    e.scale = numpy_median(g) / mp;
    p = p * e.scale;
  }
  p = p.clamp(options.min_depth, options.max_depth);
  auto thresh = torch::max(g / p, p / g);
  e.a1 = (thresh < 1.25).to(torch::kFloat64).mean().item<double>();
  e.a2 = (thresh < 1.25 * 1.25).to(torch::kFloat64).mean().item<double>();
  e.a3 = (thresh < 1.25 * 1.25 * 1.25).to(torch::kFloat64).mean().item<double>();
  auto diff = g - p;
  e.rmse = (diff * diff).mean().sqrt().item<double>();
  auto log_diff = g.log() - p.log();
  e.rmse_log = (log_diff * log_diff).mean().sqrt().item<double>();
  e.abs_rel = (diff.abs() / g).mean().item<double>();
  e.sq_rel = (diff * diff / g).mean().item<double>();
  return e;
}

void ErrorAccumulator::add(const DepthErrors& e) {
  sum_.abs_rel += e.abs_rel;
  sum_.sq_rel += e.sq_rel;
  sum_.rmse += e.rmse;
  sum_.rmse_log += e.rmse_log;
  sum_.a1 += e.a1;
  sum_.a2 += e.a2;
  sum_.a3 += e.a3;
  sum_.num_pixels += e.num_pixels;
  sum_.scale += e.scale;
  ++count_;
}

DepthErrors ErrorAccumulator::mean() const {
  FD_CHECK_ARG(count_ > 0, "no frame was evaluated");
  DepthErrors m = sum_;
  const double n = static_cast<double>(count_);
  m.abs_rel /= n;
  m.sq_rel /= n;
  m.rmse /= n;
  m.rmse_log /= n;
  m.a1 /= n;
  m.a2 /= n;
  m.a3 /= n;
  m.scale /= n;
  return m;
}

std::string table_header(int label_width) {
  char buffer[128];
  std::snprintf(buffer, sizeof(buffer), " %8s %8s %8s %8s %8s %8s %8s", "abs_rel", "sq_rel", "rmse", "rmse_log",
                "d<1.25", "d<1.25^2", "d<1.25^3");
  return std::string(static_cast<size_t>(std::max(label_width, 0)), ' ') + buffer;
}

std::string table_row(const DepthErrors& e, const std::string& label, int label_width) {
  char buffer[128];
  std::snprintf(buffer, sizeof(buffer), " %8.3f %8.3f %8.3f %8.3f %8.3f %8.3f %8.3f", e.abs_rel, e.sq_rel, e.rmse,
                e.rmse_log, e.a1, e.a2, e.a3);
  const size_t width = static_cast<size_t>(std::max(label_width, 0));
  return label + std::string(label.size() < width ? width - label.size() : 0, ' ') + buffer;
}

io::Json errors_json(const DepthErrors& e, int64_t frames, bool median_scaling, const char* scaling) {
  io::Json j;
  j["abs_rel"] = e.abs_rel;
  j["sq_rel"] = e.sq_rel;
  j["rmse"] = e.rmse;
  j["rmse_log"] = e.rmse_log;
  j["a1"] = e.a1;
  j["a2"] = e.a2;
  j["a3"] = e.a3;
  j["frames"] = frames;
  j["median_scaling"] = median_scaling;
  j["scaling"] = scaling != nullptr ? scaling : median_scaling ? "median" : "metric";
  return j;
}

DepthErrors errors_from_json(const io::Json& json, const std::string& what) {
  FD_CHECK_ARG(json.is_object(), what, ": expected a JSON object of depth metrics");
  DepthErrors e;
  const std::pair<const char*, double*> keys[] = {{"abs_rel", &e.abs_rel}, {"sq_rel", &e.sq_rel}, {"rmse", &e.rmse},
                                                  {"rmse_log", &e.rmse_log}, {"a1", &e.a1}, {"a2", &e.a2},
                                                  {"a3", &e.a3}};
  for (const auto& [key, value] : keys) {
    const auto it = json.find(key);
    FD_CHECK_ARG(it != json.end() && (it->is_number() || it->is_null()), what, ": '", key,
                 "' is missing or not a number");
    *value = it->is_null() ? std::nan("") : it->get<double>();
  }
  return e;
}

}  // namespace fd::eval
