#include "fusiondepth/eval/sparsification.h"

#include <ATen/CPUGeneratorImpl.h>
#include <torch/torch.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/io/plot.h"
#include "fusiondepth/io/text.h"

namespace fd::eval {

namespace {

constexpr double kFractionTolerance = 1e-9;

// numpy.median: the mean of the two middle values for an even count (as metrics.cpp).
double numpy_median(const torch::Tensor& values) {
  auto sorted = std::get<0>(values.sort());
  const int64_t n = sorted.size(0);
  if (n % 2 == 1) return sorted[n / 2].item<double>();
  return 0.5 * (sorted[n / 2 - 1].item<double>() + sorted[n / 2].item<double>());
}

bool is_metric(const std::string& name) {
  const auto& names = sparsification_metrics();
  return std::find(names.begin(), names.end(), name) != names.end();
}

// 0, step, 2*step, ... while below 1 (a 1e-9 margin so that 50 * 0.02 is not kept).
std::vector<double> make_fractions(double step) {
  std::vector<double> fractions;
  for (int64_t i = 0;; ++i) {
    const double f = static_cast<double>(i) * step;
    if (f >= 1.0 - kFractionTolerance) break;
    fractions.push_back(f);
  }
  return fractions;
}

// Pixels kept per fraction: n - floor(f*n) (the 1e-9 absorbs f's binary representation), >= 1.
torch::Tensor kept_counts(const std::vector<double>& fractions, int64_t n) {
  std::vector<int64_t> kept;
  kept.reserve(fractions.size());
  for (double f : fractions) {
    const double exact = f * static_cast<double>(n);
    auto removed = static_cast<int64_t>(std::floor(exact + kFractionTolerance));
    removed = std::clamp<int64_t>(removed, 0, n - 1);
    kept.push_back(n - removed);
  }
  return torch::from_blob(kept.data(), {static_cast<int64_t>(kept.size())}, torch::kLong).clone();
}

// Indices ordering the pixels from the most confident (lowest key) to the least confident: the
// stable descending sort (the removal order) reversed, so that the kept pixels are a prefix.
torch::Tensor confident_first(const torch::Tensor& key) {
  return std::get<1>(key.sort(c10::optional<bool>(true), 0, /*descending=*/true)).flip({0});
}

// ordered: [n,3] per-pixel (abs rel error, squared error, thresh >= 1.25), most confident first.
// Returns [F,3]: abs_rel, rmse, 1 - a1 over the first kept[i] pixels, via one cumulative sum.
torch::Tensor kept_metrics(const torch::Tensor& ordered, const torch::Tensor& kept) {
  auto sums = ordered.cumsum(0).index_select(0, kept - 1);
  auto means = sums / kept.to(torch::kFloat64).unsqueeze(1);
  return torch::stack({means.select(1, 0), means.select(1, 1).sqrt(), means.select(1, 2)}, 1);
}

std::vector<double> column(const torch::Tensor& values, int64_t j) {
  auto c = values.select(1, j).contiguous();
  const double* data = c.data_ptr<double>();
  return std::vector<double>(data, data + c.numel());
}

// Trapezoidal area of (upper - lower) over x.
double area_between(const std::vector<double>& x, const std::vector<double>& upper,
                    const std::vector<double>& lower) {
  double area = 0;
  for (size_t i = 0; i + 1 < x.size(); ++i) {
    const double d0 = upper[i] - lower[i];
    const double d1 = upper[i + 1] - lower[i + 1];
    area += 0.5 * (x[i + 1] - x[i]) * (d0 + d1);
  }
  return area;
}

bool same_fractions(const std::vector<double>& a, const std::vector<double>& b) {
  if (a.size() != b.size()) return false;
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::abs(a[i] - b[i]) > kFractionTolerance) return false;
  }
  return true;
}

