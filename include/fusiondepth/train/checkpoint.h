// Training checkpoints: modules, optimiser, counters and RNG states in one LibTorch archive,
// written atomically (temporary file, fsync, rename), so a killed run never leaves a torn file.
#pragma once

#include <torch/nn/module.h>
#include <torch/optim/optimizer.h>

#include <cstdint>
#include <limits>
#include <string>
#include <utility>
#include <vector>

namespace fd::train {

struct TrainState {
  int64_t step = 0;            // optimiser steps done
  int64_t skipped_steps = 0;   // steps skipped for a non-finite loss
  uint64_t augment_rng = 0;    // state of the augmentation RNG
  std::vector<uint64_t> augment_rng_ranks;  // every rank's, in distributed runs (else empty)
  double last_loss = 0.0;
  double last_val = std::numeric_limits<double>::quiet_NaN();  // last validation loss
};

using NamedModules = std::vector<std::pair<std::string, torch::nn::Module*>>;

// Writes modules (parameters and buffers), the optimiser state (may be null), the counters and
// LibTorch's default CPU generator state.
void save_checkpoint(const std::string& path, const NamedModules& modules,
                     torch::optim::Optimizer* optimizer, const TrainState& state);

namespace test_hooks {
// Called by save_checkpoint with the checkpoint's path and the archive's bytes just before the
// atomic write. Tests set it to inject faults (tests/support/fault_injection.cpp: a kill in the
// middle of the write); nullptr, the default, is none.
using CheckpointWriteHook = void (*)(const std::string& path, const std::string& bytes);
void set_checkpoint_write_hook(CheckpointWriteHook hook);
}  // namespace test_hooks

// Restores what save_checkpoint wrote. Missing modules or shape mismatches (a checkpoint of
// another architecture) throw FileError naming the path. With optimizer == nullptr only the
// weights are read (evaluation). Returns the counters.
TrainState load_checkpoint(const std::string& path, const NamedModules& modules,
                           torch::optim::Optimizer* optimizer);

}  // namespace fd::train
