// Options shared by every training subcommand (the `train` config section).
#pragma once

#include <cstdint>
#include <string>

namespace fd::train {

struct TrainOptions {
  // Folder for config.yaml, log.csv and checkpoints.
  std::string out_dir = "runs/train";
  // Samples per step (per process in distributed runs).
  int batch_size = 4;
  // Number of epochs; used when num_steps == 0.
  int epochs = 1;
  // Step budget; 0 = train for `epochs`.
  int64_t num_steps = 0;
  // Initial learning rate.
  double lr = 1e-4;
  // Seed for initialisation, shuffling and augmentation.
  uint64_t seed = 0;
  // Intra-op threads; 0 = all hardware threads.
  int threads = 0;
  // "auto" (CUDA when available), "cpu", "cuda" or "cuda:N".
  std::string device = "auto";
  // Resume from out_dir/last.pt when it exists.
  bool resume = false;

  void Check() const;
};

}  // namespace fd::train