const std::vector<double>& values_of(const std::map<std::string, std::vector<double>>& curves,
                                     const std::string& metric, size_t size, const char* what,
                                     const std::string& owner) {
  const auto it = curves.find(metric);
  FD_CHECK_ARG(it != curves.end() && it->second.size() == size, "sparsification ", what, owner,
               ": expected ", size, " values for ", metric);
  return it->second;
}

void check_complete(const SparsificationCurves& c) {
  const size_t size = c.fractions.size();
  FD_CHECK_ARG(size > 0, "sparsification curves without fractions");
  for (const auto& name : sparsification_metrics()) {
    values_of(c.curve, name, size, "curve", "");
    values_of(c.oracle, name, size, "oracle", "");
    values_of(c.random, name, size, "random curve", "");
    FD_CHECK_ARG(c.ause.count(name) == 1 && c.aurg.count(name) == 1,
                 "sparsification curves without AUSE/AURG for ", name);
  }
}

std::string format_g(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.9g", v);
  return buffer;
}


// {"abs_rel":..,"rmse":..,"one_minus_a1":..} in the metric order; absent keys are left out.
template <typename Value>
io::Json json_metric_object(const std::map<std::string, Value>& values) {
  io::Json out = io::Json::object();
  for (const auto& name : sparsification_metrics()) {
    const auto it = values.find(name);
    if (it != values.end()) out[name] = it->second;
  }
  return out;
}

std::string csv_name(std::string name) {
  for (auto& ch : name) {
    if (ch == ',' || ch == '\n' || ch == '\r' || ch == '"') ch = '_';
  }
  return name;
}

}  // namespace

io::Json metric_values_json(const std::map<std::string, double>& values) { return json_metric_object(values); }

const std::vector<std::string>& sparsification_metrics() {
  static const std::vector<std::string> names = {"abs_rel", "rmse", "one_minus_a1"};
  return names;
}

SparsificationCurves sparsification(const torch::Tensor& pred, const torch::Tensor& gt,
                                    const torch::Tensor& uncertainty,
                                    const DepthErrorOptions& options, double step, uint64_t seed) {
  TORCH_CHECK(pred.dim() == 2 && gt.dim() == 2 && uncertainty.dim() == 2,
              "pred, gt and uncertainty must be [H,W], got ", pred.sizes(), ", ", gt.sizes(),
              " and ", uncertainty.sizes());
  TORCH_CHECK(pred.sizes() == gt.sizes() && uncertainty.sizes() == gt.sizes(), "pred ",
              pred.sizes(), ", gt ", gt.sizes(), " and uncertainty ", uncertainty.sizes(),
              " must have the same size");
  FD_CHECK_ARG(options.min_depth > 0 && options.max_depth > options.min_depth,
               "invalid depth range [", options.min_depth, ", ", options.max_depth, "]");
  FD_CHECK_ARG(std::isfinite(step) && step >= 1e-4 && step < 1,
               "sparsification step must be in [1e-4, 1), got ", step);
  auto g = gt.detach().to(torch::kCPU, torch::kFloat64);
  auto p = pred.detach().to(torch::kCPU, torch::kFloat64);
  auto u = uncertainty.detach().to(torch::kCPU, torch::kFloat64);
  auto mask = (g > options.min_depth) & (g < options.max_depth);
  g = g.masked_select(mask);
  p = p.masked_select(mask);
  u = u.masked_select(mask);
  const int64_t n = g.size(0);
  FD_CHECK_ARG(n > 0, "no valid ground-truth pixel in (", options.min_depth, ", ",
               options.max_depth, ")");
  FD_CHECK_ARG(torch::isfinite(p).all().item<bool>(), "the prediction has non-finite values");
  FD_CHECK_ARG(torch::isfinite(u).all().item<bool>(),
               "the uncertainty has non-finite values at valid pixels");
  if (options.median_scaling) {
    const double mp = numpy_median(p);
    FD_CHECK_ARG(mp > 0, "median scaling: the median prediction is not positive (", mp, ")");
    p = p * (numpy_median(g) / mp);
  }
  p = p.clamp(options.min_depth, options.max_depth);

  // Per-pixel errors whose means are abs_rel, rmse^2 and 1 - a1.
  auto diff = g - p;
  auto abs_rel = diff.abs() / g;
  auto squared = diff * diff;
  auto thresh = torch::max(g / p, p / g);
  auto errors = torch::stack({abs_rel, squared, (thresh >= 1.25).to(torch::kFloat64)}, 1);

  SparsificationCurves out;
  out.fractions = make_fractions(step);
  out.frames = 1;
  const auto kept = kept_counts(out.fractions, n);

  const auto by_uncertainty = kept_metrics(errors.index_select(0, confident_first(u)), kept);
  auto generator = at::detail::createCPUGenerator(seed);
  const auto permutation = torch::randperm(n, generator, torch::kLong);
  const auto by_chance = kept_metrics(errors.index_select(0, permutation), kept);
  const std::array<torch::Tensor, 3> oracle_keys = {abs_rel, squared, thresh};

  const auto& names = sparsification_metrics();
  for (size_t j = 0; j < names.size(); ++j) {
    const auto& name = names[j];
    const auto by_error =
        kept_metrics(errors.index_select(0, confident_first(oracle_keys[j])), kept);
    out.curve[name] = column(by_uncertainty, static_cast<int64_t>(j));
    out.oracle[name] = column(by_error, static_cast<int64_t>(j));
    out.random[name] = column(by_chance, static_cast<int64_t>(j));
    out.ause[name] = area_between(out.fractions, out.curve[name], out.oracle[name]);
    out.aurg[name] = area_between(out.fractions, out.random[name], out.curve[name]);
  }
  return out;
}

