// Depth metrics exactly as Monodepth2's compute_errors, the paper's table and its JSON.
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <string>

#include "fusiondepth/io/json_fwd.h"

namespace fd::eval {

struct DepthErrorOptions {
  // Valid ground truth: min_depth < gt < max_depth (metres).
  double min_depth = 1e-3;
  double max_depth = 80.0;
  // Multiply the prediction by median(gt)/median(pred) over the valid pixels first.
  bool median_scaling = false;
};

struct DepthErrors {
  double abs_rel = 0, sq_rel = 0, rmse = 0, rmse_log = 0, a1 = 0, a2 = 0, a3 = 0;
  int64_t num_pixels = 0;  // valid pixels used
  double scale = 1.0;      // median-scaling ratio applied (1 without)
};

// pred, gt: [H,W] metres (the same size); gt <= 0 is invalid. Applies the validity range, the
// optional per-image median scaling (the median of an even count is the mean of the two middle
// values, as numpy's), then clamps the prediction to [min_depth, max_depth]. Throws when no pixel
// is valid.
DepthErrors compute_depth_errors(const torch::Tensor& pred, const torch::Tensor& gt,
                                 const DepthErrorOptions& options);

// Per-image errors averaged over images.
class ErrorAccumulator {
 public:
  void add(const DepthErrors& errors);
  DepthErrors mean() const;
  int64_t count() const { return count_; }

 private:
  DepthErrors sum_{};
  int64_t count_ = 0;
};

// The paper's table: a header line and one row per call ("abs_rel | sq_rel | ..." style).
// label_width: the label column's width (a longer label widens its row).
std::string table_header(int label_width = 28);
std::string table_row(const DepthErrors& errors, const std::string& label = "", int label_width = 28);

// {"abs_rel":..,"sq_rel":..,"rmse":..,"rmse_log":..,"a1":..,"a2":..,"a3":..,"frames":N,
//  "median_scaling":bool,"scaling":S}; a caller adds its own keys after these. S says how the
// depth was scaled: `scaling` when given ("mvs_alignment"), else "median" or "metric".
io::Json errors_json(const DepthErrors& errors, int64_t frames, bool median_scaling,
                     const char* scaling = nullptr);

// The seven metrics of an errors_json object (null reads as NaN). Throws std::invalid_argument
// naming `what` and the key when one is missing or not a number.
DepthErrors errors_from_json(const io::Json& json, const std::string& what);

}  // namespace fd::eval
