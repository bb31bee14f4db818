// Sparsification curves for per-pixel uncertainty (Ilg et al., "Uncertainty Estimates and
// Multi-Hypotheses Networks for Optical Flow", ECCV 2018; used for depth by Poggi et al. 2020).
// The valid pixels of one image are ranked by their uncertainty (higher = less confident); the
// most uncertain fraction f = 0, step, 2*step, ... (< 1) is removed and the rest is evaluated,
// which gives the sparsification curve of each metric. The oracle ranks the pixels by that
// metric's true per-pixel error instead (the best possible ranking); a random permutation gives
// the random curve (flat in expectation).
//
// Metrics (all errors, lower is better): "abs_rel", "rmse" and "one_minus_a1" (1 - delta<1.25).
// Oracle rankings: |gt-pred|/gt, (gt-pred)^2 and max(gt/pred, pred/gt) respectively.
//   AUSE = trapezoidal area between the curve and the oracle over the fractions (lower is better;
//          0 when the uncertainty orders the pixels as their error does).
//   AURG = area between the random curve and the curve (higher is better; negative when the
//          uncertainty ranks worse than chance).
// Per-image curves are averaged over images (as Ilg et al.).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <map>
#include <string>
#include <utility>
#include <vector>

#include "fusiondepth/eval/metrics.h"

namespace fd::eval {

struct SparsificationCurves {
  // Removed fractions: 0, step, 2*step, ... (< 1); 0, 0.02, ..., 0.98 for the default step.
  std::vector<double> fractions;
  // Keyed by metric ("abs_rel", "rmse", "one_minus_a1"), one value per fraction.
  std::map<std::string, std::vector<double>> curve, oracle, random;
  std::map<std::string, double> ause, aurg;
  int64_t frames = 0;  // images averaged (1 for one image)
};

// The metric keys in their reporting order: "abs_rel", "rmse", "one_minus_a1".
const std::vector<std::string>& sparsification_metrics();

// One image. pred, gt, uncertainty: [H,W] (the same size). The valid pixels, the optional median
// scaling and the clamping are those of compute_depth_errors. For each fraction f, the
// n - floor(f*n) least uncertain valid pixels are kept (ties keep the stable sort's order). The
// random curve uses a permutation drawn from a CPU generator seeded with `seed` (deterministic).
// Throws std::invalid_argument for no valid pixel, a non-finite prediction or uncertainty at a
// valid pixel, a bad depth range or a step outside [1e-4, 1); c10::Error for bad shapes.
SparsificationCurves sparsification(const torch::Tensor& pred, const torch::Tensor& gt,
                                    const torch::Tensor& uncertainty,
                                    const DepthErrorOptions& options, double step = 0.02,
                                    uint64_t seed = 0);

// Averages per-image curves, AUSE and AURG (each added curve weighs its `frames`, so adding
// per-image results gives the plain mean over images). All added curves need the same fractions.
class SparsificationAccumulator {
 public:
  void add(const SparsificationCurves& curves);
  SparsificationCurves mean() const;  // frames = images added; throws when empty
  int64_t count() const { return frames_; }

 private:
  SparsificationCurves sum_;
  int64_t frames_ = 0;
};

// {"abs_rel":..,"rmse":..,"one_minus_a1":..} of the keys present (an AUSE or AURG map), in the
// reporting order; non-finite numbers are written as null.
io::Json metric_values_json(const std::map<std::string, double>& values);

// {"ause":{"abs_rel":..,"rmse":..,"one_minus_a1":..},"aurg":{..},"fractions":[..],
//  "curve":{"abs_rel":[..],..},"oracle":{..},"random":{..},"frames":N}.
io::Json sparsification_json(const SparsificationCurves& curves);

// The numbers of a plot of `metric` (one of sparsification_metrics()) against the removed
// fraction as a CSV (png_path with the extension .csv): fraction,<name>_curve,<name>_oracle,
// <name>_random,... one row per fraction; then the 640x400 plot itself (io::write_line_plot):
// per series its curve (solid) and its oracle (dashed, same colour), and the random curve of the
// first series in grey, with axes, labels and a legend. All series need the same fractions.
// Throws FileError when gnuplot cannot draw it (the CSV is written by then).
void write_sparsification_plot(
    const std::string& png_path,
    const std::vector<std::pair<std::string, const SparsificationCurves*>>& series,
    const std::string& metric);

}  // namespace fd::eval
