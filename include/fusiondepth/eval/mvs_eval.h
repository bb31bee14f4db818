// Evaluation of the multi-view stage, and the per-class breakdown (static textured surfaces, low
// texture, moving cars) that shows where monocular and multi-view depth complement each other.
#pragma once

#include <map>
#include <string>
#include <vector>

#include "fusiondepth/data/options.h"
#include "fusiondepth/eval/evaluate.h"
#include "fusiondepth/eval/groups.h"
#include "fusiondepth/eval/options.h"
#include "fusiondepth/nets/options.h"

namespace fd::eval {

struct MvsEvalOptions {
  data::DatasetOptions data;      // test_sequences; frame_ids give the source views
  nets::CascadeMvsOptions mvs;
  EvalOptions eval;               // median scaling: off unless eval.median_scaling = true
  std::string checkpoint;
  std::string device = "auto";
  std::string out_dir;            // frames.csv and previews ("" = none)
  int previews = 4;
  // Fraction of each frame's valid pixels kept when ranking by the predicted uncertainty.
  double coverage = 0.5;
};

struct MvsEvalResult {
  EvaluationResult all;           // every valid pixel
  DepthErrors confident;          // the `coverage` most confident pixels per frame
  double coverage = 0;
  GroupErrors groups;             // empty when the dataset has no label_2
  double seconds_per_frame = 0;   // MVSNet forward
};

MvsEvalResult evaluate_mvs(const MvsEvalOptions& options);

}  // namespace fd::eval