void SparsificationAccumulator::add(const SparsificationCurves& c) {
  FD_CHECK_ARG(c.frames > 0, "sparsification curves of no frame cannot be averaged");
  check_complete(c);
  const size_t size = c.fractions.size();
  if (frames_ == 0) {
    sum_ = SparsificationCurves();
    sum_.fractions = c.fractions;
    for (const auto& name : sparsification_metrics()) {
      sum_.curve[name].assign(size, 0.0);
      sum_.oracle[name].assign(size, 0.0);
      sum_.random[name].assign(size, 0.0);
      sum_.ause[name] = 0.0;
      sum_.aurg[name] = 0.0;
    }
  } else {
    FD_CHECK_ARG(same_fractions(sum_.fractions, c.fractions),
                 "sparsification curves with different fractions cannot be averaged (",
                 sum_.fractions.size(), " vs ", size, " steps)");
  }
  const double w = static_cast<double>(c.frames);
  for (const auto& name : sparsification_metrics()) {
    const auto& curve = c.curve.at(name);
    const auto& oracle = c.oracle.at(name);
    const auto& random = c.random.at(name);
    auto& sum_curve = sum_.curve[name];
    auto& sum_oracle = sum_.oracle[name];
    auto& sum_random = sum_.random[name];
    for (size_t i = 0; i < size; ++i) {
      sum_curve[i] += w * curve[i];
      sum_oracle[i] += w * oracle[i];
      sum_random[i] += w * random[i];
    }
    sum_.ause[name] += w * c.ause.at(name);
    sum_.aurg[name] += w * c.aurg.at(name);
  }
  frames_ += c.frames;
}

SparsificationCurves SparsificationAccumulator::mean() const {
  FD_CHECK_ARG(frames_ > 0, "no frame was evaluated");
  SparsificationCurves m = sum_;
  const double n = static_cast<double>(frames_);
  for (auto* curves : {&m.curve, &m.oracle, &m.random}) {
    for (auto& entry : *curves) {
      for (auto& v : entry.second) v /= n;
    }
  }
  for (auto& entry : m.ause) entry.second /= n;
  for (auto& entry : m.aurg) entry.second /= n;
  m.frames = frames_;
  return m;
}

