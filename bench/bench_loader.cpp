// Loader throughput (images/s) on a synthetic KITTI-layout dataset that the benchmark renders
// itself: decode + resize + collate, for 1 and 2 worker threads.
//   bench_loader [--benchmark_*]   (env FD_BENCH_DATA=DIR reuses a dataset)
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include <cstdlib>
#include <filesystem>

#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/data/loader.h"
#include "fusiondepth/data/synthetic.h"

namespace {

std::string dataset_root() {
  static std::string root = [] {
    const char* env = std::getenv("FD_BENCH_DATA");
    std::string dir = env ? env : (std::filesystem::temp_directory_path() / "fd_bench_loader").string();
    if (!std::filesystem::exists(dir + "/poses/00.txt")) {
      fd::data::SyntheticOptions o;
      o.sequences = {"00"};
      o.frames = 40;
      o.height = 192;
      o.width = 640;
      o.velodyne = false;
      fd::data::make_synthetic(dir, o);
    }
    return dir;
  }();
  return root;
}

void BM_Loader(benchmark::State& state) {
  fd::data::DatasetOptions options;
  options.root = dataset_root();
  options.train_sequences = {"00"};
  options.height = static_cast<int>(state.range(1));
  options.width = static_cast<int>(state.range(2));
  fd::data::KittiOdometry dataset(options, {"00"});
  fd::data::LoaderOptions lo;
  lo.batch_size = 4;
  lo.num_workers = static_cast<int>(state.range(0));
  fd::data::DataLoader loader(dataset, lo);
  int64_t images = 0, epoch = 0;
  loader.start_epoch(epoch);
  for (auto _ : state) {
    auto batch = loader.next();
    if (!batch) {
      loader.start_epoch(++epoch);
      batch = loader.next();
    }
    images += batch->size() * static_cast<int64_t>(batch->frame_ids.size());
    benchmark::DoNotOptimize(batch->images[0].data_ptr());
  }
  state.counters["images_per_s"] = benchmark::Counter(static_cast<double>(images), benchmark::Counter::kIsRate);
}
// Args: workers, height, width (images of the 3-frame samples are counted).
BENCHMARK(BM_Loader)->Args({1, 192, 640})->Args({2, 192, 640})->Args({2, 96, 320})->UseRealTime()->MinTime(3.0);

}  // namespace

BENCHMARK_MAIN();
