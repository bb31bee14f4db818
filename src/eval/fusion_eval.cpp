#include "fusiondepth/eval/fusion_eval.h"
#include "fusiondepth/eval/fuser.h"
#include "fusiondepth/eval/stream_infer.h"
#include "fusiondepth/geometry/voxel_grid.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <set>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/fusion/fusion.h"
#include "fusiondepth/io/colormap.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/preview.h"
#include "fusiondepth/io/json.h"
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

bool FusedEvalOptions::mono_median_scaling() const {
  if (eval.median_scaling == "auto") return pose_source != "gt";
  return eval.median_scaling == "true";
}

const char* scaling_name(bool median_scaling, bool aligned) {
  return median_scaling ? "median" : aligned ? "mvs_alignment" : "metric";
}

namespace {


torch::Tensor resize_nearest(const torch::Tensor& map, int64_t h, int64_t w) {  // [1,1,.,.] -> [h,w]
  return F::interpolate(map, F::InterpolateFuncOptions().size(std::vector<int64_t>{h, w}).mode(torch::kNearest))[0][0];
}

torch::Tensor to_gt_size(const torch::Tensor& depth, const torch::Tensor& gt) {  // [1,1,h,w] -> [H,W]
  return io::resize_depth(depth[0][0].cpu(), static_cast<int>(gt.size(0)), static_cast<int>(gt.size(1)));
}

}  // namespace

