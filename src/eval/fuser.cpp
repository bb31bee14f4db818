#include "fusiondepth/eval/fuser.h"

#include <set>
#include <tuple>

#include "fusiondepth/core/check.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/loop.h"
#include "fusiondepth/train/mono_trainer.h"

namespace fd::eval {

double seconds_since(FuserClock::time_point t0, const torch::Device& device) {
  if (device.is_cuda()) torch::cuda::synchronize(device.index());
  return std::chrono::duration<double>(FuserClock::now() - t0).count();
}

void check_fused_options(const FusedEvalOptions& o) {
  o.data.Check();
  o.depth.Check();
  o.mvs.Check();
  o.fusion.Check();
  o.eval.Check();
  o.fusion.CheckHeads(o.depth.uncertainty, o.mvs.uncertainty);
  std::set<int> ids(o.data.frame_ids.begin(), o.data.frame_ids.end());
  for (int f : o.fusion.offsets()) {
    FD_CHECK_ARG(ids.count(f), "data.frame_ids must contain frame offset ", f, " of fusion.view_sets");
  }
  FD_CHECK_ARG(!o.depth_checkpoint.empty(), "the fused evaluation needs a DepthNet checkpoint");
  FD_CHECK_ARG(!o.mvs_checkpoint.empty(), "the fused evaluation needs an MVSNet checkpoint (fusion.mvs_checkpoint)");
}

Fuser::Fuser(const FusedEvalOptions& o, bool with_mvs) : options_(o), device_(train::resolve_device(o.device)) {
  depth_ = train::load_depth_net(o.depth, o.depth_checkpoint, device_);
  if (!with_mvs) return;
  mvs_ = nets::CascadeMvsNet(o.mvs);
  train::NamedModules m{{"mvs", mvs_.get()}};
  train::load_checkpoint(o.mvs_checkpoint, m, nullptr);
  mvs_->to(device_);
  mvs_->eval();
  runs_ = fusion::schedule_runs(o.fusion.view_sets);
  mvs_reference_ = fusion::run_index(runs_, fusion::make_run(0, o.fusion.view_sets[0]));
}

std::pair<torch::Tensor, torch::Tensor> Fuser::mono(const torch::Tensor& image) {
  torch::NoGradGuard no_grad;
  const auto t0 = FuserClock::now();
  auto e = nets::depth_estimate(depth_->forward(image), options_.depth);
  seconds_mono_ += seconds_since(t0, device_);
  return {e.depth, e.inv_depth_std};
}

Fuser::Pass Fuser::run(const data::Batch& batch) {
  FD_CHECK_ARG(has_mvs(), "the fused pass needs the MVSNet (fusion.mvs_checkpoint)");
  torch::NoGradGuard no_grad;
  Pass p;
  std::tie(p.mono_depth, p.mono_std) = mono(batch.image(0));
  auto t0 = FuserClock::now();
  std::vector<torch::Tensor> log_vars;
  const auto depths = fusion::run_mvs(*mvs_, batch, runs_, options_.fusion.mvs_batch, &log_vars);
  seconds_mvs_ += seconds_since(t0, device_);
  t0 = FuserClock::now();
  p.observations = fusion::observe(batch, runs_, depths, options_.fusion, log_vars);
  p.fused =
      fusion::fuse(p.mono_depth, p.mono_std, p.observations, options_.fusion.filter, options_.align_scale(), &batch);
  seconds_fusion_ += seconds_since(t0, device_);
  p.mvs_depth = depths[mvs_reference_];
  return p;
}

}  // namespace fd::eval
