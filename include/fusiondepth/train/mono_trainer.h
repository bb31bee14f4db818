// Stage 1, monocular: DepthNet (+ PoseNet) trained with L_mono (Monodepth2).
#pragma once

#include <cstdint>
#include <torch/types.h>

#include <string>

#include "fusiondepth/data/augment.h"
#include "fusiondepth/data/options.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/options.h"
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

struct TrainResult {
  int64_t steps = 0;           // optimiser steps done in total (including before a resume)
  int64_t skipped_steps = 0;   // non-finite steps skipped
  double final_loss = 0;       // loss of the last step
  double images_per_s = 0;     // mean training throughput of this run (target images)
  double seconds = 0;          // wall time of this run
  std::string checkpoint;      // path of the final checkpoint (last.pt)
};

// Trains, writing out_dir/{config.yaml, log.csv, ckpt_STEP.pt, last.pt}. With train.resume and
// an existing last.pt it continues exactly where that checkpoint stopped (weights, optimiser,
// step, data order, RNG states).
TrainResult train_mono(const MonoTrainerOptions& options);

// "auto" -> CUDA when available, else CPU; "cpu"; "cuda"; "cuda:N".
torch::Device resolve_device(const std::string& device);

}  // namespace fd::train
