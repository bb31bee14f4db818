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
#include "fusiondepth/eval/sparsification.h"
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

// Mean of the last stage's uncertainty over one pixel group's valid pixels (frames averaged).
struct GroupUncertainty {
  double log_var = 0;   // f_u's log-variance (eq. 5); NaN without the uncertainty head
  double entropy = 0;   // entropy of the probability volume (nats)
  int64_t frames = 0;
};

struct MvsEvalResult {
  EvaluationResult all;           // every valid pixel
  DepthErrors confident;          // the `coverage` most confident pixels per frame, by the uncertainty
  DepthErrors confident_entropy;  // the same, ranked by the probability volume's entropy alone
  double coverage = 0;
  GroupErrors groups;             // empty when the dataset has no label_2
  std::map<std::string, GroupUncertainty> group_uncertainty;  // the same groups
  // Sparsification of the last stage's depth (sparsification.h), ranked by the uncertainty
  // (log-variance, or -confidence without the head) and by the entropy.
  // (Frames whose ranking is not finite at every valid pixel are left out of that curve, counted
  // in sparsification_skipped; a curve with no frame stays empty.)
  SparsificationCurves sparsification, sparsification_entropy;
  int64_t sparsification_skipped = 0;
  double seconds_per_frame = 0;   // MVSNet forward
};

// JSON of an MVS evaluation: errors_json of all pixels, then coverage, confident,
// confident_entropy, groups, group_uncertainty, ause, ause_entropy, sparsification_skipped and both
// sparsification curves.
io::Json mvs_json(const MvsEvalResult& result, bool median_scaling);

MvsEvalResult evaluate_mvs(const MvsEvalOptions& options);

}  // namespace fd::eval
