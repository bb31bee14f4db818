// Options of the fusion stage (the `fusion` config section): the multi-view consistency check,
// the Bayesian depth filter and the schedule of source-view sets.
#pragma once

#include <string>
#include <vector>

namespace fd::fusion {

struct ConsistencyOptions {
  // e1: a pixel of the target agrees with source view s when the round trip t -> s -> t lands
  // within this many pixels of where it started (paper: 1).
  double max_reprojection_error = 1.0;
  // e2: ... and the depth of source s reprojected into t differs from the target's by less than
  // this fraction of the target's depth (paper: 0.001; CasMVSNet's filter: 0.01).
  double max_relative_depth_error = 0.001;
  // An observation needs at least this many agreeing source views of its view set.
  int min_consistent_views = 1;
  // SVO's matching error (pixels) behind the observation's variance tau^2 (see consistency.h).
  double pixel_noise = 1.0;
  // Weight w of the spread between the view sets (not in the paper; 0 = off): each observation's
  // variance gains w (x_v - m)^2, m the median of the view sets' observations x_v at the pixel
  // (fusion::add_view_set_spread). An error one view set makes and the others do not becomes
  // that observation's variance, which the SVO term (a matching error of pixel_noise pixels)
  // cannot know.
  double spread_weight = 0.0;
  // Weight beta of the MVSNet's own uncertainty (not in the paper; 0 = off): each observation's
  // variance is multiplied by exp(beta (U - m)), U the log-variance f_u (eq. 5, learned by the
  // NLL of eq. 6) of the view set's run with t as the reference, m its median over the
  // observation's pixels of the image (fusion::scale_by_mvs_uncertainty). The median pixel keeps
  // its SVO variance, so pixel_noise stays the scale; where the MVSNet knows its photometric match
  // is poor (moving cars, occlusions, reflections) the observation weighs less. Needs the MVSNet's
  // uncertainty head (model.mvs.uncertainty).
  double uncertainty_weight = 0.0;

  void Check() const;
};

struct DepthFilterOptions {
  // Beta prior on the inlier ratio (SVO: a = b = 10).
  double a0 = 10.0;
  double b0 = 10.0;
  // Lower bound of the outlier range z_min (inverse depth, 1/m; paper eq. 10: 1e-6).
  double min_inv_depth = 1e-6;
  // Half-width of the uniform outlier range in prior standard deviations: z_max = mu0 + k sigma0,
  // z_min = max(mu0 - k sigma0, min_inv_depth) (paper eq. 10: k = 1).
  double outlier_range_sigmas = 1.0;
  // Smallest prior standard deviation (inverse depth, 1/m): keeps a collapsed head from freezing
  // the prior.
  double min_sigma = 1e-6;
  // Ratio gate on the innovation (not in the paper; 0 = off): an observation whose depth differs
  // from the (scale-aligned) prior depth by more than this factor, either way (x outside
  // [mu0 / k, k mu0]), is not given to the filter. The DepthNet's error is multiplicative, so the
  // gate is on the depth ratio; its job is the MVS depth that is consistent across views but far
  // off, as on independently moving cars (a car driving ahead of the camera triangulates too far,
  // an oncoming one too near), which the consistency check cannot reject and a wide outlier range
  // (outlier_range_sigmas) lets through.
  double max_depth_ratio = 0.0;
  // Weight c of the disagreement term in the reported uncertainty (not in the paper; 0 = the
  // filter's posterior std): sigma_reported^2 = sigma^2 + c (mu - mu0)^2, mu0 the prior's inverse
  // depth. The Gaussian posterior is narrow wherever consistent observations agree with each
  // other, also where they disagree with the prior by far more than either's stated std (the
  // model then fails: one of the two is wrong). c = 0.25 is the variance the spread of the means
  // adds to an even mixture of the prior and the posterior. Changes the reported sigma only,
  // never the depth.
  double disagreement_weight = 0.0;
  // Which variance the reported uncertainty starts from (before the disagreement term): "filter"
  // (the paper: the filter's posterior sigma^2) or "gaussian" (not in the paper): the Gaussian
  // posterior of the DepthNet's own sigma0, before min_sigma floors it, and the tau^2 of every
  // observation the filter took, 1 / (1 / sigma0^2 + sum 1 / tau^2). The floor keeps a
  // confident-but-wrong DepthNet from vetoing the MVSNet, but where it binds it replaces the
  // DepthNet's ranking of its own pixels by depth alone; "gaussian" keeps that ranking for the
  // pixels no observation reached. Changes the reported sigma only, never the depth.
  std::string reported_sigma = "filter";
  // Photometric arbitration (not in the paper; false = off): where the prior and an observation
  // disagree, the depth that explains the neighbouring frames better is the likelier one. Per
  // pixel, Monodepth2's reprojection error (0.85 SSIM + 0.15 L1, the minimum over the window's
  // frames other than t) of the prior depth and of the observation's depth; an observation whose
  // error exceeds the prior's by more than photometric_margin is not given to the filter. Its job
  // is the MVSNet that is wrong on static surfaces (one trained on another domain), which the
  // consistency check passes when it is wrong consistently. Needs the frames (fuse's `views`).
  bool photometric_gate = false;
  double photometric_margin = 0.0;

