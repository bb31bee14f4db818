#include "fusiondepth/train/checkpoint.h"

#include <torch/torch.h>

#include <ATen/CPUGeneratorImpl.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/text.h"

namespace fd::train {

namespace {

test_hooks::CheckpointWriteHook checkpoint_write_hook = nullptr;

}  // namespace

void test_hooks::set_checkpoint_write_hook(CheckpointWriteHook hook) { checkpoint_write_hook = hook; }

void save_checkpoint(const std::string& path, const NamedModules& modules,
                     torch::optim::Optimizer* optimizer, const TrainState& state) {
  torch::serialize::OutputArchive archive;
  for (const auto& [name, module] : modules) {
    torch::serialize::OutputArchive sub;
    module->save(sub);
    archive.write("module." + name, sub);
  }
  if (optimizer != nullptr) {
    torch::serialize::OutputArchive sub;
    optimizer->save(sub);
    archive.write("optimizer", sub);
  }
  archive.write("state.step", torch::tensor(state.step, torch::kInt64));
  archive.write("state.skipped_steps", torch::tensor(state.skipped_steps, torch::kInt64));
  archive.write("state.augment_rng", torch::tensor(static_cast<int64_t>(state.augment_rng), torch::kInt64));
  archive.write("state.last_loss", torch::tensor(state.last_loss, torch::kFloat64));
  if (!state.augment_rng_ranks.empty()) {
    std::vector<int64_t> ranks(state.augment_rng_ranks.begin(), state.augment_rng_ranks.end());
    archive.write("state.augment_rng_ranks", torch::tensor(ranks, torch::kInt64));
  }
  archive.write("state.last_val", torch::tensor(state.last_val, torch::kFloat64));
  archive.write("state.cpu_rng", at::detail::getDefaultCPUGenerator().get_state());
  std::ostringstream buffer;
  archive.save_to(buffer);
  const std::string bytes = buffer.str();
  if (checkpoint_write_hook != nullptr) checkpoint_write_hook(path, bytes);
  io::write_file_atomic(path, bytes);
}

TrainState load_checkpoint(const std::string& path, const NamedModules& modules,
                           torch::optim::Optimizer* optimizer) {
  FD_CHECK_FILE(std::filesystem::exists(path), "checkpoint not found: ", path);
  // Tensors load onto the modules' device, not the one they were saved from: rank 0 saved on its
  // GPU, and LibTorch's try_read would otherwise move an existing parameter (set_data) to that
  // device; a CUDA checkpoint on a machine without CUDA could not be read at all.
  torch::Device device(torch::kCPU);
  for (const auto& [name, module] : modules) {
    const auto parameters = module->parameters();
    if (!parameters.empty()) {
      device = parameters.front().device();
      break;
    }
  }
  torch::serialize::InputArchive archive;
  try {
    archive.load_from(path, device);
  } catch (const std::exception&) {
    FD_CHECK_FILE(false, "cannot read checkpoint ", path, " (corrupt or not a fusiondepth checkpoint)");
  }
  for (const auto& [name, module] : modules) {
    torch::serialize::InputArchive sub;
    FD_CHECK_FILE(archive.try_read("module." + name, sub), "checkpoint ", path, " has no '", name,
                  "' network (a checkpoint of another stage?)");
    try {
      module->load(sub);
    } catch (const std::exception& e) {
      FD_CHECK_FILE(false, "checkpoint ", path, " does not match the '", name,
                    "' network (another architecture or options?): ", core::first_line(e.what()));
    }
  }
  TrainState state;
  auto read_scalar = [&](const char* key) {
    torch::Tensor t;
    FD_CHECK_FILE(archive.try_read(key, t), "checkpoint ", path, " lacks '", key, "'");
    return t;
  };
  state.step = read_scalar("state.step").item<int64_t>();
  state.skipped_steps = read_scalar("state.skipped_steps").item<int64_t>();
  state.augment_rng = static_cast<uint64_t>(read_scalar("state.augment_rng").item<int64_t>());
  state.last_loss = read_scalar("state.last_loss").item<double>();
  torch::Tensor ranks;  // distributed runs only
  if (archive.try_read("state.augment_rng_ranks", ranks)) {
    for (int64_t i = 0; i < ranks.numel(); ++i) state.augment_rng_ranks.push_back(static_cast<uint64_t>(ranks[i].item<int64_t>()));
  }
  torch::Tensor last_val;  // absent in checkpoints written before it was added
  state.last_val = archive.try_read("state.last_val", last_val) ? last_val.item<double>()
                                                                  : std::numeric_limits<double>::quiet_NaN();
  if (optimizer != nullptr) {
    torch::serialize::InputArchive sub;
    FD_CHECK_FILE(archive.try_read("optimizer", sub), "checkpoint ", path, " has no optimiser state");
    optimizer->load(sub);
    at::Generator generator = at::detail::getDefaultCPUGenerator();
    generator.set_state(read_scalar("state.cpu_rng").cpu());
  }
  return state;
}

}  // namespace fd::train
