// The training loop every stage shares: seeded data order, LR schedule, atomic checkpoints with
// exact resume, log.csv, progress line, validation loss, and the non-finite-step guard. A stage
// supplies its networks and a step function that turns a batch into a loss.
#pragma once

#include <torch/types.h>

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "fusiondepth/data/augment.h"
#include "fusiondepth/data/dataset.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/data/options.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/options.h"

namespace fd::train {

struct StepOutput {
  torch::Tensor loss;                 // scalar to minimise
  std::vector<double> metrics;        // one value per TrainLoop::metric_names, for log.csv
};

struct TrainLoop {
  std::string name = "train";         // progress label, e.g. "train_mono"
  TrainOptions options;
  int num_workers = 2;                // loader threads
  const data::Dataset* train_data = nullptr;
  const data::Dataset* val_data = nullptr;   // validation loss when options.val_every > 0
  NamedModules modules;               // checkpointed networks, in train() mode while training
  std::vector<torch::Tensor> parameters;     // optimised with Adam(0.9, 0.999)
  data::Rng* rng = nullptr;           // augmentation RNG (checkpointed), may be null
  torch::Device device = torch::kCPU;
  std::vector<std::string> metric_names;
  // step(batch on device, training): the loss of one batch (no backward inside).
  std::function<StepOutput(const data::Batch&, bool training)> step;
  std::string config_yaml;            // written to out_dir/config.yaml when not empty
};

struct TrainResult {
  int64_t steps = 0;           // optimiser steps done in total (including before a resume)
  int64_t skipped_steps = 0;   // non-finite steps skipped
  double final_loss = 0;       // loss of the last good step
  double images_per_s = 0;     // mean training throughput of this run (samples per second)
  double seconds = 0;          // wall time of this run
  std::string checkpoint;      // path of the final checkpoint (last.pt)
};

// Runs the loop to options.num_steps (or options.epochs epochs), resuming from out_dir/last.pt
// when options.resume is set and it exists.
TrainResult run_training(TrainLoop& loop);

// Drops the gradients of `parameters` (what zero_grad(set_to_none=True) does in Python) before a
// step: backward then writes each gradient instead of adding it to zeros, and no fill of the
// ~28M gradients runs. A parameter the loss does not reach keeps no gradient, which Adam skips
// (its weights stay as they were, as with a zero gradient).
void clear_gradients(const std::vector<torch::Tensor>& parameters);

// The device for train.device (or an evaluation's device key) with `cuda_devices` CUDA devices
// visible: "cpu"; "auto" -> CPU without CUDA, else as "cuda"; "cuda" -> cuda:(local_rank modulo
// cuda_devices), so that each process of a data-parallel launch on one machine takes its own GPU
// (LOCAL_RANK; with CUDA_VISIBLE_DEVICES narrowed to one GPU per process, cuda:0); "cuda:N" ->
// exactly that device, for every process. Throws naming the value when CUDA is asked for and
// there is none, or N is not a visible device.
torch::Device select_device(const std::string& device, int cuda_devices, int local_rank = 0);

// select_device() with this process's visible CUDA devices. Trainers pass the launch's
// LOCAL_RANK (distributed_options_from_environment()); evaluation and inference run as one
// process (local rank 0).
torch::Device resolve_device(const std::string& device, int local_rank = 0);

// train.val_every > 0 validates on the frames data.val_stride holds out of the training sequences
// or on data.val_sequences; throws naming the keys when there is neither (the test sequences never
// validate).
void check_validation_split(const data::DatasetOptions& data, const TrainOptions& train);

// The validation set of train.val_every (null when it is 0): data.val_sequences, or the frames
// data.val_stride holds out of data.train_sequences (each of data.cameras).
std::unique_ptr<data::KittiOdometry> make_validation_set(const data::DatasetOptions& data, const TrainOptions& train,
                                                         bool require_poses);

// resolve_device() with the launch's LOCAL_RANK (distributed_options_from_environment()): what
// every trainer trains on.
torch::Device resolve_training_device(const std::string& device);

// Enables autocast to bfloat16 on `device`'s type for its lifetime when `enabled` (restoring the
// previous state and clearing the cast cache afterwards); a no-op otherwise.
class AutocastGuard {
 public:
  AutocastGuard(bool enabled, const torch::Device& device);
  ~AutocastGuard();
  AutocastGuard(const AutocastGuard&) = delete;
  AutocastGuard& operator=(const AutocastGuard&) = delete;

 private:
  bool enabled_ = false;
  bool cuda_ = false;
  bool previous_ = false;
  c10::ScalarType previous_type_ = c10::ScalarType::Undefined;
};

// train.autocast for the trainer `name` on `device`: true for bf16. It also prints
// bf16_warning() to stderr when that is not empty, with native_bf16 from /proc/cpuinfo on a CPU
// (core::cpu_has_native_bf16()) or, on CUDA, whether cuDNN has bfloat16 convolutions there.
bool autocast_enabled(const std::string& name, const std::string& autocast, const torch::Device& device);

// The one-line warning (with its newline) for bf16 autocast on a device without native bfloat16:
// a CPU that /proc/cpuinfo says lacks avx512_bf16 / amx_bf16 (oneDNN's reference kernels ran the
// mono step ~30x slower than float32 there), or a GPU where LibTorch has no cuDNN bfloat16
// convolutions (compute capability below 8.0: slow fallback kernels); empty otherwise, also when
// `native_bf16` is unknown.
std::string bf16_warning(const std::string& name, const std::string& autocast, const torch::Device& device,
                         std::optional<bool> native_bf16);

}  // namespace fd::train
