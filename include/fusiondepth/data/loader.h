// Multi-threaded batch loader: worker threads assemble whole batches ahead of the consumer, which
// receives them in a deterministic order. Each epoch uses a permutation seeded by (seed, epoch);
// with world_size > 1 each rank takes its own shard of it (the same number of batches per rank).
#pragma once

#include <condition_variable>
#include <cstdint>
#include <deque>
#include <exception>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <thread>
#include <vector>

#include "fusiondepth/data/dataset.h"

namespace fd::data {

struct LoaderOptions {
  // Samples per batch.
  int batch_size = 4;
  // Shuffle with the seeded permutation (otherwise dataset order).
  bool shuffle = true;
  // Drop the last incomplete batch.
  bool drop_last = true;
  // Seed of the per-epoch permutations.
  uint64_t seed = 0;
  // Worker threads; 0 loads on the calling thread.
  int num_workers = 2;
  // Batches prepared ahead of the consumer (per loader).
  int prefetch = 4;
  // Distributed sharding: this process's rank and the number of processes.
  int rank = 0;
  int world_size = 1;
  // Page-lock each batch's tensors as it is assembled (in the worker threads), so that copying it
  // to a CUDA device (Batch::to, non_blocking) is asynchronous. Ignored where LibTorch sees no
  // CUDA device (nothing to stage for). The trainers set it when they train on CUDA.
  bool pin_memory = false;

  void Check() const;
};

// The dataset indices rank `rank` visits in `epoch`, in order: a permutation seeded by
// (seed, epoch) (or 0..n-1 without shuffle), cut to a multiple of world_size, then every
// world_size-th index starting at rank.
std::vector<size_t> epoch_indices(size_t dataset_size, const LoaderOptions& options, int64_t epoch);

class DataLoader {
 public:
  // The dataset must outlive the loader.
  DataLoader(const Dataset& dataset, LoaderOptions options);
  ~DataLoader();
  DataLoader(const DataLoader&) = delete;
  DataLoader& operator=(const DataLoader&) = delete;

  // Starts (or restarts) an epoch; `skip_batches` skips that many batches (exact resume).
  void start_epoch(int64_t epoch, int64_t skip_batches = 0);
  // The next batch of the epoch, or nullopt at its end. An exception thrown while loading a
  // sample is rethrown here.
  std::optional<Batch> next();
  // Batches per epoch for this rank.
  int64_t batches_per_epoch() const;

 private:
  void stop_workers();
  void worker_loop();
  Batch load_batch(int64_t batch) const;

  const Dataset& dataset_;
  LoaderOptions options_;
  std::vector<size_t> indices_;
  int64_t num_batches_ = 0;
  int64_t next_to_load_ = 0;
  int64_t next_to_return_ = 0;

  std::mutex mutex_;
  std::condition_variable cv_;
  bool stopping_ = false;
  struct Slot {
    std::optional<Batch> batch;
    std::exception_ptr error;
  };
  std::map<int64_t, Slot> ready_;
  std::vector<std::thread> workers_;
};

}  // namespace fd::data
