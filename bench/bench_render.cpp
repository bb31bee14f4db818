// Timing of the synthetic generator on one thread: one 192x640 driving frame (RGB with 2x2
// supersampling, depth, labels) and one 64-beam velodyne scan. Target (DESIGN.md): a frame in
// well under 100 ms on one core.

#include <benchmark/benchmark.h>

#include <chrono>
#include <cstdint>

#include "fusiondepth/data/synthetic.h"

namespace {

fd::data::SyntheticScene make_scene(int height, int width, const char* preset = "driving") {
  fd::data::SceneConfig config;
  config.preset = preset;
  config.seed = 0;
  config.frames = 40;
  config.height = height;
  config.width = width;
  return fd::data::SyntheticScene(config);
}

// Wall-clock milliseconds of fn(), for the ms-per-frame counter.
template <typename Fn>
double time_ms(Fn&& fn) {
  const auto start = std::chrono::steady_clock::now();
  fn();
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start)
      .count();
}

// Prints "ms_per_frame" (the mean over the iterations) next to Google Benchmark's columns.
void set_ms_per_frame(benchmark::State& state, double total_ms) {
  state.counters["ms_per_frame"] = benchmark::Counter(total_ms, benchmark::Counter::kAvgIterations);
}

void BM_RenderDriving(benchmark::State& state) {
  const auto scene = make_scene(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)));
  int frame = 0;
  double total_ms = 0;
  for (auto _ : state) {
    total_ms += time_ms([&] {
      fd::data::SyntheticFrame f = scene.render(frame);
      benchmark::DoNotOptimize(f.rgb.data());
    });
    frame = (frame + 1) % scene.frames();
  }
  set_ms_per_frame(state, total_ms);
  state.SetItemsProcessed(state.iterations());
}
BENCHMARK(BM_RenderDriving)->Args({192, 640})->Args({96, 320})->Unit(benchmark::kMillisecond);

void BM_VelodyneScan(benchmark::State& state) {
  const auto scene = make_scene(192, 640);
  int frame = 0;
  size_t points = 0;
  double total_ms = 0;
  for (auto _ : state) {
    total_ms += time_ms([&] {
      const auto scan = scene.velodyne(frame);
      points = scan.size();
      benchmark::DoNotOptimize(scan.data());
    });
    frame = (frame + 1) % scene.frames();
  }
  set_ms_per_frame(state, total_ms);
  state.counters["points"] = static_cast<double>(points);
}
BENCHMARK(BM_VelodyneScan)->Unit(benchmark::kMillisecond);

void BM_RenderIndoor(benchmark::State& state) {
  const auto scene =
      make_scene(static_cast<int>(state.range(0)), static_cast<int>(state.range(1)), "indoor");
  int frame = 0;
  double total_ms = 0;
  for (auto _ : state) {
    total_ms += time_ms([&] {
      fd::data::SyntheticFrame f = scene.render(frame);
      benchmark::DoNotOptimize(f.rgb.data());
    });
    frame = (frame + 1) % scene.frames();
  }
  set_ms_per_frame(state, total_ms);
}
BENCHMARK(BM_RenderIndoor)->Args({512, 640})->Unit(benchmark::kMillisecond);

}  // namespace

BENCHMARK_MAIN();
