// Stage 1, multi-view: the Cascade MVSNet trained self-supervised with the photometric NLL (paper
// eq. 6) on posed sequences, or supervised (smooth-L1 against GT) on the DTU layout ("p.d.").
#pragma once

#include <string>
#include <vector>

#include "fusiondepth/data/options.h"
#include "fusiondepth/losses/mvs_loss.h"
#include "fusiondepth/nets/options.h"
#include "fusiondepth/train/loop.h"
#include "fusiondepth/train/options.h"

namespace fd::train {

struct MvsTrainerOptions {
  data::DatasetOptions data;        // data.format: kitti (posed sequences) | dtu
  nets::CascadeMvsOptions mvs;
  losses::MvsLossOptions loss;
  TrainOptions train;
  std::string config_yaml;          // written to out_dir/config.yaml when not empty

  void Check() const;
};

TrainResult train_mvs(const MvsTrainerOptions& options);

}  // namespace fd::train
