// The networks of test-time fusion and one fused pass over a batch (private to src/eval: shared by
// the fused evaluation and streaming inference).
#pragma once

#include <torch/torch.h>

#include <chrono>
#include <set>
#include <tuple>
#include <utility>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/data/sample.h"
#include "fusiondepth/eval/fusion_eval.h"
#include "fusiondepth/fusion/fusion.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/loop.h"
#include "fusiondepth/train/mono_trainer.h"

namespace fd::eval::detail {

using FuserClock = std::chrono::steady_clock;

// Seconds since t0, including the work queued on `device` (CUDA kernels run asynchronously: waits
// for them; callers that have already read the results back pass none).
inline double seconds_since(FuserClock::time_point t0, const torch::Device& device = torch::kCPU) {
  if (device.is_cuda()) torch::cuda::synchronize(device.index());
  return std::chrono::duration<double>(FuserClock::now() - t0).count();
}

inline void check_options(const FusedEvalOptions& o) {
  o.data.Check();
  o.depth.Check();
  o.mvs.Check();
  o.fusion.Check();
  o.eval.Check();
  FD_CHECK_ARG(o.depth.uncertainty, "the fusion needs the DepthNet's uncertainty head (model.depth.uncertainty: true)");
  std::set<int> ids(o.data.frame_ids.begin(), o.data.frame_ids.end());
  for (int f : o.fusion.offsets()) {
    FD_CHECK_ARG(ids.count(f), "data.frame_ids must contain frame offset ", f, " of fusion.view_sets");
  }
  FD_CHECK_ARG(!o.depth_checkpoint.empty(), "the fused evaluation needs a DepthNet checkpoint");
  FD_CHECK_ARG(!o.mvs_checkpoint.empty(), "the fused evaluation needs an MVSNet checkpoint (fusion.mvs_checkpoint)");
}

// The networks and one fused pass over a batch.
struct Fuser {
  explicit Fuser(const FusedEvalOptions& o) : options(o), device(train::resolve_device(o.device)) {
    depth = train::load_depth_net(o.depth, o.depth_checkpoint, device);
    mvs = nets::CascadeMvsNet(o.mvs);
    train::NamedModules m{{"mvs", mvs.get()}};
    train::load_checkpoint(o.mvs_checkpoint, m, nullptr);
    mvs->to(device);
    mvs->eval();
    runs = fusion::schedule_runs(o.fusion.view_sets);
    mvs_reference = fusion::run_index(runs, fusion::make_run(0, o.fusion.view_sets[0]));
  }

  struct Pass {
    torch::Tensor mono_depth, mono_std;  // [B,1,H,W]
    torch::Tensor mvs_depth;             // [B,1,H,W]: reference t, first view set
    std::vector<fusion::Observation> observations;  // per view set, as the filter took them
    fusion::FusionResult fused;
  };

  // The DepthNet alone: depth (m) and inverse-depth std of images [B,3,H,W].
  std::pair<torch::Tensor, torch::Tensor> mono(const torch::Tensor& image) {
    torch::NoGradGuard no_grad;
    const auto t0 = FuserClock::now();
    auto e = nets::depth_estimate(depth->forward(image), options.depth);
    seconds_mono += seconds_since(t0, device);
    return {e.depth, e.inv_depth_std};
  }

  Pass run(const data::Batch& batch) {
    torch::NoGradGuard no_grad;
    Pass p;
    std::tie(p.mono_depth, p.mono_std) = mono(batch.image(0));
    auto t0 = FuserClock::now();
    const auto depths = fusion::run_mvs(*mvs, batch, runs, options.fusion.mvs_batch);
    seconds_mvs += seconds_since(t0, device);
    t0 = FuserClock::now();
    p.observations = fusion::observe(batch, runs, depths, options.fusion);
    p.fused = fusion::fuse(p.mono_depth, p.mono_std, p.observations, options.fusion.filter, options.align_scale());
    seconds_fusion += seconds_since(t0, device);
    p.mvs_depth = depths[mvs_reference];
    return p;
  }

  const FusedEvalOptions& options;
  torch::Device device;
  nets::DepthNet depth{nullptr};
  nets::CascadeMvsNet mvs{nullptr};
  std::vector<fusion::MvsRun> runs;
  size_t mvs_reference = 0;
  double seconds_mono = 0, seconds_mvs = 0, seconds_fusion = 0;
};


}  // namespace fd::eval::detail
