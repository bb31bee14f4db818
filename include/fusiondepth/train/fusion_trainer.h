// Stage 2 (paper Sec. "Loss Function", eq. 11): online fusion retraining. The DepthNet starts
// from its pretrained weights; the MVSNet is frozen. For every batch the fusion runs without
// gradients (MVS observations of the view sets -> consistency check -> Bayesian filter started
// from the frozen stage-1 DepthNet's depth and uncertainty, fusion.training_prior), and the
// DepthNet minimises
//   L_total = L_mono + w * mean_refined(|1/D^r - 1/D_t| / sigma_t + log sigma_t)
// where 1/D_t and sigma_t are its inverse depth and the standard deviation of its uncertainty
// head (every scale, upsampled to full resolution as L_mono), over the pixels the filter refined
// (at least one inlier observation) and, with fusion.nll_max_depth_ratio, whose fused depth stays
// within that factor of the prior's (fusion::nll_mask). This is where the uncertainty head learns.
#pragma once

#include <string>

#include "fusiondepth/data/augment.h"
#include "fusiondepth/data/options.h"
#include "fusiondepth/fusion/options.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/options.h"
#include "fusiondepth/train/loop.h"
#include "fusiondepth/train/options.h"

namespace fd::train {

struct FusionTrainerOptions {
  data::DatasetOptions data;   // frame_ids must hold 0, the L_mono sources and every view-set offset
  data::AugmentOptions augment;
  nets::DepthNetOptions depth;  // uncertainty must be on
  nets::PoseNetOptions pose_net;
  nets::PoseOptions pose;
  nets::CascadeMvsOptions mvs;
  losses::MonoLossOptions loss;
  fusion::FusionOptions fusion;  // view sets, check, filter, checkpoints of stage 1
  // L_mono's source frames (default: -1, +1, as in stage 1).
  std::vector<int> mono_frame_ids = {-1, 1};
  TrainOptions train;
  std::string config_yaml;

  void Check() const;
  // Scale alignment resolved from fusion.align_scale and the pose source.
  bool align_scale() const;
};

// Trains as train_mono does (log.csv gains nll, refined, inliers columns), writing
// out_dir/observations/SS_NNNNNN.pt when fusion.cache_observations is set.
TrainResult train_fusion(const FusionTrainerOptions& options);

}  // namespace fd::train
