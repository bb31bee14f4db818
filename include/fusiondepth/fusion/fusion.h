// The fusion schedule (paper Fig. 2, Alg. 1): for each source-view set S of the target t, the
// MVSNet runs with t as the reference (sources S) and with each s in S as the reference (sources
// {t} and the rest of S); the consistency check turns them into one observation of t, and the
// Bayesian filter, initialised from the DepthNet, takes the observations one view set at a time.
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <string>
#include <vector>

#include "fusiondepth/data/sample.h"
#include "fusiondepth/fusion/consistency.h"
#include "fusiondepth/fusion/depth_filter.h"
#include "fusiondepth/fusion/options.h"

namespace fd::nets {
class CascadeMvsNetImpl;
}

namespace fd::fusion {

// One MVSNet run: reference frame offset and its source offsets (sorted: the cost volume's
// variance does not depend on their order).
struct MvsRun {
  int ref = 0;
  std::vector<int> sources;
  bool operator<(const MvsRun& o) const { return ref != o.ref ? ref < o.ref : sources < o.sources; }
  bool operator==(const MvsRun& o) const { return ref == o.ref && sources == o.sources; }
};

// A run with its sources sorted (the form schedule_runs and run_index use).
MvsRun make_run(int ref, std::vector<int> sources);

// The distinct runs the view sets need, each once (a run shared by several view sets is computed
// once). The paper's four sets of two views need 12 runs.
std::vector<MvsRun> schedule_runs(const std::vector<std::vector<int>>& view_sets);

// Index of `run` in `runs`; throws when absent.
size_t run_index(const std::vector<MvsRun>& runs, const MvsRun& run);

// Final-stage MVS depth [B,1,H,W] of every run for every sample of the batch (no gradient). The
// batch needs every offset of the runs among its frame_ids, and poses. Runs of all samples are
// stacked into forwards of at most max_batch. With log_vars, it receives each run's final-stage
// log-variance U [B,1,H,W] (eq. 5; undefined tensors when the MVSNet has no uncertainty heads).
std::vector<torch::Tensor> run_mvs(nets::CascadeMvsNetImpl& net, const data::Batch& batch,
                                   const std::vector<MvsRun>& runs, int max_batch,
                                   std::vector<torch::Tensor>* log_vars = nullptr);

// Adds the spread between the view sets to each observation's variance: at every pixel,
// tau_v^2 += weight (x_v - m)^2 with m the median of the valid x_v (the mean of the middle two for
// an even count). A pixel seen by one view set is unchanged; invalid observations are untouched.
void add_view_set_spread(std::vector<Observation>& observations, double weight);

// Multiplies each observation's variance by exp(weight (U - m)) where it is valid: U the
// log-variance [B,1,H,W] of the MVS run behind it (log_vars[v] for observations[v]), m the median
// of U over the observation's valid pixels of each image (the lower middle value for an even
// count). The exponent is clamped to +-30.
void scale_by_mvs_uncertainty(std::vector<Observation>& observations, const std::vector<torch::Tensor>& log_vars,
                              double weight);

// One observation per view set (in the order of options.view_sets) from the runs' depths, with
// the view sets' spread in their variance when options.consistency.spread_weight > 0, and scaled
// by the MVSNet's uncertainty when options.consistency.uncertainty_weight > 0 (which needs the
// runs' log-variances, run_log_vars in the order of runs).
std::vector<Observation> observe(const data::Batch& batch, const std::vector<MvsRun>& runs,
                                 const std::vector<torch::Tensor>& run_depths, const FusionOptions& options,
                                 const std::vector<torch::Tensor>& run_log_vars = {});

// run_mvs + observe.
std::vector<Observation> mvs_observations(nets::CascadeMvsNetImpl& net, const data::Batch& batch,
                                          const FusionOptions& options);

struct FusionResult {
  DepthFilterState state;
  torch::Tensor depth;        // [B,1,H,W] refined depth 1/mu (metres)
  torch::Tensor sigma;        // [B,1,H,W] refined inverse-depth standard deviation: sqrt(sigma2)
                              // (or the Gaussian one of options.reported_sigma), plus the
                              // disagreement term of options.disagreement_weight
  torch::Tensor prior_depth;  // [B,1,H,W] the (scale-aligned) monocular depth the filter started from
  torch::Tensor prior_sigma;  // [B,1,H,W] its inverse-depth standard deviation
  torch::Tensor num_updates;  // [B,1,H,W] int64: observations the filter took
  torch::Tensor refined;      // [B,1,H,W] bool: num_updates > 0
  torch::Tensor scale;        // [B] factor applied to the monocular depth (1 without alignment)
  torch::Tensor aligned;      // [B] bool: the scale came from observations (false: 1, none had any)
  std::vector<torch::Tensor> used;  // per view set: [B,1,H,W] bool, the observations the filter
                                    // was given (consistent and through the gates)
  std::vector<int64_t> inliers;  // per view set: observations given to the filter over the batch
  std::vector<int64_t> gated;    // per view set: consistent observations the ratio gate or the
                                 // photometric gate rejected
};

// Monodepth2's per-pixel reprojection error of the target (offset 0) for `depth` [B,1,H,W]
// (metres, > 0): photometric_error of each other frame of the batch warped into the target with
// the depth (border padding), the minimum over those frames; [B,1,H,W]. Needs poses.
torch::Tensor reprojection_error(const data::Batch& views, const torch::Tensor& depth, double alpha = 0.85);

// Filters the monocular depth [B,1,H,W] (metres) and its inverse-depth standard deviation with
// the observations in order. With align_scale the monocular depth (and its std) is first scaled
// per image by median(D_mvs / D_mono) over the pixels that have an observation (images without
// any keep scale 1). With options.max_depth_ratio = k > 0 an observation x is given to the filter
// only where mu0 / k <= x <= k mu0 (mu0 the aligned prior's inverse depth). With
// options.photometric_gate, only where reprojection_error(views, 1/x) <= reprojection_error(views,
// prior depth) + options.photometric_margin; views is then the batch the observations are of.
FusionResult fuse(const torch::Tensor& mono_depth, const torch::Tensor& mono_inv_std,
                  const std::vector<Observation>& observations, const DepthFilterOptions& options,
                  bool align_scale, const data::Batch* views = nullptr);

// The pixels stage 2's NLL learns the fused depth on ([B,1,H,W] bool): those the filter refined
// and, with max_depth_ratio = k > 0, whose fused depth lies within a factor k of the (aligned)
// prior depth either way: prior_depth / k <= depth <= k prior_depth (FusionOptions::
// nll_max_depth_ratio).
torch::Tensor nll_mask(const FusionResult& fused, double max_depth_ratio);

// Stacks observations into [B, 3*V, H, W] (x, tau2, valid per view set) for storage, and back.
torch::Tensor pack_observations(const std::vector<Observation>& observations);
std::vector<Observation> unpack_observations(const torch::Tensor& packed);

}  // namespace fd::fusion
