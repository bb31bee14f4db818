// The fusion stage's costs per frame (medians over repetitions, one process, one table):
//   - consistency check of the four view sets + the four Bayesian filter updates of one frame,
//     excluding the MVSNet, against the time to read and write the tensors involved (a copy of
//     the same bytes: the memory-bound floor; DESIGN.md's target is within 2x of it);
//   - one Cascade MVSNet forward (reference + 2 sources): time, and the peak resident memory of the first forward at each size;
//     beside it the same forward with the cost volume composed of homography warps and sums (the
//     "before" of nets::variance_volume's fused kernel);
//   - the whole fused inference of one frame (DepthNet + 12 MVSNet runs + check + filter) and the
//     process's peak resident memory meanwhile, also with the composed cost volume;
//   - the MVSNet's convolution GFLOP (counted from its architecture) against the measured sgemm
//     peak: the forward's achieved rate, and the fused frame's time at that peak.
// At 96x320 and 192x640, untrained weights (timings do not depend on them).
// --profile N: afterwards, one MVSNet forward and one fused frame at 96x320 under LibTorch's
// profiler, the top N operators by self time.
// --export-mvs FILE: writes the MVSNet's weights (its batch-norm statistics and scales drawn at
// random, so that they matter), the forward's inputs and outputs at both sizes and its median time
// as one dict of tensors (torch::pickle_save), for bench/casmvsnet_forward.py, CasMVSNet's
// forward in Python on the same weights.
// --mvs-batch N: fusion.mvs_batch, the (run, sample) pairs per MVSNet forward of a fused frame
// (default 12).
//   bench_fusion [--reps N] [--threads T] [--no-full] [--profile N] [--mvs-batch N] [--export-mvs FILE]
#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/fusion/fusion.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/depth_net.h"
#include "profile.h"

namespace {

using Clock = std::chrono::steady_clock;

double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

template <typename F>
double time_median(int reps, F&& fn) {
  fn();  // warm-up
  std::vector<double> t;
  for (int i = 0; i < reps; ++i) {
    const auto t0 = Clock::now();
    fn();
    t.push_back(std::chrono::duration<double>(Clock::now() - t0).count());
  }
  return median(t);
}

// Resident memory (kB) from /proc/self/status: "VmRSS" or "VmHWM".
long status_kb(const std::string& key) {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line)) {
    if (line.rfind(key + ":", 0) == 0) return std::atol(line.c_str() + key.size() + 1);
  }
  return -1;
}

void reset_peak() {  // Linux >= 4.0: "5" resets VmHWM to the current RSS
  std::ofstream("/proc/self/clear_refs") << "5";
}

// A batch of one frame with the view-set offsets: a driving-like forward motion of 1 m per frame
// and random images.
fd::data::Batch make_batch(int64_t h, int64_t w) {
  fd::data::Batch b;
  b.frame_ids = {0, -1, 1, -2, 2};
  auto K = torch::eye(4).unsqueeze(0);
  K[0][0][0] = 0.58 * w;
  K[0][1][1] = 1.92 * h;
  K[0][0][2] = 0.5 * w;
  K[0][1][2] = 0.5 * h;
  b.K = K;
  b.inv_K = torch::inverse(K);
  for (int f : b.frame_ids) {
    b.images.push_back(torch::rand({1, 3, h, w}));
    auto pose = torch::eye(4, torch::kFloat64).unsqueeze(0);
    pose[0][2][3] = static_cast<double>(f);
    pose[0][0][3] = 0.05 * f;
    b.poses.push_back(pose);
  }
  b.sequences = {"00"};
  b.frames = {10};
  return b;
}

// A plausible depth map: a ground plane below the horizon, a 30 m wall above, some noise.
torch::Tensor scene_depth(int64_t h, int64_t w, double shift) {
  auto v = torch::arange(h, torch::kFloat32).view({1, 1, h, 1}).expand({1, 1, h, w});
  auto ground = 1.65 * 1.92 * h / (v - 0.5 * h + 0.5).clamp_min(0.5);
  auto d = torch::minimum(ground, torch::full_like(ground, 30.0)) - shift;
  return (d * (1 + 0.0005 * torch::randn_like(d))).clamp_min(1.0);
}

