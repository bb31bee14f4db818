#include "fusiondepth/data/loader.h"

#include <torch/torch.h>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/rng.h"

namespace fd::data {

void LoaderOptions::Check() const {
  FD_CHECK_ARG(batch_size >= 1, "loader batch_size must be >= 1, got ", batch_size);
  FD_CHECK_ARG(num_workers >= 0, "loader num_workers must be >= 0, got ", num_workers);
  FD_CHECK_ARG(prefetch >= 1, "loader prefetch must be >= 1, got ", prefetch);
  FD_CHECK_ARG(world_size >= 1 && rank >= 0 && rank < world_size, "rank ", rank,
               " must be in [0, world_size=", world_size, ")");
}

std::vector<size_t> epoch_indices(size_t dataset_size, const LoaderOptions& options, int64_t epoch) {
  std::vector<size_t> perm(dataset_size);
  for (size_t i = 0; i < dataset_size; ++i) perm[i] = i;
  if (options.shuffle) {
    core::Rng rng(options.seed * 0x2545f4914f6cdd1dULL + static_cast<uint64_t>(epoch) + 1);
    for (size_t i = dataset_size; i > 1; --i) {
      // Unbiased enough for dataset sizes far below 2^64 (modulo bias < 2^-40).
      const size_t j = static_cast<size_t>(rng.next_u64() % i);
      std::swap(perm[i - 1], perm[j]);
    }
  }
  const size_t ws = static_cast<size_t>(options.world_size);
  const size_t usable = dataset_size / ws * ws;
  std::vector<size_t> mine;
  for (size_t i = static_cast<size_t>(options.rank); i < usable; i += ws) mine.push_back(perm[i]);
  return mine;
}

DataLoader::DataLoader(const Dataset& dataset, LoaderOptions options)
    : dataset_(dataset), options_(options) {
  options_.Check();
  FD_CHECK_ARG(dataset_.size() > 0, "the dataset is empty");
}

DataLoader::~DataLoader() { stop_workers(); }

int64_t DataLoader::batches_per_epoch() const {
  const auto per_rank = static_cast<int64_t>(dataset_.size()) / options_.world_size;
  const int64_t b = options_.batch_size;
  return options_.drop_last ? per_rank / b : (per_rank + b - 1) / b;
}

void DataLoader::stop_workers() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stopping_ = true;
  }
  cv_.notify_all();
  for (auto& t : workers_) t.join();
  workers_.clear();
  std::lock_guard<std::mutex> lock(mutex_);
  stopping_ = false;
  ready_.clear();
}

void DataLoader::start_epoch(int64_t epoch, int64_t skip_batches) {
  stop_workers();
  indices_ = epoch_indices(dataset_.size(), options_, epoch);
  num_batches_ = batches_per_epoch();
  FD_CHECK_ARG(num_batches_ > 0, "the dataset (", dataset_.size(), " samples for ",
               options_.world_size, " process(es)) is smaller than one batch of ", options_.batch_size);
  next_to_load_ = std::min(std::max<int64_t>(skip_batches, 0), num_batches_);
  next_to_return_ = next_to_load_;
  for (int i = 0; i < options_.num_workers; ++i) workers_.emplace_back([this] { worker_loop(); });
}

Batch DataLoader::load_batch(int64_t batch) const {
  const size_t begin = static_cast<size_t>(batch * options_.batch_size);
  const size_t end = std::min(indices_.size(), begin + static_cast<size_t>(options_.batch_size));
  std::vector<Sample> samples;
  samples.reserve(end - begin);
  for (size_t i = begin; i < end; ++i) samples.push_back(dataset_.get(indices_[i]));
  Batch out = collate(samples);
  if (options_.pin_memory && torch::cuda::is_available()) out = out.pinned();
  return out;
}

void DataLoader::worker_loop() {
  while (true) {
    int64_t batch = -1;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      cv_.wait(lock, [&] {
        return stopping_ || (next_to_load_ < num_batches_ &&
                             next_to_load_ < next_to_return_ + options_.prefetch);
      });
      if (stopping_) return;
      batch = next_to_load_++;
    }
    Slot slot;
    try {
      slot.batch = load_batch(batch);
    } catch (...) {
      slot.error = std::current_exception();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      ready_[batch] = std::move(slot);
    }
    cv_.notify_all();
  }
}

std::optional<Batch> DataLoader::next() {
  if (next_to_return_ >= num_batches_) return std::nullopt;
  if (options_.num_workers == 0) return load_batch(next_to_return_++);
  std::unique_lock<std::mutex> lock(mutex_);
  const int64_t want = next_to_return_;
  cv_.wait(lock, [&] { return ready_.count(want) > 0; });
  Slot slot = std::move(ready_[want]);
  ready_.erase(want);
  ++next_to_return_;
  lock.unlock();
  cv_.notify_all();
  if (slot.error) std::rethrow_exception(slot.error);
  return std::move(slot.batch);
}

}  // namespace fd::data
