// Training-step throughput of DepthNet + PoseNet (Monodepth2's step: ResNet-18 depth, separate
// ResNet-18 PoseNet, frames {0,-1,+1}, 4 scales, full-resolution L_mono), and the machine's
// matrix-product peak in the step's precision (sgemm; bf16 for --bf16 1) for the achieved-GFLOP/s
// ratio.
//   bench_train_step [--device cpu|cuda|cuda:N --height H --width W --batch B --steps N --warmup K --threads T
//                    --profile 1|N --bf16 1 --channels-last 1 --mkldnn 0 --zero-grad 1 --torch-adam 1
//                    --uncertainty 1 --ab 1|2|3 --photometric fused|composite]
// --device cuda (the GPU figure: --height 192 --width 640 --batch 12) runs the step on the
// GPU, waits for its kernels before reading the clock, bf16 autocast there is CUDA's, and the
// peak is that GPU's float32 matrix product, with TF32 as cuDNN's convolutions use it (bf16:
// its bfloat16 one).
// (--profile measures CPU time per operator: on CUDA, the launches, not the kernels.)
// Prints one line per configuration: median img/s over the timed steps. --profile 1 adds one
// step under LibTorch's profiler and prints where its time goes: self time per operator (time in
// the operator minus the operators it called), the top 15 (--profile N > 1: the top N) and the
// forward/backward split. Levers measured against their "before": --mkldnn 0 runs ATen's own
// convolutions instead of oneDNN's; --zero-grad 1 fills the gradients with zeros before each
// step (Optimizer::zero_grad) instead of dropping them (train::clear_gradients, the trainer's way);
// --torch-adam 1 steps with torch::optim::Adam instead of the trainer's train::FusedAdam;
// --uncertainty 1 runs the DepthNet's uncertainty heads too (DepthNet::forward), which L_mono
// does not train (train_mono calls forward_disparity); --aten-layers 1 pools, pads and runs the
// one-channel heads with ATen's CPU kernels (oneDNN's for the convolution) instead of
// fd::nets::max_pool2d / reflection_pad2d / conv3x3_one_output. --ab 1 (Adam), 2 (uncertainty
// heads) or 3 (those layers) alternates the default and that lever's "before" step by step and prints both medians and
// their ratio: on a noisy machine a few-percent lever shows there, not between separate runs.
#include <torch/torch.h>

#include <ATen/autocast_mode.h>
#include <torch/csrc/autograd/profiler_legacy.h>

#include "profile.h"

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <string>
#include <vector>

#include "fusiondepth/core/autocast.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/layers.h"
#include "fusiondepth/nets/pose_net.h"
#include "fusiondepth/train/adam.h"
#include "fusiondepth/train/loop.h"

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

}  // namespace