io::Json sparsification_json(const SparsificationCurves& c) {
  io::Json out;
  out["ause"] = json_metric_object(c.ause);
  out["aurg"] = json_metric_object(c.aurg);
  out["fractions"] = c.fractions;
  out["curve"] = json_metric_object(c.curve);
  out["oracle"] = json_metric_object(c.oracle);
  out["random"] = json_metric_object(c.random);
  out["frames"] = c.frames;
  return out;
}

void write_sparsification_plot(
    const std::string& png_path,
    const std::vector<std::pair<std::string, const SparsificationCurves*>>& series,
    const std::string& metric) {
  FD_CHECK_ARG(!series.empty(), "sparsification plot ", png_path, ": no series");
  FD_CHECK_ARG(is_metric(metric), "unknown sparsification metric '", metric,
               "' (abs_rel, rmse, one_minus_a1)");
  for (const auto& entry : series) {
    FD_CHECK_ARG(entry.second != nullptr, "sparsification plot: series '", entry.first,
                 "' has no curves");
  }
  const auto& fractions = series.front().second->fractions;
  FD_CHECK_ARG(!fractions.empty(), "sparsification plot: series '", series.front().first,
               "' has no fractions");
  const size_t size = fractions.size();
  struct Lines {
    const std::vector<double>* curve;
    const std::vector<double>* oracle;
    const std::vector<double>* random;
  };
  std::vector<Lines> lines;
  for (const auto& [name, curves] : series) {
    FD_CHECK_ARG(same_fractions(curves->fractions, fractions), "sparsification plot: series '",
                 name, "' has other fractions than '", series.front().first, "'");
    const std::string owner = " of '" + name + "'";
    lines.push_back({&values_of(curves->curve, metric, size, "curve", owner),
                     &values_of(curves->oracle, metric, size, "oracle", owner),
                     &values_of(curves->random, metric, size, "random curve", owner)});
  }

  std::string csv = "fraction";
  for (const auto& entry : series) {
    const auto name = csv_name(entry.first);
    csv += "," + name + "_curve," + name + "_oracle," + name + "_random";
  }
  csv += "\n";
  for (size_t i = 0; i < size; ++i) {
    csv += format_g(fractions[i]);
    for (const auto& l : lines) {
      csv += "," + format_g((*l.curve)[i]) + "," + format_g((*l.oracle)[i]) + "," +
             format_g((*l.random)[i]);
    }
    csv += "\n";
  }
  io::write_file_atomic(std::filesystem::path(png_path).replace_extension(".csv").string(), csv);

  // Per series its curve (solid) and oracle (dashed, same colour); the first series' random
  // ranking in grey.
  static const std::map<std::string, std::string> kAxis = {
      {"abs_rel", "Abs Rel"}, {"rmse", "RMSE (m)"}, {"one_minus_a1", "1 - d1 (share of pixels off by > 25%)"}};
  std::vector<io::PlotLine> plot;
  for (size_t s = 0; s < lines.size(); ++s) {
    io::PlotLine curve, oracle;
    curve.title = series[s].first;
    oracle.title = series[s].first + ": oracle";
    curve.x = oracle.x = fractions;
    curve.y = *lines[s].curve;
    oracle.y = *lines[s].oracle;
    curve.color = oracle.color = static_cast<int>(s);
    oracle.dashed = true;
    plot.push_back(curve);
    plot.push_back(oracle);
  }
  io::PlotLine random;
  random.title = series.front().first + ": random order";
  random.x = fractions;
  random.y = *lines.front().random;
  random.grey = true;
  plot.push_back(random);
  io::PlotOptions po;
  po.title = "sparsification: " + kAxis.at(metric) + " of the pixels kept";
  po.xlabel = "fraction of pixels removed, most uncertain first";
  po.ylabel = kAxis.at(metric);
  po.y_from_zero = true;
  po.x_min = 0;
  po.x_max = 1;
  po.width = 640;
  po.height = 400;
  io::write_line_plot(png_path, po, plot);
}

}  // namespace fd::eval