// Multiply-adds (G) of the MVSNet's convolutions for `views` feature pyramids and `runs`
// cascades at H x W (one forward: 3 and 1; a fused frame: 5 and 12), counted from the
// architecture in nets/cas_mvsnet.cpp (kept in step with it by hand): the 2D pyramid, each
// stage's 3D U-Net (a transposed convolution: input voxels x 27 x Cin x Cout) and f_u.
double mvs_gmacs(const fd::nets::CascadeMvsOptions& o, int64_t H, int64_t W, int views, int runs) {
  const double b = static_cast<double>(o.base_channels), hw = static_cast<double>(H * W);
  const double pyramid = hw * (27 * 3 * b + 9 * b * b + 4 * b * b + 36 * b * b) +
                         hw / 4 * (50 * b * b + 72 * b * b + 8 * b * b + 72 * b * b) +
                         hw / 16 * (200 * b * b + 288 * b * b + 16 * b * b);
  const int64_t channels[3] = {4 * o.base_channels, 2 * o.base_channels, o.base_channels};
  double cascade = 0;
  for (size_t k = 0; k < o.num_depths.size(); ++k) {
    const int64_t scale = int64_t{1} << (o.num_depths.size() - 1 - k);  // 4, 2, 1
    int64_t d = o.num_depths[k], h = H / scale, w = W / scale;
    double v[4];
    for (double& level : v) {
      level = static_cast<double>(d * h * w);
      d = (d + 1) / 2, h = (h + 1) / 2, w = (w + 1) / 2;
    }
    const double cin = static_cast<double>(channels[k]);
    cascade += 27 * (v[0] * (cin * 8 + 8) + v[1] * (8 * 16 + 16 * 16 + 16 * 8) + v[2] * (16 * 32 + 32 * 32 + 32 * 16) +
                     v[3] * (32 * 64 + 64 * 64 + 64 * 32));
    if (o.uncertainty) cascade += v[0] / static_cast<double>(o.num_depths[k]) * 9 * (8 + 64 + 8);
  }
  return (views * pyramid + runs * cascade) / 1e9;
}

// Batch-norm scales, shifts and running statistics drawn around their initial values.
void perturb_batch_norm(torch::Tensor& weight, torch::Tensor& bias, torch::Tensor& mean, torch::Tensor& var) {
  weight.uniform_(0.5, 1.5);
  bias.normal_(0.0, 0.1);
  mean.normal_(0.0, 0.1);
  var.uniform_(0.5, 1.5);
}

}  // namespace