int run(int argc, char** argv) {
  int height = 96, width = 320, batch = 4, steps = 8, warmup = 2, threads = 0, profile = 0, bf16 = 0, channels_last = 0, mkldnn = 1, zero_grad = 0,
      torch_adam = 0, uncertainty = 0, aten_layers = 0, ab = 0;
  std::string device_spec = "cpu";
  fd::losses::MonoLossOptions loss_options;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    const int v = std::atoi(argv[i + 1]);
    if (k == "--device") device_spec = argv[i + 1];
    else if (k == "--height") height = v;
    else if (k == "--width") width = v;
    else if (k == "--batch") batch = v;
    else if (k == "--steps") steps = v;
    else if (k == "--warmup") warmup = v;
    else if (k == "--threads") threads = v;
    else if (k == "--profile") profile = v;
    else if (k == "--bf16") bf16 = v;
    else if (k == "--channels-last") channels_last = v;
    else if (k == "--mkldnn") mkldnn = v;
    else if (k == "--zero-grad") zero_grad = v;
    else if (k == "--torch-adam") torch_adam = v;
    else if (k == "--uncertainty") uncertainty = v;
    else if (k == "--aten-layers") aten_layers = v;
    else if (k == "--ab") ab = v;
    else if (k == "--photometric") loss_options.photometric_kernel = argv[i + 1];
  }
  loss_options.Check();
  FD_CHECK_ARG(ab >= 0 && ab <= 3,
               "--ab must be 0 (off), 1 (Adam), 2 (uncertainty heads) or 3 (pooling, padding, heads), got ", ab);
  const int n_threads = fd::core::set_num_threads(threads);
  at::globalContext().setUserEnabledMkldnn(mkldnn != 0);
  // resolve_device refuses cuda without CUDA or past the visible GPUs, naming the value.
  const torch::Device device = fd::train::resolve_device(device_spec);
  torch::manual_seed(0);
  fd::nets::DepthNet depth{fd::nets::DepthNetOptions{}};
  fd::nets::PoseNet pose{fd::nets::PoseNetOptions{}};
  depth->to(device);
  pose->to(device);
  std::vector<torch::Tensor> params = depth->parameters();
  for (auto& p : pose->parameters()) params.push_back(p);
  // The trainer's FusedAdam; --torch-adam 1 steps it with LibTorch's Adam::step (the same state).
  fd::train::FusedAdam optimizer(params, torch::optim::AdamOptions(1e-4));
  auto K = fd::geometry::monodepth2_kitti_intrinsics(width, height).unsqueeze(0).expand({batch, 4, 4}).contiguous();
  auto inv_K = torch::linalg_inv(K).to(device);
  K = K.to(device);
  std::vector<torch::Tensor> images;
  for (int i = 0; i < 3; ++i) images.push_back(torch::rand({batch, 3, height, width}).to(device));
  if (channels_last) {
    for (auto& p : params) {
      if (p.dim() == 4) p.set_data(p.data().contiguous(torch::MemoryFormat::ChannelsLast));
    }
    for (auto& im : images) im = im.contiguous(torch::MemoryFormat::ChannelsLast);
  }
  std::vector<double> times, before_times;  // --ab: the default's steps, the lever's "before" steps
  const int profiled = profile != 0 ? 1 : 0;
  for (int s = 0; s < warmup + steps + profiled; ++s) {
    const bool profiling = s == warmup + steps;
    if (profiling) {
      torch::autograd::profiler::enableProfilerLegacy(
          torch::profiler::impl::ProfilerConfig(torch::profiler::impl::ProfilerState::CPU));
    }
    // --ab: every other step runs the lever's "before", so that both see the same machine state.
    const bool before = ab != 0 && s % 2 == 1 && !profiling;
    const bool use_torch_adam = torch_adam != 0 || (before && ab == 1);
    const bool use_uncertainty = uncertainty != 0 || (before && ab == 2);
    fd::nets::detail::set_cpu_layer_kernels_enabled(!(aten_layers != 0 || (before && ab == 3)));
    sync(device);
    const auto t0 = std::chrono::steady_clock::now();
    if (zero_grad) {
      optimizer.zero_grad();  // the gradients filled with zeros (the "before" of that lever)
    } else {
      fd::train::clear_gradients(params);  // as the trainer does
    }
    if (bf16 && device.is_cuda()) {
      fd::core::set_autocast_enabled(c10::DeviceType::CUDA, true);
      fd::core::set_autocast_dtype(c10::DeviceType::CUDA, at::kBFloat16);
    } else if (bf16) {
      fd::core::set_autocast_enabled(c10::DeviceType::CPU, true);
      fd::core::set_autocast_dtype(c10::DeviceType::CPU, at::kBFloat16);
    }
    auto out = use_uncertainty ? depth->forward(images[0]) : depth->forward_disparity(images[0]);
    fd::losses::MonoLossInputs in;
    in.target = images[0];
    in.sources = {images[1], images[2]};
    in.src_from_tgt = {pose->forward(images[0], images[1], -1), pose->forward(images[0], images[2], 1)};
    in.disp = out.disp;
    if (bf16) {
      // The networks under autocast, the geometry and the loss in float32.
      fd::core::set_autocast_enabled(c10::DeviceType::CPU, false);
      fd::core::set_autocast_enabled(c10::DeviceType::CUDA, false);
      for (auto& d : in.disp) d = d.to(torch::kFloat32);
    }
    in.K = K;
    in.inv_K = inv_K;
    auto loss = fd::losses::mono_loss(in, loss_options).total;
    if (bf16) at::autocast::clear_cache();
    loss.backward();
    if (use_torch_adam) {
      optimizer.torch::optim::Adam::step();  // LibTorch's step on the same state
    } else {
      optimizer.step();
    }
    sync(device);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (profiling) {
      print_profile(torch::autograd::profiler::disableProfilerLegacy(), dt * 1e3, profile > 1 ? profile : 15);
    } else if (s >= warmup) {
      (before ? before_times : times).push_back(dt);
    }
  }
  if (ab != 0) {
    // Paired steps (s, s+1): the ratio per pair, and the ratio of the medians.
    std::vector<double> ratios;
    for (size_t i = 0; i < std::min(times.size(), before_times.size()); ++i) ratios.push_back(before_times[i] / times[i]);
    std::printf("A/B %s, %dx%d batch %d: default %.1f ms, before %.1f ms per step (medians of %zu and %zu "
                "alternating steps): before / default %.3f (median of the paired ratios %.3f)\n",
                ab == 1   ? "FusedAdam vs LibTorch's Adam"
                : ab == 2 ? "no uncertainty heads vs uncertainty heads run"
                          : "fd::nets pooling, padding and heads vs ATen's",
                height, width, batch, 1e3 * median(times), 1e3 * median(before_times), times.size(),
                before_times.size(), median(before_times) / median(times), median(ratios));
    return 0;
  }
  const double ips = batch / median(times);
  // ~107 GFLOP of convolution per 192x640 image for this step (REFERENCE.md), scaled by pixels.
  const double gflop_per_image = 107.0 * (static_cast<double>(height) * width) / (192.0 * 640.0);
  const double peak = matmul_gflops(device, bf16);
  // Every lever that is not at its default, so that combinations read as they ran.
  std::string label;
  if (channels_last) label += " channels-last";
  if (zero_grad) label += " zero_grad";
  if (!mkldnn) label += " no-mkldnn";
  if (torch_adam) label += " torch-adam";
  if (uncertainty) label += " uncertainty-heads";
  if (aten_layers) label += " aten-pool-pad-heads";
  if (device.is_cuda()) {
    label += " on " + device.str() + (!bf16 && at::globalContext().allowTF32CuDNN() ? " (TF32 convolutions and peak)" : "");
  }
  std::printf("cpp train step %dx%d batch %d threads %d%s%s: %.3f img/s (median of %d steps), "
              "%.1f GFLOP/s achieved, %s peak %.1f GFLOP/s (%.0f %%)\n",
              height, width, batch, n_threads, bf16 ? " bf16" : "", label.c_str(), ips, steps, ips * gflop_per_image,
              bf16 ? "bf16 matmul" : "sgemm", peak, 100.0 * ips * gflop_per_image / peak);
  return 0;
}

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_train_step: error: %s\n", fd::core::first_line(e.what()).c_str());
    return 1;
  }
}