  void Check() const;
};

struct FusionOptions {
  // Source-view sets as frame offsets from the target, one filter update each, in this order
  // (paper: {t-1,t+1}, {t-2,t+1}, {t-1,t+2}, {t-2,t+2}). data.frame_ids must contain them all.
  std::vector<std::vector<int>> view_sets = {{-1, 1}, {-2, 1}, {-1, 2}, {-2, 2}};
  ConsistencyOptions consistency;
  DepthFilterOptions filter;
  // Align the monocular depth to the inlier MVS depths by the per-image median ratio before the
  // filter starts: "auto" (when the depth is up to scale: model.pose.source = posenet), "true",
  // "false".
  std::string align_scale = "auto";
  // Most MVSNet runs per forward (one run = one reference view with its sources for one frame).
  int mvs_batch = 12;
  // train_fusion: weight of the NLL term (paper eq. 11: 1).
  double nll_weight = 1.0;
  // train_fusion: disagreement mask of the NLL (not in the paper; 0 = off, else > 1): a refined
  // pixel whose fused depth differs from the filter's prior depth by more than this factor, either
  // way, is left out of the NLL (L_mono still trains it). ManyDepth's consistency mask between
  // the monocular and the multi-view depth: where the two disagree by far, the multi-view depth is
  // the likelier one to be wrong (moving objects the consistency check and the gates let
  // through), and stage 2 should not learn it.
  double nll_max_depth_ratio = 0.0;
  // train_fusion: where the filter's prior (mu0, sigma0) comes from. "pretrained": the stage-1
  // DepthNet, frozen, so the fused target D^r of a frame stays fixed while the network learns;
  // "online": the network being trained (its own depth and uncertainty). With "online" the
  // target follows the prediction, the NLL drives sigma towards 0 and the depth degrades
  // (measured on the synthetic demo: Abs Rel 0.433 -> 0.817 in 300 steps).
  std::string training_prior = "pretrained";
  // train_fusion: the pretrained DepthNet (train_mono's last.pt) and the frozen MVSNet
  // (train_mvs's last.pt).
  std::string depth_checkpoint;
  std::string mvs_checkpoint;
  // train_fusion: keep the MVS observations of the training frames in out_dir/observations
  // (the MVSNet is frozen and sees un-augmented images, so they never change; a resumed run
  // reuses them).
  bool cache_observations = true;

  void Check() const;
  // The model heads these options need, for the programs that run the fusion (the DepthNet's
  // uncertainty head always; the MVSNet's with consistency.uncertainty_weight > 0).
  void CheckHeads(bool depth_uncertainty, bool mvs_uncertainty) const;
  // Every frame offset the view sets use (sorted, without 0).
  std::vector<int> offsets() const;
};

}  // namespace fd::fusion
