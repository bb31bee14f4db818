#include "fusiondepth/eval/fusion_eval.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <set>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/fusion/fusion.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/io/colormap.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/ply.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/loop.h"
#include "fusiondepth/train/mono_trainer.h"

namespace fd::eval {

namespace fs = std::filesystem;
namespace F = torch::nn::functional;

bool FusedEvalOptions::align_scale() const {
  if (fusion.align_scale == "auto") return pose_source != "gt";
  return fusion.align_scale == "true";
}

bool FusedEvalOptions::median_scaling() const {
  if (eval.median_scaling == "auto") return pose_source != "gt" && !align_scale();
  return eval.median_scaling == "true";
}

namespace {

using Clock = std::chrono::steady_clock;

double since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

void check_options(const FusedEvalOptions& o) {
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
    fusion::FusionResult fused;
  };

  Pass run(const data::Batch& batch) {
    torch::NoGradGuard no_grad;
    Pass p;
    auto t0 = Clock::now();
    const auto out = depth->forward(batch.image(0));
    p.mono_depth = nets::disp_to_depth(out.disp[0], options.depth.min_depth, options.depth.max_depth);
    p.mono_std = torch::exp(0.5 * out.log_var[0]);
    seconds_mono += since(t0);
    t0 = Clock::now();
    const auto depths = fusion::run_mvs(*mvs, batch, runs, options.fusion.mvs_batch);
    seconds_mvs += since(t0);
    t0 = Clock::now();
    const auto obs = fusion::observe(batch, runs, depths, options.fusion);
    p.fused = fusion::fuse(p.mono_depth, p.mono_std, obs, options.fusion.filter, options.align_scale());
    seconds_fusion += since(t0);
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

torch::Tensor resize_nearest(const torch::Tensor& map, int64_t h, int64_t w) {  // [1,1,.,.] -> [h,w]
  return F::interpolate(map, F::InterpolateFuncOptions().size(std::vector<int64_t>{h, w}).mode(torch::kNearest))[0][0];
}

torch::Tensor to_gt_size(const torch::Tensor& depth, const torch::Tensor& gt) {  // [1,1,h,w] -> [H,W]
  return io::resize_depth(depth[0][0].cpu(), static_cast<int>(gt.size(0)), static_cast<int>(gt.size(1)));
}

}  // namespace

FusedEvalResult evaluate_fused(const FusedEvalOptions& o) {
  check_options(o);
  Fuser fuser(o);
  data::KittiReadOptions read;
  read.load_depth = true;
  read.require_poses = true;
  data::KittiOdometry dataset(o.data, o.data.test_sequences, read);
  FusedEvalResult result;
  result.aligned = o.align_scale();
  result.median_scaling = o.median_scaling();
  DepthErrorOptions metric;
  metric.min_depth = o.eval.min_depth;
  metric.max_depth = o.eval.max_depth;
  metric.median_scaling = result.median_scaling;
  if (!o.out_dir.empty()) io::create_directories(o.out_dir);
  ErrorAccumulator fused_acc, mono_acc, mvs_acc, fused_ref, mono_ref, mvs_ref;
  GroupAccumulator groups, mono_groups;
  SparsificationAccumulator before, after;
  double inliers = 0, refined = 0, scale = 0;
  core::ProgressOptions po;
  po.unit = "frames";
  core::Progress progress("evaluate fused", static_cast<int64_t>(dataset.size()), po);
  const size_t stride = std::max<size_t>(1, dataset.size() / static_cast<size_t>(std::max(1, o.previews)));
  for (size_t i = 0; i < dataset.size(); ++i) {
    progress.step();
    if (i % static_cast<size_t>(o.eval.frame_stride) != 0) continue;
    const auto batch = data::collate({dataset.get(i)}).to(fuser.device);
    const auto gt = batch.depth[0][0].cpu();
    if (!((gt > metric.min_depth) & (gt < metric.max_depth)).any().item<bool>()) {
      ++result.fused.skipped_no_gt;
      continue;
    }
    const auto pass = fuser.run(batch);
    const auto& fr = pass.fused;
    const auto fused = to_gt_size(fr.depth, gt);
    const auto mono = to_gt_size(pass.mono_depth, gt);
    const auto mvs = to_gt_size(pass.mvs_depth, gt);
    const std::string name = batch.sequences[0] + "_" + data::frame_name(batch.frames[0]);
    FrameErrors frame{name, compute_depth_errors(fused, gt, metric)};
    fused_acc.add(frame.errors);
    result.fused.frames.push_back(frame);
    const auto mono_errors = compute_depth_errors(mono, gt, metric);
    mono_acc.add(mono_errors);
    DepthErrorOptions mvs_metric = metric;
    mvs_metric.median_scaling = false;  // the MVSNet has metric poses
    mvs_acc.add(compute_depth_errors(mvs, gt, mvs_metric));
    // Errors where the filter took an observation (the same pixels for all three).
    const auto refined_mask = resize_nearest(fr.refined.to(torch::kFloat32).cpu(), gt.size(0), gt.size(1));
    {
      const auto gt_refined = torch::where(refined_mask > 0.5, gt, torch::zeros_like(gt));
      if (((gt_refined > metric.min_depth) & (gt_refined < metric.max_depth)).any().item<bool>()) {
        DepthErrorOptions fixed = metric;
        fixed.median_scaling = false;
        fused_ref.add(compute_depth_errors(fused * frame.errors.scale, gt_refined, fixed));
        mono_ref.add(compute_depth_errors(mono * mono_errors.scale, gt_refined, fixed));
        mvs_ref.add(compute_depth_errors(mvs, gt_refined, fixed));
      }
    }
    for (auto n : fr.inliers) inliers += static_cast<double>(n);
    refined += fr.refined.to(torch::kFloat64).mean().item<double>();
    scale += fr.scale[0].item<double>();
    // Uncertainty as a relative depth spread: sigma(1/d) / (1/d).
    const auto u_before = resize_nearest((fr.prior_sigma * fr.prior_depth).cpu(), gt.size(0), gt.size(1));
    const auto u_after = resize_nearest((fr.sigma * fr.depth).cpu(), gt.size(0), gt.size(1));
    before.add(sparsification(mono, gt, u_before, metric));
    after.add(sparsification(fused, gt, u_after, metric));
    const auto label_path = (fs::path(data::sequence_dir(o.data.root, batch.sequences[0])) / "label_2" /
                             (data::frame_name(batch.frames[0]) + ".png")).string();
    if (fs::exists(label_path)) {
      DepthErrorOptions fixed = metric;
      fixed.median_scaling = false;
      const auto labels = io::read_gray_u8(label_path);
      groups.add(fused * frame.errors.scale, gt, labels, fixed);
      mono_groups.add(mono * mono_errors.scale, gt, labels, fixed);
    }
    if (!o.out_dir.empty() && o.previews > 0 && i % stride == 0) {
      const auto size = std::vector<int64_t>{gt.size(0), gt.size(1)};
      auto rgb = F::interpolate(batch.image(0).cpu(),
                                F::InterpolateFuncOptions().size(size).mode(torch::kBilinear).align_corners(false))[0];
      const double s = io::inverse_depth_scale(gt);
      const double umax = std::max(u_before.max().item<double>(), 1e-6);
      auto panel = torch::cat({rgb, io::colorize_depth(gt, s), io::colorize_depth(mono * mono_errors.scale, s),
                               io::colorize_depth(mvs, s), io::colorize_depth(fused * frame.errors.scale, s),
                               refined_mask.unsqueeze(0).expand({3, -1, -1}),
                               io::apply_colormap(u_before, 0, umax, io::Colormap::kViridis),
                               io::apply_colormap(u_after, 0, umax, io::Colormap::kViridis)},
                              1);
      io::write_rgb((fs::path(o.out_dir) / "previews" / (name + ".png")).string(), panel);
    }
  }
  progress.finish();
  FD_CHECK(fused_acc.count() > 0, "no test frame with valid ground truth in sequences of ", o.data.root);
  const double n = static_cast<double>(fused_acc.count());
  result.fused.mean = fused_acc.mean();
  result.mono = mono_acc.mean();
  result.mvs = mvs_acc.mean();
  if (fused_ref.count() > 0) {
    result.fused_refined = fused_ref.mean();
    result.mono_refined = mono_ref.mean();
    result.mvs_refined = mvs_ref.mean();
  }
  result.groups = groups.mean();
  result.mono_groups = mono_groups.mean();
  result.before = before.mean();
  result.after = after.mean();
  result.inliers_per_frame = inliers / n;
  result.refined_fraction = refined / n;
  result.mean_scale = scale / n;
  result.seconds_mono = fuser.seconds_mono / n;
  result.seconds_mvs = fuser.seconds_mvs / n;
  result.seconds_fusion = fuser.seconds_fusion / n;
  if (!o.out_dir.empty()) {
    write_frame_csv((fs::path(o.out_dir) / "frames.csv").string(), result.fused.frames);
    for (const char* m : {"abs_rel", "rmse", "one_minus_a1"}) {
      write_sparsification_plot((fs::path(o.out_dir) / (std::string("sparsification_") + m + ".png")).string(),
                                {{"before", &result.before}, {"after", &result.after}}, m);
    }
  }
  return result;
}

std::string fused_json(const FusedEvalResult& r) {
  const auto frames = static_cast<int64_t>(r.fused.frames.size());
  auto ause = [](const SparsificationCurves& c) {
    std::string s = "{";
    for (const auto& [k, v] : c.ause) s += (s.size() > 1 ? "," : "") + core::str_cat("\"", k, "\":", v);
    return s + "}";
  };
  const std::string extra = core::str_cat(
      "\"inliers_per_frame\":", r.inliers_per_frame, ",\"refined_fraction\":", r.refined_fraction,
      ",\"on_refined\":{\"fused\":", errors_json(r.fused_refined, frames, false), ",\"mono\":",
      errors_json(r.mono_refined, frames, false), ",\"mvs\":", errors_json(r.mvs_refined, frames, false), "}",
      ",\"scale_aligned\":", r.aligned ? "true" : "false", ",\"mean_scale\":", r.mean_scale,
      ",\"mono\":", errors_json(r.mono, frames, r.median_scaling),
      ",\"mvs\":", errors_json(r.mvs, frames, false), ",", groups_json(r.groups),
      ",\"mono_groups\"", groups_json(r.mono_groups).substr(std::string("\"groups\"").size()),
      ",\"ause_before\":", ause(r.before), ",\"ause_after\":", ause(r.after),
      ",\"sparsification\":{\"before\":", sparsification_json(r.before), ",\"after\":", sparsification_json(r.after),
      "},\"seconds_per_frame\":{\"mono\":", r.seconds_mono, ",\"mvs\":", r.seconds_mvs, ",\"fusion\":",
      r.seconds_fusion, "}");
  return errors_json(r.fused.mean, frames, r.median_scaling, extra);
}

int64_t infer_fused(const std::string& out_dir, const FusedInferOptions& options) {
  const auto& o = options.eval;
  check_options(o);
  FD_CHECK_ARG(options.ply_stride >= 1, "infer: ply stride must be >= 1");
  Fuser fuser(o);
  data::KittiReadOptions read;
  read.require_poses = true;
  data::KittiOdometry dataset(o.data, o.data.test_sequences, read);
  io::create_directories(out_dir);
  std::vector<torch::Tensor> points, colors;
  core::ProgressOptions po;
  po.unit = "frames";
  core::Progress progress("infer fused", static_cast<int64_t>(dataset.size()), po);
  int64_t written = 0;
  for (size_t i = 0; i < dataset.size(); ++i) {
    progress.step();
    if (i % static_cast<size_t>(o.eval.frame_stride) != 0) continue;
    ++written;
    const auto batch = data::collate({dataset.get(i)}).to(fuser.device);
    const auto pass = fuser.run(batch);
    const auto depth = pass.fused.depth.cpu();
    const auto dir = fs::path(out_dir) / batch.sequences[0];
    const auto stem = (dir / data::frame_name(batch.frames[0])).string();
    io::write_depth_png(stem + ".png", depth[0][0]);
    io::write_depth_preview(stem + "_depth.png", depth[0][0]);
    if (options.ply && (written - 1) % options.ply_stride == 0) {
      // Refined pixels only: the ones the consistency check confirmed.
      const auto cam = geometry::backproject(depth, batch.inv_K.cpu())[0];  // [3,N]
      const auto world_from_cam = batch.poses[batch.slot(0)][0].cpu().to(torch::kFloat32);
      const auto world = torch::matmul(world_from_cam.slice(0, 0, 3).slice(1, 0, 3), cam) +
                         world_from_cam.slice(0, 0, 3).slice(1, 3, 4);
      const auto keep = pass.fused.refined.cpu().reshape({-1}) &
                        (depth.reshape({-1}) < o.eval.max_depth);
      points.push_back(world.t().index({keep}));
      colors.push_back(batch.image(0).cpu()[0].reshape({3, -1}).t().index({keep}));
    }
  }
  progress.finish();
  if (options.ply) {
    io::PointCloud cloud;
    cloud.points = points.empty() ? torch::zeros({0, 3}) : torch::cat(points, 0).contiguous();
    cloud.colors = colors.empty() ? torch::zeros({0, 3}) : torch::cat(colors, 0).contiguous();
    io::write_ply((fs::path(out_dir) / "fused_points.ply").string(), cloud);
  }
  return written;
}

}  // namespace fd::eval
