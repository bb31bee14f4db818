// Stage 1, monocular: DepthNet (+ PoseNet) trained with L_mono (Monodepth2).
#pragma once

#include <string>

#include "fusiondepth/data/augment.h"
#include "fusiondepth/data/options.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/options.h"
#include "fusiondepth/train/loop.h"
#include "fusiondepth/train/options.h"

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

}  // namespace fd::train
