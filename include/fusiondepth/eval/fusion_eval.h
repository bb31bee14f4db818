// Test-time fusion (the paper's Table 1 "FusionDepth" rows): DepthNet depth and uncertainty,
// refined by the MVS observations of the view sets through the consistency check and the
// Bayesian filter; the DepthNet alone and the MVSNet alone from the same pass; sparsification
// curves and AUSE of the uncertainty before and after the refinement (paper Fig. 5).
#pragma once

#include <cstdint>
#include <string>

#include "fusiondepth/data/options.h"
#include "fusiondepth/eval/evaluate.h"
#include "fusiondepth/eval/groups.h"
#include "fusiondepth/eval/options.h"
#include "fusiondepth/eval/sparsification.h"
#include "fusiondepth/fusion/options.h"
#include "fusiondepth/nets/options.h"

namespace fd::eval {

struct FusedEvalOptions {
  data::DatasetOptions data;      // test_sequences; frame_ids must hold the view-set offsets
  nets::DepthNetOptions depth;    // with the uncertainty head
  nets::CascadeMvsOptions mvs;
  fusion::FusionOptions fusion;
  EvalOptions eval;
  std::string pose_source = "gt";  // decides scale alignment (fusion.align_scale = auto) and
                                   // median scaling (eval.median_scaling = auto)
  std::string depth_checkpoint;   // DepthNet weights ("depth" module): train_fusion's or train_mono's
  std::string mvs_checkpoint;     // MVSNet weights ("mvs" module)
  std::string device = "auto";
  std::string out_dir;            // frames.csv, previews, sparsification plots ("" = none)
  int previews = 4;

  bool align_scale() const;
  // The fused depth's per-image median scaling (auto: PoseNet poses without scale alignment).
  bool median_scaling() const;
  // The DepthNet-alone rows' (auto: PoseNet poses), as `evaluate --mode mono` scores them.
  bool mono_median_scaling() const;
};

// How a row's depth was scaled before scoring: "median" (per-image median scaling to the GT),
// "mvs_alignment" (the DepthNet's depth scaled by median(D_mvs / D_mono) before the filter) or
// "metric" (as predicted, metric poses).
const char* scaling_name(bool median_scaling, bool aligned);

struct FusedEvalResult {
  EvaluationResult fused;         // refined depth 1/mu
  DepthErrors mono;               // the DepthNet alone (same checkpoint, same frames)
  DepthErrors mvs;                // the MVSNet alone: reference t with the first view set
  // On the refined pixels only (at least one inlier observation): where the fusion acts.
  DepthErrors fused_refined, mono_refined, mvs_refined;
  GroupErrors groups;             // fused, per label group (synthetic data)
  GroupErrors mono_groups;
  SparsificationCurves before;    // DepthNet depth ranked by its relative uncertainty sigma0/mu0
  SparsificationCurves after;     // refined depth ranked by sigma/mu
  // What the filter was given, over its inlier observations (all view sets) where GT exists:
  // medians, in inverse depth (1/m), of the prior's std sigma0, the observation's std tau, the
  // innovation |x - mu0|, and the true errors |mu0 - 1/gt| and |x - 1/gt|; and the fraction of
  // observations outside the uniform outlier range [z_min, z_max]. A calibrated filter has
  // sigma0 ~ prior_error and tau ~ observation_error (up to the Gaussian median factor 0.67).
  // The RMS of the true errors is the maximum-likelihood Gaussian std: far above the median, the
  // errors have a heavy tail, which fusion.filter.min_sigma should cover.
  struct FilterInputs {
    double prior_sigma = 0, tau = 0, innovation = 0, prior_error = 0, observation_error = 0;
    double prior_error_rms = 0, observation_error_rms = 0;
    double outside_outlier_range = 0;
  } filter_inputs;
  double inliers_per_frame = 0;   // observations given to the filter per frame, summed over the view sets
  double gated_per_frame = 0;     // consistent observations per frame the ratio gate rejected
  double refined_fraction = 0;    // fraction of pixels with at least one inlier observation
  double mean_scale = 1;          // mean scale-alignment factor over the aligned frames (1 without)
  bool aligned = false;
  bool median_scaling = false;        // of the fused rows
  bool mono_median_scaling = false;   // of the DepthNet-alone rows (mono, mono_refined, mono_groups, before)
  // Frames whose up-to-scale (PoseNet) depth had no observation to align it to: their fused depth
  // is median-scaled instead.
  int64_t unaligned_frames = 0;
  const char* fused_scaling() const { return scaling_name(median_scaling, aligned); }
  const char* mono_scaling() const { return scaling_name(mono_median_scaling, false); }
  double seconds_mvs = 0, seconds_fusion = 0, seconds_mono = 0;  // per frame
};

FusedEvalResult evaluate_fused(const FusedEvalOptions& options);

// JSON of a fused evaluation: errors_json of the fused depth plus "scaling" (scaling_name; also in
// every row below), "unaligned_frames", "inliers_per_frame", "gated_per_frame",
// "refined_fraction", "on_refined": {"fused","mono","mvs"}, "filter_inputs": {"prior_sigma",
// "tau","innovation","prior_error","observation_error" (medians),"prior_error_rms","observation_error_rms","outside_outlier_range"}, "scale_aligned", "mean_scale", "mono", "mvs", "groups", "mono_groups",
// "ause_before", "ause_after", "sparsification": {"before":..,"after":..}, "seconds_per_frame".
io::Json fused_json(const FusedEvalResult& result);

struct FusedInferOptions {
  FusedEvalOptions eval;          // data.root/test_sequences name the sequence(s)
  bool ply = false;               // write out_dir/fused_points.ply (world frame, coloured)
  double voxel_size = 0.05;       // metres: one averaged point per occupied voxel
  int ply_stride = 1;             // every n-th frame into the cloud
};

// infer_stream (stream_infer.h) over every sequence of eval.data.test_sequences (with poses) into
// out_dir/SS/ (NNNNNN.png 16-bit depth, NNNNNN_std.png, previews, frames.csv), and with ply the
// consistency-filtered refined points of all sequences as one voxel-averaged point cloud.
// Returns the number of frames written (every frame_stride-th, edge frames included).
int64_t infer_fused(const std::string& out_dir, const FusedInferOptions& options);

}  // namespace fd::eval
