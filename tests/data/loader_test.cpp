#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <atomic>
#include <set>

#include "fusiondepth/data/loader.h"

namespace fd::data {
namespace {

// A dataset whose sample i is an image filled with i; optionally throws on one index.
class CountingDataset : public Dataset {
 public:
  explicit CountingDataset(size_t n, int64_t bad = -1) : n_(n), bad_(bad) {}
  size_t size() const override { return n_; }
  Sample get(size_t i) const override {
    if (static_cast<int64_t>(i) == bad_) throw std::runtime_error("broken sample " + std::to_string(i));
    Sample s;
    s.frame_ids = {0};
    s.images = {torch::full({1, 2, 2}, static_cast<float>(i))};
    s.K = torch::eye(4);
    s.sequence = "00";
    s.frame = static_cast<int>(i);
    return s;
  }

 private:
  size_t n_;
  int64_t bad_;
};

std::vector<int> drain(DataLoader& loader) {
  std::vector<int> frames;
  while (auto batch = loader.next()) {
    for (int f : batch->frames) frames.push_back(f);
    EXPECT_FLOAT_EQ(batch->images[0][0][0][0][0].item<float>(), static_cast<float>(batch->frames[0]));
  }
  return frames;
}

TEST(EpochIndices, SeededPermutationsAndDisjointShards) {
  LoaderOptions o;
  o.seed = 7;
  auto a = epoch_indices(100, o, 0), b = epoch_indices(100, o, 0), c = epoch_indices(100, o, 1);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  auto sorted = a;
  std::sort(sorted.begin(), sorted.end());
  for (size_t i = 0; i < 100; ++i) EXPECT_EQ(sorted[i], i);
  o.world_size = 3;
  std::set<size_t> seen;
  size_t total = 0;
  for (int r = 0; r < 3; ++r) {
    o.rank = r;
    auto shard = epoch_indices(100, o, 0);
    EXPECT_EQ(shard.size(), 33u);
    total += shard.size();
    seen.insert(shard.begin(), shard.end());
  }
  EXPECT_EQ(seen.size(), total);  // disjoint
  o.shuffle = false;
  o.world_size = 1;
  o.rank = 0;
  EXPECT_EQ(epoch_indices(4, o, 3), (std::vector<size_t>{0, 1, 2, 3}));
}

TEST(DataLoader, OrderIsDeterministicWhateverTheWorkerCount) {
  CountingDataset dataset(23);
  std::vector<std::vector<int>> runs;
  for (int workers : {0, 1, 3}) {
    LoaderOptions o;
    o.batch_size = 4;
    o.seed = 3;
    o.num_workers = workers;
    DataLoader loader(dataset, o);
    EXPECT_EQ(loader.batches_per_epoch(), 5);
    loader.start_epoch(2);
    runs.push_back(drain(loader));
  }
  EXPECT_EQ(runs[0].size(), 20u);
  EXPECT_EQ(runs[0], runs[1]);
  EXPECT_EQ(runs[0], runs[2]);
}

// pin_memory stages each batch in page-locked memory where LibTorch has CUDA (the trainers set it
// for a CUDA device) and is ignored without: the same batches either way.
TEST(DataLoader, PinsBatchesOnlyWhereCudaIsAvailable) {
  CountingDataset dataset(9);
  std::vector<std::vector<int>> runs;
  for (bool pin : {false, true}) {
    LoaderOptions o;
    o.batch_size = 3;
    o.num_workers = 2;
    o.pin_memory = pin;
    DataLoader loader(dataset, o);
    loader.start_epoch(0);
    auto first = loader.next();
    ASSERT_TRUE(first.has_value());
    EXPECT_EQ(first->images[0].is_pinned(), pin && torch::cuda::is_available());
    EXPECT_EQ(first->K.is_pinned(), pin && torch::cuda::is_available());
    loader.start_epoch(0);
    runs.push_back(drain(loader));
  }
  EXPECT_EQ(runs[0].size(), 9u);
  EXPECT_EQ(runs[0], runs[1]);
}

TEST(DataLoader, SkipsBatchesForExactResumeAndKeepsLastWhenAsked) {
  CountingDataset dataset(10);
  LoaderOptions o;
  o.batch_size = 3;
  o.num_workers = 2;
  DataLoader full(dataset, o);
  full.start_epoch(0);
  auto all = drain(full);
  DataLoader resumed(dataset, o);
  resumed.start_epoch(0, /*skip_batches=*/2);
  auto rest = drain(resumed);
  EXPECT_EQ(rest, std::vector<int>(all.begin() + 6, all.end()));
  o.drop_last = false;
  DataLoader keep(dataset, o);
  EXPECT_EQ(keep.batches_per_epoch(), 4);
  keep.start_epoch(0);
  EXPECT_EQ(drain(keep).size(), 10u);
}

TEST(DataLoader, WorkerExceptionsReachTheCaller) {
  CountingDataset dataset(8, /*bad=*/5);
  LoaderOptions o;
  o.batch_size = 2;
  o.shuffle = false;
  o.num_workers = 2;
  DataLoader loader(dataset, o);
  loader.start_epoch(0);
  EXPECT_TRUE(loader.next().has_value());
  EXPECT_TRUE(loader.next().has_value());
  try {
    loader.next();  // batch 2 holds samples 4 and 5
    FAIL() << "no exception";
  } catch (const std::runtime_error& e) {
    EXPECT_STREQ(e.what(), "broken sample 5");
  }
}

TEST(DataLoader, RejectsBadOptions) {
  CountingDataset dataset(4);
  LoaderOptions o;
  o.batch_size = 0;
  EXPECT_THROW(DataLoader(dataset, o), std::invalid_argument);
  o.batch_size = 8;
  DataLoader loader(dataset, o);
  EXPECT_THROW(loader.start_epoch(0), std::invalid_argument);  // smaller than one batch
  o.batch_size = 1;
  o.rank = 2;
  o.world_size = 2;
  EXPECT_THROW(DataLoader(dataset, o), std::invalid_argument);
}

}  // namespace
}  // namespace fd::data
