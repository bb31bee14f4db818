// Data-parallel training on PyTorch's own c10d engine: a TCPStore rendezvous and
// ProcessGroupGloo (CPU tensors; NCCL is the CUDA counterpart, not built here). One process per
// rank, each with the full model: parameters and buffers are broadcast from rank 0, gradients
// are all-reduced and averaged in buckets after backward, and every rank reads its own shard of
// each epoch's permutation (data::LoaderOptions::rank/world_size). The c10d headers stay in the
// implementation.
#pragma once

#include <torch/types.h>

#include <chrono>
#include <cstddef>
#include <memory>
#include <string>
#include <vector>

namespace fd::train {

struct DistributedOptions {
  int rank = 0;
  int world_size = 1;     // 1: a single process, no communication
  int local_rank = 0;     // rank on this machine (the CUDA device index in CUDA builds)
  std::string master_addr = "127.0.0.1";
  int master_port = 29500;
  // A collective that waits longer than this fails (a dead or hung rank) instead of hanging.
  std::chrono::seconds timeout{300};
  // Gradients are flattened into buckets of about this size for one all-reduce each.
  size_t bucket_bytes = size_t{25} << 20;
};

// The launch variables: RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT (torchrun,
// schedulers), or OMPI_COMM_WORLD_RANK / _SIZE / _LOCAL_RANK (mpirun; MASTER_ADDR and
// MASTER_PORT still name the rendezvous, default 127.0.0.1:29500), and FUSIONDEPTH_DIST_TIMEOUT
// (seconds). Without them: a single process. Malformed values throw naming the variable.
DistributedOptions distributed_options_from_environment();

class Distributed {
 public:
  // world_size == 1 makes every call below a no-op. Otherwise connects to the rendezvous
  // (rank 0 hosts the TCPStore) and builds the Gloo process group; throws on timeout.
  explicit Distributed(const DistributedOptions& options);
  ~Distributed();
  Distributed(const Distributed&) = delete;
  Distributed& operator=(const Distributed&) = delete;

  int rank() const { return options_.rank; }
  int world_size() const { return options_.world_size; }
  bool enabled() const { return options_.world_size > 1; }
  bool is_main() const { return options_.rank == 0; }

  // Overwrites the tensors (in place) with rank `root`'s values.
  void broadcast(const std::vector<torch::Tensor>& tensors, int root = 0);
  // Replaces each parameter's gradient by the mean over ranks (an undefined gradient counts as
  // zeros and is defined afterwards), one all-reduce per bucket of options.bucket_bytes.
  void average_gradients(const std::vector<torch::Tensor>& parameters);
  // Element-wise sum over ranks of a small tensor (returned; the input is not modified).
  torch::Tensor all_reduce_sum(const torch::Tensor& tensor);
  void barrier();

 private:
  DistributedOptions options_;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace fd::train
