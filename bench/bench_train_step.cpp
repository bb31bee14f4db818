// Training-step throughput of DepthNet + PoseNet (Monodepth2's step: ResNet-18 depth, separate
// ResNet-18 PoseNet, frames {0,-1,+1}, 4 scales, full-resolution L_mono), and the machine's sgemm
// peak for the achieved-GFLOP/s ratio.
//   bench_train_step [--height H --width W --batch B --steps N --warmup K --threads T]
// Prints one line per configuration: median img/s over the timed steps.
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "fusiondepth/core/runtime.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/pose_net.h"

namespace {

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

double sgemm_gflops() {
  const int64_t n = 2048;
  auto a = torch::rand({n, n}), b = torch::rand({n, n});
  torch::mm(a, b);
  std::vector<double> rates;
  for (int i = 0; i < 5; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    auto c = torch::mm(a, b);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    rates.push_back(2.0 * n * n * n / dt / 1e9);
  }
  return median(rates);
}

}  // namespace

int main(int argc, char** argv) {
  int height = 96, width = 320, batch = 4, steps = 8, warmup = 2, threads = 0;
  for (int i = 1; i + 1 < argc; i += 2) {
    const std::string k = argv[i];
    const int v = std::atoi(argv[i + 1]);
    if (k == "--height") height = v;
    else if (k == "--width") width = v;
    else if (k == "--batch") batch = v;
    else if (k == "--steps") steps = v;
    else if (k == "--warmup") warmup = v;
    else if (k == "--threads") threads = v;
  }
  const int n_threads = fd::core::set_num_threads(threads);
  torch::manual_seed(0);
  fd::nets::DepthNet depth{fd::nets::DepthNetOptions{}};
  fd::nets::PoseNet pose{fd::nets::PoseNetOptions{}};
  std::vector<torch::Tensor> params = depth->parameters();
  for (auto& p : pose->parameters()) params.push_back(p);
  torch::optim::Adam optimizer(params, torch::optim::AdamOptions(1e-4));
  auto K = fd::geometry::monodepth2_kitti_intrinsics(width, height).unsqueeze(0).expand({batch, 4, 4}).contiguous();
  auto inv_K = torch::linalg::inv(K);
  std::vector<torch::Tensor> images;
  for (int i = 0; i < 3; ++i) images.push_back(torch::rand({batch, 3, height, width}));
  std::vector<double> times;
  for (int s = 0; s < warmup + steps; ++s) {
    const auto t0 = std::chrono::steady_clock::now();
    optimizer.zero_grad();
    auto out = depth->forward(images[0]);
    fd::losses::MonoLossInputs in;
    in.target = images[0];
    in.sources = {images[1], images[2]};
    in.src_from_tgt = {pose->forward(images[0], images[1], -1), pose->forward(images[0], images[2], 1)};
    in.disp = out.disp;
    in.K = K;
    in.inv_K = inv_K;
    auto loss = fd::losses::mono_loss(in, {}).total;
    loss.backward();
    optimizer.step();
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (s >= warmup) times.push_back(dt);
  }
  const double ips = batch / median(times);
  // ~107 GFLOP of convolution per 192x640 image for this step (REFERENCE.md), scaled by pixels.
  const double gflop_per_image = 107.0 * (static_cast<double>(height) * width) / (192.0 * 640.0);
  const double peak = sgemm_gflops();
  std::printf("cpp train step %dx%d batch %d threads %d: %.3f img/s (median of %d steps), "
              "%.1f GFLOP/s achieved, sgemm peak %.1f GFLOP/s (%.0f %%)\n",
              height, width, batch, n_threads, ips, steps, ips * gflop_per_image, peak,
              100.0 * ips * gflop_per_image / peak);
  return 0;
}