FusedEvalResult evaluate_fused(const FusedEvalOptions& o) {
  check_fused_options(o);
  Fuser fuser(o);
  data::KittiReadOptions read;
  read.load_depth = true;
  read.require_poses = true;
  data::KittiOdometry dataset(o.data, o.data.test_sequences, read);
  FusedEvalResult result;
  result.aligned = o.align_scale();
  result.median_scaling = o.median_scaling();
  result.mono_median_scaling = o.mono_median_scaling();
  DepthErrorOptions metric;
  metric.min_depth = o.eval.min_depth;
  metric.max_depth = o.eval.max_depth;
  metric.median_scaling = result.median_scaling;
  // The DepthNet alone is scored as `evaluate --mode mono` scores it (PoseNet: median scaling).
  DepthErrorOptions mono_metric = metric;
  mono_metric.median_scaling = result.mono_median_scaling;
  // Up-to-scale depth aligned to the MVS depths: a frame without any observation has no scale
  // and is median-scaled instead (counted); with metric (GT) poses, or eval.median_scaling set
  // explicitly, it stays as it is.
  const bool fallback_to_median = result.aligned && o.pose_source != "gt" && o.eval.median_scaling == "auto";
  std::vector<FrameErrors> mono_frames;
  if (!o.out_dir.empty()) io::create_directories(o.out_dir);
  ErrorAccumulator fused_acc, mono_acc, mvs_acc, fused_ref, mono_ref, mvs_ref;
  GroupAccumulator groups, mono_groups;
  SparsificationAccumulator before, after;
  double inliers = 0, gated = 0, refined = 0, scale = 0;
  int64_t aligned_frames = 0;
  struct {  // every 4th inlier observation with GT
    std::vector<torch::Tensor> prior_sigma, tau, innovation, prior_error, observation_error, outside;
  } filter_in;
  core::ProgressOptions po;
  po.unit = "frames";
  core::Progress progress("evaluate fused", static_cast<int64_t>(dataset.size()), po);
  const size_t stride = std::max<size_t>(1, dataset.size() / static_cast<size_t>(std::max(1, o.previews)));
  for (size_t i = 0; i < dataset.size(); ++i) {
    progress.step();
    if (i % static_cast<size_t>(o.eval.frame_stride) != 0) continue;
    const auto batch = data::collate({dataset.get(i)}).to(fuser.device());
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
    DepthErrorOptions fused_metric = metric;
    if (fallback_to_median && !fr.aligned[0].item<bool>()) {
      fused_metric.median_scaling = true;
      ++result.unaligned_frames;
    }
    FrameErrors frame{name, compute_depth_errors(fused, gt, fused_metric)};
    fused_acc.add(frame.errors);
    result.fused.frames.push_back(frame);
    const auto mono_errors = compute_depth_errors(mono, gt, mono_metric);
    mono_acc.add(mono_errors);
    mono_frames.push_back({name, mono_errors});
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
    {
      // The filter's inputs on its inlier observations, and their true errors (GT at the network's
      // resolution, nearest): how well sigma0 and tau describe the prior's and the MVSNet's errors.
      const int64_t hn = fr.prior_depth.size(2), wn = fr.prior_depth.size(3);
      const auto gt_net = resize_nearest(gt.view({1, 1, gt.size(0), gt.size(1)}), hn, wn).to(fr.prior_depth.device());
      const auto gt_ok = ((gt_net > metric.min_depth) & (gt_net < metric.max_depth)).view({1, 1, hn, wn});
      const auto inv_gt = 1.0 / gt_net.clamp_min(metric.min_depth).view({1, 1, hn, wn});
      const auto mu0 = 1.0 / fr.prior_depth;
      for (size_t k = 0; k < pass.observations.size(); ++k) {
        const auto& ob = pass.observations[k];
        const auto v = (fr.used[k] & gt_ok).reshape({-1});
        const auto take = [&](const torch::Tensor& t) {
          return t.reshape({-1}).masked_select(v).slice(0, 0, c10::nullopt, 4).cpu();
        };
        filter_in.prior_sigma.push_back(take(fr.prior_sigma));
        filter_in.tau.push_back(take(ob.tau2.sqrt()));
        filter_in.innovation.push_back(take((ob.inv_depth - mu0).abs()));
        filter_in.prior_error.push_back(take((mu0 - inv_gt).abs()));
        filter_in.observation_error.push_back(take((ob.inv_depth - inv_gt).abs()));
        filter_in.outside.push_back(
            take(((ob.inv_depth > fr.state.z_max) | (ob.inv_depth < fr.state.z_min)).to(torch::kFloat32)));
      }
    }
    for (auto n : fr.inliers) inliers += static_cast<double>(n);
    for (auto n : fr.gated) gated += static_cast<double>(n);
    refined += fr.refined.to(torch::kFloat64).mean().item<double>();
    if (fr.aligned[0].item<bool>()) {
      scale += fr.scale[0].item<double>();
      ++aligned_frames;
    }
    // Uncertainty as a relative depth spread: sigma(1/d) / (1/d).
    const auto u_before = resize_nearest((fr.prior_sigma * fr.prior_depth).cpu(), gt.size(0), gt.size(1));
    const auto u_after = resize_nearest((fr.sigma * fr.depth).cpu(), gt.size(0), gt.size(1));
    before.add(sparsification(mono, gt, u_before, mono_metric));
    after.add(sparsification(fused, gt, u_after, fused_metric));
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
      const auto depth = io::depth_scale(s);
      const auto uncertainty = io::value_scale("std / depth", 0, umax);
      io::PreviewSheet sheet(/*side_by_side=*/false);
      sheet.add("image", rgb);
      sheet.add("ground truth", io::colorize_depth(gt, s), depth);
      sheet.add("DepthNet", io::colorize_depth(mono * mono_errors.scale, s), depth);
      sheet.add("MVSNet", io::colorize_depth(mvs, s), depth);
      sheet.add("fused", io::colorize_depth(fused * frame.errors.scale, s), depth);
      sheet.add("refined pixels (white)", refined_mask.unsqueeze(0).expand({3, -1, -1}).to(torch::kFloat32));
      sheet.add("uncertainty: DepthNet", io::apply_colormap(u_before, 0, umax, io::Colormap::kViridis), uncertainty);
      sheet.add("uncertainty: fused", io::apply_colormap(u_after, 0, umax, io::Colormap::kViridis), uncertainty);
      const auto panel = sheet.image();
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
  if (!filter_in.tau.empty() && torch::cat(filter_in.tau).numel() > 0) {
    const auto median = [](const std::vector<torch::Tensor>& v) { return torch::cat(v).median().item<double>(); };
    auto& fi = result.filter_inputs;
    fi.prior_sigma = median(filter_in.prior_sigma);
    fi.tau = median(filter_in.tau);
    fi.innovation = median(filter_in.innovation);
    fi.prior_error = median(filter_in.prior_error);
    fi.observation_error = median(filter_in.observation_error);
    const auto rms = [](const std::vector<torch::Tensor>& v) {
      return torch::cat(v).to(torch::kFloat64).square().mean().sqrt().item<double>();
    };
    fi.prior_error_rms = rms(filter_in.prior_error);
    fi.observation_error_rms = rms(filter_in.observation_error);
    fi.outside_outlier_range = torch::cat(filter_in.outside).mean().item<double>();
  }
  result.inliers_per_frame = inliers / n;
  result.gated_per_frame = gated / n;
  result.refined_fraction = refined / n;
  result.mean_scale = aligned_frames > 0 ? scale / static_cast<double>(aligned_frames) : 1.0;
  result.seconds_mono = fuser.seconds_mono() / n;
  result.seconds_mvs = fuser.seconds_mvs() / n;
  result.seconds_fusion = fuser.seconds_fusion() / n;
  if (!o.out_dir.empty()) {
    write_frame_csv((fs::path(o.out_dir) / "frames.csv").string(), result.fused.frames);
    write_frame_csv((fs::path(o.out_dir) / "frames_mono.csv").string(), mono_frames);
    for (const char* m : {"abs_rel", "rmse", "one_minus_a1"}) {
      try {  // a plot that cannot be drawn (no gnuplot) costs the picture, not the evaluation
        write_sparsification_plot((fs::path(o.out_dir) / (std::string("sparsification_") + m + ".png")).string(),
                                  {{"before", &result.before}, {"after", &result.after}}, m);
      } catch (const core::FileError& e) {
        std::fprintf(stderr, "warning: %s\n", e.what());
      }
    }
  }
  return result;
}

io::Json fused_json(const FusedEvalResult& r) {
  const auto frames = static_cast<int64_t>(r.fused.frames.size());
  io::Json out = errors_json(r.fused.mean, frames, r.median_scaling, r.fused_scaling());
  out["unaligned_frames"] = r.unaligned_frames;
  out["inliers_per_frame"] = r.inliers_per_frame;
  out["gated_per_frame"] = r.gated_per_frame;
  out["refined_fraction"] = r.refined_fraction;
  out["on_refined"] = {{"fused", errors_json(r.fused_refined, frames, r.median_scaling, r.fused_scaling())},
                       {"mono", errors_json(r.mono_refined, frames, r.mono_median_scaling)},
                       {"mvs", errors_json(r.mvs_refined, frames, false)}};
  const auto& f = r.filter_inputs;
  out["filter_inputs"] = {{"prior_sigma", f.prior_sigma},
                          {"tau", f.tau},
                          {"innovation", f.innovation},
                          {"prior_error", f.prior_error},
                          {"observation_error", f.observation_error},
                          {"prior_error_rms", f.prior_error_rms},
                          {"observation_error_rms", f.observation_error_rms},
                          {"outside_outlier_range", f.outside_outlier_range}};
  out["scale_aligned"] = r.aligned;
  out["mean_scale"] = r.mean_scale;
  out["mono"] = errors_json(r.mono, frames, r.mono_median_scaling);
  out["mvs"] = errors_json(r.mvs, frames, false);
  out["groups"] = groups_json(r.groups, r.median_scaling, r.fused_scaling());
  out["mono_groups"] = groups_json(r.mono_groups, r.mono_median_scaling);
  out["ause_before"] = metric_values_json(r.before.ause);
  out["ause_after"] = metric_values_json(r.after.ause);
  out["sparsification"] = {{"before", sparsification_json(r.before)}, {"after", sparsification_json(r.after)}};
  out["seconds_per_frame"] = {{"mono", r.seconds_mono}, {"mvs", r.seconds_mvs}, {"fusion", r.seconds_fusion}};
  return out;
}

int64_t infer_fused(const std::string& out_dir, const FusedInferOptions& options) {
  StreamInferOptions so;
  so.mode = "fused";
  so.model = options.eval;
  so.ply = options.ply;
  so.voxel_size = options.voxel_size;
  so.ply_stride = options.ply_stride;
  so.Check();
  FD_CHECK_ARG(!options.eval.data.test_sequences.empty(), "infer: no sequence given (data.test_sequences)");
  geometry::VoxelGrid cloud(options.voxel_size);
  torch::Tensor first_pose;
  int64_t written = 0;
  for (const auto& seq : options.eval.data.test_sequences) {
    data::FrameSourceOptions fo;
    fo.input = data::sequence_dir(options.eval.data.root, seq);
    fo.height = options.eval.data.height;
    fo.width = options.eval.data.width;
    fo.intrinsics = options.eval.data.intrinsics;
    auto source = data::open_frame_source(fo);
    const auto r = infer_stream(*source, (fs::path(out_dir) / seq).string(), so, options.ply ? &cloud : nullptr);
    written += r.frames;
    if (!first_pose.defined()) first_pose = r.first_pose;
  }
  if (options.ply) write_point_cloud(out_dir, cloud.cloud(), first_pose);
  return written;
}

}  // namespace fd::eval
