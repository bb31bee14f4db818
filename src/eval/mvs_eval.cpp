#include "fusiondepth/eval/mvs_eval.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cmath>
#include <filesystem>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/data/synthetic.h"
#include "fusiondepth/io/colormap.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/preview.h"
#include "fusiondepth/io/json.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/loop.h"

namespace fd::eval {

namespace fs = std::filesystem;
namespace F = torch::nn::functional;

namespace {

torch::Tensor resize_nearest(const torch::Tensor& map, int64_t h, int64_t w) {  // [1,1,.,.] -> [h,w]
  return F::interpolate(map, F::InterpolateFuncOptions().size(std::vector<int64_t>{h, w}).mode(torch::kNearest))
      .squeeze(0)
      .squeeze(0);
}

}  // namespace

MvsEvalResult evaluate_mvs(const MvsEvalOptions& o) {
  o.data.Check();
  o.mvs.Check();
  o.eval.Check();
  FD_CHECK_ARG(o.coverage > 0 && o.coverage <= 1, "eval.coverage must be in (0,1], got ", o.coverage);
  const auto device = train::resolve_device(o.device);
  nets::CascadeMvsNet net(o.mvs);
  train::NamedModules named{{"mvs", net.get()}};
  train::load_checkpoint(o.checkpoint, named, nullptr);
  net->to(device);
  net->eval();
  data::KittiReadOptions read;
  read.load_depth = true;
  read.require_poses = true;
  data::KittiOdometry dataset(o.data, o.data.test_sequences, read);
  DepthErrorOptions metric;
  metric.min_depth = o.eval.min_depth;
  metric.max_depth = o.eval.max_depth;
  metric.median_scaling = o.eval.median_scaling == "true";  // metric poses: off unless asked
  if (!o.out_dir.empty()) io::create_directories(o.out_dir);
  MvsEvalResult result;
  result.coverage = o.coverage;
  ErrorAccumulator all, confident, confident_entropy;
  GroupAccumulator groups;
  SparsificationAccumulator by_uncertainty, by_entropy;
  std::map<std::string, GroupUncertainty> group_sums;
  core::ProgressOptions po;
  po.unit = "frames";
  core::Progress progress("evaluate mvs", static_cast<int64_t>(dataset.size()), po);
  const size_t stride = std::max<size_t>(1, dataset.size() / static_cast<size_t>(std::max(1, o.previews)));
  double seconds = 0;
  for (size_t i = 0; i < dataset.size(); ++i) {
    progress.step();
    auto batch = data::collate({dataset.get(i)}).to(device);
    const auto gt = batch.depth[0][0].cpu();
    if (!((gt > metric.min_depth) & (gt < metric.max_depth)).any().item<bool>()) {
      ++result.all.skipped_no_gt;
      continue;
    }
    std::vector<torch::Tensor> sources, poses;
    for (int f : batch.frame_ids) {
      if (f == 0) continue;
      sources.push_back(batch.image(f));
      poses.push_back(batch.src_from_tgt(f));
    }
    const auto t0 = std::chrono::steady_clock::now();
    nets::MvsOutput out;
    {
      torch::NoGradGuard no_grad;
      out = net->forward(batch.image(0), sources, batch.K, poses);
    }
    if (device.is_cuda()) torch::cuda::synchronize(device.index());  // asynchronous kernels
    seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const auto& last = out.stages.back();
    // Inverse depth is resized to the GT size, as for the monocular model.
    auto pred = io::resize_depth(last.depth[0][0].cpu(), static_cast<int>(gt.size(0)), static_cast<int>(gt.size(1)));
    const std::string name = batch.sequences[0] + "_" + data::frame_name(batch.frames[0]);
    FrameErrors frame{name, compute_depth_errors(pred, gt, metric)};
    all.add(frame.errors);
    result.all.frames.push_back(frame);
    // The most confident `coverage` of the valid pixels by predicted variance, and by entropy.
    auto valid = (gt > metric.min_depth) & (gt < metric.max_depth);
    torch::Tensor uncertainty = last.log_var.defined() ? last.log_var : -last.confidence;
    auto u = resize_nearest(uncertainty.cpu(), gt.size(0), gt.size(1));
    auto entropy = resize_nearest(last.entropy.cpu(), gt.size(0), gt.size(1));
    const auto most_confident = [&](const torch::Tensor& rank) {
      auto rv = rank.masked_select(valid);
      const int64_t keep = std::max<int64_t>(1, static_cast<int64_t>(o.coverage * static_cast<double>(rv.size(0))));
      const double threshold = std::get<0>(rv.sort()).index({keep - 1}).item<double>();
      return compute_depth_errors(pred, torch::where(valid & (rank <= threshold), gt, torch::zeros_like(gt)), metric);
    };
    confident.add(most_confident(u));
    confident_entropy.add(most_confident(entropy));
    // Sparsification needs a finite ranking at every valid pixel; a frame where a head produced
    // a non-finite value is left out of that curve (and counted) rather than ending the run.
    const auto finite_at_valid = [&](const torch::Tensor& rank) {
      return torch::isfinite(rank.masked_select(valid)).all().item<bool>();
    };
    if (finite_at_valid(u)) {
      by_uncertainty.add(sparsification(pred, gt, u, metric));
    } else {
      ++result.sparsification_skipped;
    }
    if (finite_at_valid(entropy)) {
      by_entropy.add(sparsification(pred, gt, entropy, metric));
    } else {
      ++result.sparsification_skipped;
    }
    const auto label_path = (fs::path(data::sequence_dir(o.data.root, batch.sequences[0])) / "label_2" /
                             (data::frame_name(batch.frames[0]) + ".png")).string();
    if (fs::exists(label_path)) {
      const auto labels = io::read_gray_u8(label_path);
      groups.add(pred, gt, labels, metric);
      for (const auto& [group, mask] : label_groups(labels)) {
        const auto m = mask & valid;
        if (!m.any().item<bool>()) continue;
        auto& g = group_sums[group];
        g.log_var += last.log_var.defined() ? u.masked_select(m).to(torch::kFloat64).mean().item<double>() : NAN;
        g.entropy += entropy.masked_select(m).to(torch::kFloat64).mean().item<double>();
        ++g.frames;
      }
    }
    if (!o.out_dir.empty() && o.previews > 0 && i % stride == 0) {
      const double scale = io::inverse_depth_scale(gt);
      auto rgb = F::interpolate(batch.image(0).cpu(), F::InterpolateFuncOptions()
                                                          .size(std::vector<int64_t>{gt.size(0), gt.size(1)})
                                                          .mode(torch::kBilinear)
                                                          .align_corners(false))[0];
      const double u_min = u.min().item<double>(), u_max = u.max().item<double>();
      io::PreviewSheet sheet(/*side_by_side=*/false);
      sheet.add("image", rgb);
      sheet.add("ground truth", io::colorize_depth(gt, scale), io::depth_scale(scale));
      sheet.add("MVSNet", io::colorize_depth(pred, scale), io::depth_scale(scale));
      sheet.add("uncertainty", io::apply_colormap(u, u_min, u_max, io::Colormap::kViridis),
                io::value_scale(last.log_var.defined() ? "log-variance" : "minus confidence", u_min, u_max));
      const auto panel = sheet.image();
      io::write_rgb((fs::path(o.out_dir) / "previews" / (name + ".png")).string(), panel);
    }
  }
  progress.finish();
  FD_CHECK(all.count() > 0, "no test frame with valid ground truth in sequences of ", o.data.root);
  result.all.mean = all.mean();
  result.confident = confident.mean();
  result.confident_entropy = confident_entropy.mean();
  result.groups = groups.mean();
  for (auto [group, g] : group_sums) {
    g.log_var /= static_cast<double>(g.frames);
    g.entropy /= static_cast<double>(g.frames);
    result.group_uncertainty[group] = g;
  }
  if (by_uncertainty.count() > 0) result.sparsification = by_uncertainty.mean();
  if (by_entropy.count() > 0) result.sparsification_entropy = by_entropy.mean();
  result.seconds_per_frame = seconds / static_cast<double>(all.count());
  if (!o.out_dir.empty()) {
    write_frame_csv((fs::path(o.out_dir) / "frames.csv").string(), result.all.frames);
    for (const auto& m : sparsification_metrics()) {
      if (by_uncertainty.count() == 0 || by_entropy.count() == 0) continue;  // nothing to draw
      try {  // a plot that cannot be drawn (no gnuplot) costs the picture, not the evaluation
        write_sparsification_plot((fs::path(o.out_dir) / ("sparsification_" + m + ".png")).string(),
                                  {{"uncertainty", &result.sparsification}, {"entropy", &result.sparsification_entropy}},
                                  m);
      } catch (const core::FileError& e) {
        std::fprintf(stderr, "warning: %s\n", e.what());
      }
    }
  }
  return result;
}

io::Json mvs_json(const MvsEvalResult& r, bool median_scaling) {
  const auto frames = static_cast<int64_t>(r.all.frames.size());
  io::Json out = errors_json(r.all.mean, frames, median_scaling);
  out["coverage"] = r.coverage;
  out["confident"] = errors_json(r.confident, frames, median_scaling);
  out["confident_entropy"] = errors_json(r.confident_entropy, frames, median_scaling);
  out["groups"] = groups_json(r.groups, median_scaling);
  io::Json& uncertainty = out["group_uncertainty"] = io::Json::object();
  for (const auto& [group, g] : r.group_uncertainty) {
    uncertainty[group] = {{"log_var", g.log_var}, {"entropy", g.entropy}, {"frames", g.frames}};
  }
  out["ause"] = metric_values_json(r.sparsification.ause);
  out["ause_entropy"] = metric_values_json(r.sparsification_entropy.ause);
  out["sparsification_skipped"] = r.sparsification_skipped;
  out["sparsification"] = {{"uncertainty", sparsification_json(r.sparsification)},
                           {"entropy", sparsification_json(r.sparsification_entropy)}};
  return out;
}

}  // namespace fd::eval
