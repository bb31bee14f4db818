// Evaluation of predicted depth maps stored as files against ground-truth files.
#pragma once

#include <string>
#include <vector>

#include "fusiondepth/eval/metrics.h"

namespace fd::eval {

struct FrameErrors {
  std::string name;  // file stem, e.g. "000042"
  DepthErrors errors;
};

struct EvaluationResult {
  DepthErrors mean;                  // averaged over frames
  std::vector<FrameErrors> frames;   // per frame, in name order
  int64_t skipped_no_gt = 0;         // frames whose GT had no valid pixel
};

// Matches NNNNNN.png (16-bit, depth*256) or NNNNNN.npy (float [H,W] metres) in pred_dir against
// NNNNNN.png in gt_dir by name. Predictions are resized (bilinear) to the GT size. Throws when a
// GT file lacks its prediction, when pred_dir holds both .png and .npy for one frame, or when
// nothing matches.
EvaluationResult evaluate_directories(const std::string& pred_dir, const std::string& gt_dir,
                                      const DepthErrorOptions& options);

// The per-image constant-depth baseline: a flat prediction with per-image median scaling, i.e.
// the median GT depth everywhere (the reference a monocular model must beat). Frames as above.
EvaluationResult evaluate_constant_baseline(const std::string& gt_dir, const DepthErrorOptions& options);

// Per-frame CSV (name + the seven metrics + scale), written atomically.
void write_frame_csv(const std::string& path, const std::vector<FrameErrors>& frames);

}  // namespace fd::eval
