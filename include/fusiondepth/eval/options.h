// Options of the evaluation (the `eval` config section).
#pragma once

#include <string>

namespace fd::eval {

struct EvalOptions {
  // Ground truth and predictions are capped at this depth (metres); the paper uses 80.
  double max_depth = 80.0;
  // Ground truth below this depth is invalid (metres).
  double min_depth = 1e-3;
  // Per-image median scaling: "auto" (on for PoseNet poses, off for metric poses), "true", "false".
  std::string median_scaling = "auto";
  // Multi-view stage: fraction of pixels kept when ranking by the predicted uncertainty.
  double coverage = 0.5;
  // Evaluate every n-th test frame (1 = all; fused evaluation and fused inference).
  int frame_stride = 1;

  void Check() const;
};

}  // namespace fd::eval
