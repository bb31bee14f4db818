#include "fusiondepth/eval/options.h"

#include <cmath>

#include "fusiondepth/core/check.h"

namespace fd::eval {

void EvalOptions::Check() const {
  FD_CHECK_ARG(std::isfinite(min_depth) && min_depth > 0, "eval.min_depth must be > 0, got ", min_depth);
  FD_CHECK_ARG(std::isfinite(max_depth) && max_depth > min_depth,
               "eval.max_depth must be greater than eval.min_depth (", min_depth, "), got ", max_depth);
  FD_CHECK_ARG(coverage > 0 && coverage <= 1, "eval.coverage must be in (0,1], got ", coverage);
  FD_CHECK_ARG(frame_stride >= 1, "eval.frame_stride must be >= 1, got ", frame_stride);
  FD_CHECK_ARG(median_scaling == "auto" || median_scaling == "true" || median_scaling == "false",
               "eval.median_scaling must be auto, true or false, got '", median_scaling, "'");
}

}  // namespace fd::eval