int main(int argc, char** argv) {
  int reps = 5, threads = 0, profile = 0, mvs_batch = 0;
  bool full = true;
  std::string export_path;
  for (int i = 1; i < argc; ++i) {
    const std::string k = argv[i];
    if (k == "--reps" && i + 1 < argc) reps = std::atoi(argv[++i]);
    else if (k == "--threads" && i + 1 < argc) threads = std::atoi(argv[++i]);
    else if (k == "--no-full") full = false;
    else if (k == "--profile" && i + 1 < argc) profile = std::atoi(argv[++i]);
    else if (k == "--export-mvs" && i + 1 < argc) export_path = argv[++i];
    else if (k == "--mvs-batch" && i + 1 < argc) mvs_batch = std::atoi(argv[++i]);
    else {
      std::fprintf(stderr, "bench_fusion: unknown argument '%s'\n", k.c_str());
      return 2;
    }
  }
  const int n_threads = fd::core::set_num_threads(threads);
  torch::NoGradGuard no_grad;
  torch::manual_seed(0);
  std::printf("bench_fusion: %d threads, medians of %d repetitions\n", n_threads, reps);
  fd::fusion::FusionOptions fo;
  fo.consistency.max_relative_depth_error = 0.01;
  if (mvs_batch > 0) fo.mvs_batch = mvs_batch;
  const auto runs = fd::fusion::schedule_runs(fo.view_sets);
  const std::vector<std::pair<int64_t, int64_t>> sizes{{96, 320}, {192, 640}};
  // Memory first, smallest size first: the peak resident memory of the first MVSNet forward at
  // each size above what the process held before any network ran (freed memory stays cached by
  // the allocator, so this is the footprint the forward needs).
  const long rss_start = status_kb("VmRSS");
  std::vector<double> peak_mb;
  {
    fd::nets::CascadeMvsNet mvs(fd::nets::CascadeMvsOptions{});
    mvs->eval();
    for (auto [h, w] : sizes) {
      const auto batch = make_batch(h, w);
      reset_peak();
      mvs->forward(batch.image(0), {batch.image(-1), batch.image(1)}, batch.K,
                   {batch.src_from_tgt(-1), batch.src_from_tgt(1)});
      peak_mb.push_back((status_kb("VmHWM") - rss_start) / 1024.0);
    }
  }
  // After the memory figures: its matrices stay cached by the allocator.
  const double peak = matmul_gflops(torch::kCPU, false);
  std::printf("sgemm peak (2048 x 2048, median of 5): %.0f GFLOP/s\n", peak);
  const fd::nets::CascadeMvsOptions mo;
  fd::nets::CascadeMvsNet mvs(mo);
  mvs->eval();
  c10::Dict<std::string, torch::Tensor> exported;
  if (!export_path.empty()) {
    for (const auto& m : mvs->modules()) {
      if (auto* bn = dynamic_cast<torch::nn::BatchNorm3dImpl*>(m.get())) {
        perturb_batch_norm(bn->weight, bn->bias, bn->running_mean, bn->running_var);
      } else if (auto* bn2 = dynamic_cast<torch::nn::BatchNorm2dImpl*>(m.get())) {
        perturb_batch_norm(bn2->weight, bn2->bias, bn2->running_mean, bn2->running_var);
      }
    }
    for (const auto& p : mvs->named_parameters()) exported.insert("param/" + p.key(), p.value());
    for (const auto& p : mvs->named_buffers()) exported.insert("param/" + p.key(), p.value());
    exported.insert("options/num_depths", torch::tensor(mo.num_depths, torch::kInt64));
    exported.insert("options/interval_ratios", torch::tensor(mo.interval_ratios, torch::kFloat64));
    exported.insert("options/depth_range", torch::tensor({mo.depth_min, mo.depth_max}, torch::kFloat64));
    exported.insert("options/base_channels", torch::tensor(mo.base_channels, torch::kInt64));
    exported.insert("options/uncertainty", torch::tensor(static_cast<int64_t>(mo.uncertainty), torch::kInt64));
    FD_CHECK_ARG(mo.sampling == "inverse", "--export-mvs: the Python reference samples in inverse depth only");
  }
  for (size_t size_index = 0; size_index < sizes.size(); ++size_index) {
    const auto [h, w] = sizes[size_index];
    const auto batch = make_batch(h, w);
    std::vector<torch::Tensor> depths;
    for (const auto& run : runs) depths.push_back(scene_depth(h, w, 0.0 * run.ref));
    const auto mono = scene_depth(h, w, 0) * 1.1;
    const auto mono_std = torch::full_like(mono, 0.01);
    int64_t inliers = 0;
    const double t_fusion = time_median(reps, [&] {
      const auto obs = fd::fusion::observe(batch, runs, depths, fo);
      const auto r = fd::fusion::fuse(mono, mono_std, obs, fo.filter, false);
      inliers = 0;
      for (auto n : r.inliers) inliers += n;
    });
    // The memory-bound floor: read the 12 MVS depths, the prior and its std, write the six state
    // maps, the depth, sigma and the refined mask (22 maps of h*w floats).
    auto in = torch::cat({torch::cat(depths, 1), mono, mono_std}, 1);
    auto out = torch::empty({1, 8, h, w});
    const double t_copy = time_median(reps, [&] {
      out.copy_(in.narrow(1, 0, 8));
      out.add_(in.narrow(1, 8, 6).sum(1, true));
    });
    const double mb = 22.0 * static_cast<double>(h * w) * 4 / 1e6;
    std::printf("consistency check + %zu filter updates, %lldx%lld (no MVSNet): %.2f ms (%lld inlier obs); "
                "read+write %.1f MB: %.3f ms; ratio %.1fx (target <= 2x)\n",
                fo.view_sets.size(), static_cast<long long>(h), static_cast<long long>(w), 1e3 * t_fusion,
                static_cast<long long>(inliers), mb, 1e3 * t_copy, t_fusion / t_copy);

    std::vector<torch::Tensor> src{batch.image(-1), batch.image(1)};
    std::vector<torch::Tensor> pose{batch.src_from_tgt(-1), batch.src_from_tgt(1)};
    const double t_mvs = time_median(reps, [&] { mvs->forward(batch.image(0), src, batch.K, pose); });
    mvs->set_fused_cost_volume(false);
    const double t_composite = time_median(reps, [&] { mvs->forward(batch.image(0), src, batch.K, pose); });
    mvs->set_fused_cost_volume(true);
    const double gflop = 2 * mvs_gmacs(mo, h, w, 3, 1);
    std::printf("MVSNet forward (ref + 2 sources, [48,32,8] hypotheses), %lldx%lld: %.1f ms; peak resident memory %.0f MB; "
                "with the composed cost volume (warps + sums) %.1f ms: fused %.2fx; %.1f GFLOP of convolutions, "
                "%.0f GFLOP/s (%.0f %% of sgemm)\n",
                static_cast<long long>(h), static_cast<long long>(w), 1e3 * t_mvs, peak_mb[size_index],
                1e3 * t_composite, t_composite / t_mvs, gflop, gflop / t_mvs, 100 * gflop / t_mvs / peak);
    if (!export_path.empty()) {
      const std::string key = std::to_string(h) + "x" + std::to_string(w) + "/";
      const auto out = mvs->forward(batch.image(0), src, batch.K, pose);
      exported.insert(key + "ref", batch.image(0));
      for (size_t s = 0; s < src.size(); ++s) {
        exported.insert(key + "src" + std::to_string(s), src[s]);
        exported.insert(key + "pose" + std::to_string(s), pose[s]);
      }
      exported.insert(key + "K", batch.K);
      exported.insert(key + "seconds", torch::tensor(t_mvs, torch::kFloat64));
      for (size_t k = 0; k < out.stages.size(); ++k) {
        const auto& st = out.stages[k];
        exported.insert(key + "depth_" + std::to_string(k), st.depth);
        exported.insert(key + "confidence_" + std::to_string(k), st.confidence);
        if (st.log_var.defined()) exported.insert(key + "log_var_" + std::to_string(k), st.log_var);
      }
    }
    if (!full) continue;
    fd::nets::DepthNet depth{fd::nets::DepthNetOptions{}};
    depth->eval();
    auto fused_frame = [&] {
      const auto o = depth->forward(batch.image(0));
      const auto d0 = fd::nets::disp_to_depth(o.disp[0], 0.1, 100);
      const auto obs = fd::fusion::mvs_observations(*mvs, batch, fo);
      fd::fusion::fuse(d0, torch::exp(0.5 * o.log_var[0]), obs, fo.filter, false);
    };
    // Peak resident memory of the process while fused frames run (what the fused evaluation
    // needs at this size; the allocator keeps what earlier steps freed, so this is an upper bound).
    auto timed_peak = [&](double& peak) {
      reset_peak();
      const double t = time_median(std::max(1, reps / 2), fused_frame);
      peak = status_kb("VmHWM") / 1024.0;
      return t;
    };
    double peak_fused = 0, peak_composite = 0;
    const double t_full = timed_peak(peak_fused);
    mvs->set_fused_cost_volume(false);
    const double t_before = timed_peak(peak_composite);
    mvs->set_fused_cost_volume(true);
    const double frame_gflop = 2 * mvs_gmacs(mo, h, w, 5, static_cast<int>(runs.size()));
    std::printf("fused inference per frame (DepthNet + %zu MVSNet runs + check + filter), %lldx%lld: %.0f ms "
                "(%.1fx one MVSNet forward), process peak %.0f MB; with the composed cost volume %.0f ms, "
                "peak %.0f MB: fused %.2fx; the MVSNet's %.0f GFLOP alone at the sgemm peak: %.0f ms\n",
                runs.size(), static_cast<long long>(h), static_cast<long long>(w), 1e3 * t_full, t_full / t_mvs,
                peak_fused, 1e3 * t_before, peak_composite, t_before / t_full, frame_gflop, 1e3 * frame_gflop / peak);
    if (profile > 0 && size_index == 0) {
      using namespace torch::autograd::profiler;
      const torch::profiler::impl::ProfilerConfig cpu(torch::profiler::impl::ProfilerState::CPU);
      auto t0 = Clock::now();
      enableProfilerLegacy(cpu);
      mvs->forward(batch.image(0), src, batch.K, pose);
      double ms = 1e3 * std::chrono::duration<double>(Clock::now() - t0).count();
      print_profile(disableProfilerLegacy(), ms, static_cast<size_t>(profile), "one MVSNet forward");
      t0 = Clock::now();
      enableProfilerLegacy(cpu);
      fused_frame();
      ms = 1e3 * std::chrono::duration<double>(Clock::now() - t0).count();
      print_profile(disableProfilerLegacy(), ms, static_cast<size_t>(profile), "one fused frame");
    }
  }
  if (!export_path.empty()) {
    const auto bytes = torch::pickle_save(c10::IValue(exported));
    std::ofstream f(export_path, std::ios::binary);
    f.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    FD_CHECK_ARG(f.good(), "--export-mvs: cannot write ", export_path);
    std::printf("MVSNet weights, inputs and outputs written to %s\n", export_path.c_str());
  }
  return 0;
}
