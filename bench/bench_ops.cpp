// Operators of the training step that the library computes its own way on CPU, forward and
// backward, against the ATen call they replace, at the two training-step sizes: the PoseNet's
// six-channel stem convolution (7x7, stride 2, on two stacked images, input without gradient as
// in training) as one convolution against two three-channel convolutions with the weight's
// slices, summed (what ResNetEncoder does on CPU); and the mono loss's warps (two sources at
// four depths, as Monodepth2's scales, pose and depth with gradient) with warp_to_target per warp
// against warp_rays once per source and warp_with_rays per warp (what mono_loss does); and one
// Adam step over the DepthNet's and PoseNet's parameters, torch::optim::Adam against the
// trainer's train::FusedAdam; and the DepthNet+PoseNet step's three max poolings (ResNet stems),
// fourteen reflection paddings (the depth decoder's convolutions and disparity heads) and four
// one-channel 3x3 convolutions (the disparity heads) with fd::nets::max_pool2d /
// reflection_pad2d / conv3x3_one_output against the ATen operators (oneDNN's convolution). In
// inference: the MVSNet forward's three cost volumes (reference + 2 sources; 32, 16, 8 channels
// at 1/4, 1/2 and full resolution; 48, 32, 8 planes), nets::variance_volume's fused kernel
// against the composition homography_warp + sums.
//   bench_ops [--benchmark_*]
#include <benchmark/benchmark.h>
#include <torch/torch.h>

#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/layers.h"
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
  const auto inv_K = torch::linalg_inv(K);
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

void layers(benchmark::State& state, bool ours) {
  const int64_t b = state.range(0), h = state.range(1), w = state.range(2);
  torch::manual_seed(0);
  // Pooling inputs: the stems' outputs (DepthNet on b images, PoseNet on two pairs).
  std::vector<torch::Tensor> pooled;
  for (int i = 0; i < 3; ++i) pooled.push_back(torch::randn({b, 64, h / 2, w / 2}).relu());
  // Padding inputs: {channels, scale} of each padded tensor of the decoder (Monodepth2's order).
  const std::vector<std::pair<int64_t, int>> padded = {{512, 5}, {512, 4}, {256, 4}, {256, 3}, {128, 3},
                                                       {128, 2}, {64, 2},  {96, 1},  {32, 1},  {16, 0},
                                                       {16, 0},  {32, 1},  {64, 2},  {128, 3}};
  std::vector<torch::Tensor> pads;
  for (const auto& [c, s] : padded) pads.push_back(torch::randn({b, c, h >> s, w >> s}));
  // Heads: the padded decoder outputs at scales 0-3 ({16, 32, 64, 128} channels), weight and bias.
  std::vector<torch::Tensor> heads, head_weights, head_biases, head_grads;
  for (int s = 0; s < 4; ++s) {
    const int64_t c = 16 << s;
    heads.push_back(torch::randn({b, c, (h >> s) + 2, (w >> s) + 2}));
    head_weights.push_back((0.1 * torch::randn({1, c, 3, 3})).requires_grad_(true));
    head_biases.push_back(torch::zeros({1}).requires_grad_(true));
    head_grads.push_back(torch::randn({b, 1, h >> s, w >> s}));
  }
  for (auto& t : pooled) t.requires_grad_(true);
  for (auto& t : pads) t.requires_grad_(true);
  for (auto& t : heads) t.requires_grad_(true);
  // Upstream gradients made once, outside the timed loop.
  std::vector<torch::Tensor> pooled_grads, pad_grads;
  for (auto& t : pooled) pooled_grads.push_back(torch::randn_like(torch::max_pool2d(t.detach(), 3, 2, 1)));
  for (auto& t : pads) pad_grads.push_back(torch::randn_like(torch::reflection_pad2d(t.detach(), {1, 1, 1, 1})));
  fd::nets::detail::set_cpu_layer_kernels_enabled(ours);
  for (auto _ : state) {
    for (auto& t : pooled) t.mutable_grad() = torch::Tensor();
    for (auto& t : pads) t.mutable_grad() = torch::Tensor();
    for (size_t i = 0; i < pooled.size(); ++i) fd::nets::max_pool2d(pooled[i], 3, 2, 1).backward(pooled_grads[i]);
    for (size_t i = 0; i < pads.size(); ++i) fd::nets::reflection_pad2d(pads[i], 1).backward(pad_grads[i]);
    for (size_t i = 0; i < heads.size(); ++i) {
      heads[i].mutable_grad() = torch::Tensor();
      head_weights[i].mutable_grad() = torch::Tensor();
      head_biases[i].mutable_grad() = torch::Tensor();
      fd::nets::conv3x3_one_output(heads[i], head_weights[i], head_biases[i]).backward(head_grads[i]);
    }
    benchmark::DoNotOptimize(pads.back().grad().data_ptr<float>());
  }
  fd::nets::detail::set_cpu_layer_kernels_enabled(true);
}

void BM_PoolPadHeadsOurs(benchmark::State& state) { layers(state, true); }
void BM_PoolPadHeadsATen(benchmark::State& state) { layers(state, false); }

BENCHMARK(BM_PoolPadHeadsOurs)->Args({4, 96, 320})->Args({2, 192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_PoolPadHeadsATen)->Args({4, 96, 320})->Args({2, 192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();

void cost_volumes(benchmark::State& state, bool fused) {
  const int64_t H = state.range(0), W = state.range(1);
  torch::manual_seed(0);
  torch::NoGradGuard no_grad;
  struct Stage {
    torch::Tensor ref, K, hypotheses;
    std::vector<torch::Tensor> sources;
  };
  std::vector<Stage> stages;
  const int64_t channels[3] = {32, 16, 8}, planes[3] = {48, 32, 8}, scales[3] = {4, 2, 1};
  for (int k = 0; k < 3; ++k) {
    const int64_t h = H / scales[k], w = W / scales[k];
    Stage st;
    st.ref = torch::randn({1, channels[k], h, w});
    st.sources = {torch::randn({1, channels[k], h, w}), torch::randn({1, channels[k], h, w})};
    st.K = fd::geometry::make_intrinsics(0.58 * w, 1.92 * h, 0.5 * w, 0.5 * h).unsqueeze(0);
    st.hypotheses = fd::nets::depth_hypotheses_initial(1, planes[k], h, w, 1.0, 100.0, "inverse");
    stages.push_back(st);
  }
  // The previous and the next frame of a drive at 1 m per frame.
  const std::vector<torch::Tensor> poses = {
      fd::geometry::translation_pose(torch::tensor({{0.05f, 0.0f, 1.0f}})),
      fd::geometry::translation_pose(torch::tensor({{-0.05f, 0.0f, -1.0f}}))};
  for (auto _ : state) {
    for (const auto& st : stages) {
      auto v = fd::nets::variance_volume(st.ref, st.sources, st.K, poses, st.hypotheses, fused);
      benchmark::DoNotOptimize(v.data_ptr<float>());
    }
  }
}

void BM_CostVolumesFused(benchmark::State& state) { cost_volumes(state, true); }
void BM_CostVolumesComposed(benchmark::State& state) { cost_volumes(state, false); }

BENCHMARK(BM_CostVolumesFused)->Args({96, 320})->Args({192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CostVolumesComposed)->Args({96, 320})->Args({192, 640})->Unit(benchmark::kMillisecond)->UseRealTime();

}  // namespace

BENCHMARK_MAIN();
