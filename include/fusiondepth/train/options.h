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
  // A run that does not resume refuses an out_dir holding checkpoints of an earlier run (last.pt,
  // ckpt_N.pt) unless this is set; then it deletes them and starts afresh. Not a config key: the
  // command line's --overwrite (a config copied from a run folder must not carry it).
  bool overwrite = false;
  // The learning rate is multiplied by lr_decay_factor after this fraction of the steps
  // (the paper: 15 of 20 epochs = 0.75).
  double lr_decay_at = 0.75;
  double lr_decay_factor = 0.1;
  // Write a checkpoint every N steps (0 = only at the end); keep the newest keep_checkpoints.
  int64_t checkpoint_every = 500;
  int keep_checkpoints = 2;
  // Validation loss every N steps (0 = never), over val_batches batches, on the frames
  // data.val_stride holds out of the training sequences (never the test sequences).
  int64_t val_every = 0;
  int val_batches = 4;
  // Stop after this many consecutive steps with a non-finite loss or gradient.
  int max_bad_steps = 10;
  // "none" or "bf16": the networks' forward passes under autocast to bfloat16 (CPU and CUDA);
  // geometry, losses and the optimiser stay float32. train_mono and train_mvs; train_fusion
  // refuses it.
  std::string autocast = "none";

  void Check() const;
};

// Whether `device` is a train.device value: auto, cpu, cuda or cuda:N.
bool is_device_spec(const std::string& device);

}  // namespace fd::train
