// A tiny synthetic dataset and train_mono options for the training tests (train_test.cpp,
// device/device_test.cpp).
#pragma once

#include <string>

#include "fusiondepth/train/mono_trainer.h"
#include "test_utils.h"

namespace fd::testing {

// Sequences 00 and 09, 8 frames each, 64x192, scene seed 2, in `dir`.
inline std::string tiny_dataset(const std::string& dir) { return tiny_driving_dataset(dir, 8, 2); }

// train_mono on tiny_dataset's 00 (test 09), GT poses, batch 2, on the CPU, a checkpoint every
// 2 steps into `out`.
inline train::MonoTrainerOptions tiny_options(const std::string& root, const std::string& out) {
  train::MonoTrainerOptions o;
  o.data.root = root;
  o.data.height = 64;
  o.data.width = 192;
  o.data.train_sequences = {"00"};
  o.data.test_sequences = {"09"};
  o.data.num_workers = 1;
  o.depth.init_depth = 10;
  o.pose.source = "gt";
  o.train.out_dir = out;
  o.train.batch_size = 2;
  o.train.lr = 1e-4;
  o.train.threads = 2;
  o.train.device = "cpu";
  o.train.checkpoint_every = 2;
  return o;
}

}  // namespace fd::testing
