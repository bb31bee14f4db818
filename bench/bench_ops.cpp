// Operators of the training step that the library computes its own way on CPU, forward and
// backward, against the ATen call they replace, at the two training-step sizes: the PoseNet's
// six-channel stem convolution (7x7, stride 2, on two stacked images, input without gradient as
// in training) as one convolution against two three-channel convolutions with the weight's
// slices, summed (what ResNetEncoder does on CPU); and the mono loss's warps (two sources at
// four depths, as Monodepth2's scales, pose and depth with gradient) with warp_to_target per warp
// against warp_rays once per source and warp_with_rays per warp (what mono_loss does); and one
// Adam step over the DepthNet's and PoseNet's parameters, torch::optim::Adam against the
// trainer's train::FusedAdam.
//   bench_ops [--benchmark_*]
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/pose_net.h"
#include "fusiondepth/train/adam.h"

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

void warps(benchmark::State& state, bool with_rays) {
  const int64_t b = state.range(0), h = state.range(1), w = state.range(2);
  torch::manual_seed(0);
  const auto K = fd::geometry::monodepth2_kitti_intrinsics(w, h).unsqueeze(0).expand({b, 4, 4}).contiguous();
  const auto inv_K = torch::linalg::inv(K);
  std::vector<torch::Tensor> sources = {torch::rand({b, 3, h, w}), torch::rand({b, 3, h, w})};
  auto axis_angle = (0.01 * torch::randn({b, 3})).requires_grad_();
  auto translation = (0.1 * torch::randn({b, 3})).requires_grad_();
  auto depth = (5 + 10 * torch::rand({b, 1, h, w})).requires_grad_();
  for (auto _ : state) {
    std::vector<torch::Tensor> poses = {fd::geometry::pose_from_axis_angle(axis_angle, translation, false),
                                        fd::geometry::pose_from_axis_angle(axis_angle, translation, true)};
    std::vector<fd::geometry::WarpRays> rays;
    if (with_rays) {
      for (size_t k = 0; k < 2; ++k) rays.push_back(fd::geometry::warp_rays(inv_K, K, poses[k], h, w, h, w));
    }
    torch::Tensor total = torch::zeros({});
    for (int s = 0; s < 4; ++s) {
      auto d = depth * (1.0 + 0.01 * s);  // a different depth per scale
      for (size_t k = 0; k < 2; ++k) {
        auto warped = with_rays ? fd::geometry::warp_with_rays(sources[k], d, rays[k])
                                : fd::geometry::warp_to_target(sources[k], d, inv_K, K, poses[k]).image;
        total = total + warped.mean();
      }
    }
    total.backward();
    benchmark::DoNotOptimize(depth.grad().data_ptr<float>());
    depth.mutable_grad().reset();
    axis_angle.mutable_grad().reset();
    translation.mutable_grad().reset();
  }
}

void BM_WarpsWithRays(benchmark::State& state) { warps(state, true); }
void BM_WarpsToTarget(benchmark::State& state) { warps(state, false); }

BENCHMARK(BM_WarpsWithRays)->Args({4, 96, 320})->Args({2, 192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_WarpsToTarget)->Args({4, 96, 320})->Args({2, 192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();

void adam(benchmark::State& state, bool fused) {
  torch::manual_seed(0);
  fd::nets::DepthNet depth{fd::nets::DepthNetOptions{}};
  fd::nets::PoseNet pose{fd::nets::PoseNetOptions{}};
  std::vector<torch::Tensor> params = depth->parameters();
  for (auto& p : pose->parameters()) params.push_back(p);
  for (auto& p : params) p.mutable_grad() = torch::randn_like(p);
  const auto options = torch::optim::AdamOptions(1e-4);
  fd::train::FusedAdam optimizer(params, options);  // its own step, or LibTorch's on the same state
  int64_t elements = 0;
  for (auto& p : params) elements += p.numel();
  for (auto _ : state) {
    if (fused) {
      optimizer.step();
    } else {
      optimizer.torch::optim::Adam::step();
    }
    benchmark::DoNotOptimize(params[0].data_ptr<float>());
  }
  state.counters["parameters"] = static_cast<double>(elements);
}

void BM_AdamFused(benchmark::State& state) { adam(state, true); }
void BM_AdamLibTorch(benchmark::State& state) { adam(state, false); }

BENCHMARK(BM_AdamFused)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_AdamLibTorch)->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
