// The photometric error (0.85 SSIM + 0.15 L1, [B,3,H,W] -> [B,1,H,W]) forward and backward with
// respect to the warped image, as the training step calls it: the fused CPU kernel against the
// tensor-op composition it replaced, at the two training-step sizes.
//   bench_photometric [--benchmark_*]
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "fusiondepth/losses/photometric.h"

namespace {

void run(benchmark::State& state, bool fused) {
  const int64_t b = state.range(0), h = state.range(1), w = state.range(2);
  torch::manual_seed(0);
  auto target = torch::rand({b, 3, h, w});
  auto pred = (0.8 * target + 0.2 * torch::rand({b, 3, h, w})).requires_grad_();
  auto grad = torch::rand({b, 1, h, w});
  for (auto _ : state) {
    auto e = fused ? fd::losses::photometric_error(pred, target) : fd::losses::photometric_error_composite(pred, target);
    e.backward(grad);
    benchmark::DoNotOptimize(pred.grad().data_ptr<float>());
    pred.mutable_grad().reset();
  }
  state.SetItemsProcessed(state.iterations() * b);
  state.SetLabel("images/s = items_per_second");
}

void BM_PhotometricFused(benchmark::State& state) { run(state, true); }
void BM_PhotometricComposite(benchmark::State& state) { run(state, false); }

BENCHMARK(BM_PhotometricFused)->Args({4, 96, 320})->Args({2, 192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_PhotometricComposite)->Args({4, 96, 320})->Args({2, 192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
