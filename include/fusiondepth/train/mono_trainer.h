// Stage 1, monocular: DepthNet (+ PoseNet) trained with L_mono (Monodepth2).
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

#include "fusiondepth/data/augment.h"
#include "fusiondepth/data/options.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/options.h"
#include "fusiondepth/train/loop.h"
#include "fusiondepth/train/options.h"

namespace fd::nets {
class PoseNetImpl;
}

namespace fd::train {

struct MonoTrainerOptions {
  data::DatasetOptions data;
  data::AugmentOptions augment;
  nets::DepthNetOptions depth;
  nets::PoseNetOptions pose_net;
  nets::PoseOptions pose;  // source: posenet | gt
  losses::MonoLossOptions loss;
  TrainOptions train;
  // Written to out_dir/config.yaml (the resolved config) when not empty.
  std::string config_yaml;

  void Check() const;
};

// Trains, writing out_dir/{config.yaml, log.csv, ckpt_STEP.pt, last.pt}. With train.resume and
// an existing last.pt it continues exactly where that checkpoint stopped (weights, optimiser,
// step, data order, RNG states).
TrainResult train_mono(const MonoTrainerOptions& options);

// L_mono's inputs for an augmented batch: the original target and `source_ids` frames, the
// DepthNet's disparities, and src_from_tgt from the dataset (pose_source "gt") or from the PoseNet
// on the jittered network inputs (pose must then be non-null).
losses::MonoLossInputs mono_loss_inputs(const data::AugmentedBatch& batch, const std::vector<int>& source_ids,
                                        std::vector<torch::Tensor> disp, const std::string& pose_source,
                                        nets::PoseNetImpl* pose);

// A DepthNet with the weights of the "depth" module of a train_mono / train_fusion checkpoint
// (no ImageNet file is read), on `device`, in eval mode.
nets::DepthNet load_depth_net(const nets::DepthNetOptions& options, const std::string& checkpoint,
                              const torch::Device& device);

}  // namespace fd::train
