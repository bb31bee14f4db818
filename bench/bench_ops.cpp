// Operators of the training step that the library computes its own way on CPU, forward and
// backward, against the ATen call they replace, at the two training-step sizes: the PoseNet's
// six-channel stem convolution (7x7, stride 2, on two stacked images, input without gradient as
// in training) as one convolution against two three-channel convolutions with the weight's
// slices, summed (what ResNetEncoder does on CPU).
//   bench_ops [--benchmark_*]
#include <benchmark/benchmark.h>
#include <torch/torch.h>

namespace {

void stem(benchmark::State& state, bool split) {
  const int64_t b = state.range(0), h = state.range(1), w = state.range(2);
  torch::manual_seed(0);
  namespace F = torch::nn::functional;
  const auto opts = F::Conv2dFuncOptions().stride(2).padding(3);
  auto weight = torch::randn({64, 6, 7, 7}).requires_grad_();
  auto x = torch::rand({b, 6, h, w});
  for (auto _ : state) {
    auto y = split ? F::conv2d(x.narrow(1, 0, 3), weight.narrow(1, 0, 3), opts) +
                         F::conv2d(x.narrow(1, 3, 3), weight.narrow(1, 3, 3), opts)
                   : F::conv2d(x, weight, opts);
    y.backward(torch::ones_like(y));
    benchmark::DoNotOptimize(weight.grad().data_ptr<float>());
    weight.mutable_grad().reset();
  }
}

void BM_StemConvSplit(benchmark::State& state) { stem(state, true); }
void BM_StemConvStacked(benchmark::State& state) { stem(state, false); }

BENCHMARK(BM_StemConvSplit)->Args({4, 96, 320})->Args({2, 192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_StemConvStacked)->Args({4, 96, 320})->Args({2, 192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
