#include "fusiondepth/fusion/fusion.h"

#include <torch/torch.h>

#include <algorithm>
#include <limits>
#include <map>
#include <set>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/cas_mvsnet.h"

namespace fd::fusion {

namespace {

std::vector<int> without(std::vector<int> set, int offset) {
  set.erase(std::remove(set.begin(), set.end(), offset), set.end());
  return set;
}

// The runs of one view set: (0; S) first, then (s; {0} + S \ {s}) per s in the set's order.
std::vector<MvsRun> set_runs(const std::vector<int>& set) {
  std::vector<MvsRun> runs{make_run(0, set)};
  for (int s : set) {
    auto others = without(set, s);
    others.push_back(0);
    runs.push_back(make_run(s, others));
  }
  return runs;
}

// Where a and b (both positive: depths or inverse depths) are within a factor k of each other,
// either way: b / k <= a <= k b.
torch::Tensor within_factor(const torch::Tensor& a, const torch::Tensor& b, double k) {
  return (a * k >= b) & (a <= b * k);
}

}  // namespace

MvsRun make_run(int ref, std::vector<int> sources) {
  std::sort(sources.begin(), sources.end());
  return MvsRun{ref, std::move(sources)};
}

std::vector<MvsRun> schedule_runs(const std::vector<std::vector<int>>& view_sets) {
  std::vector<MvsRun> runs;
  for (const auto& set : view_sets) {
    for (auto& run : set_runs(set)) {
      if (std::find(runs.begin(), runs.end(), run) == runs.end()) runs.push_back(run);
    }
  }
  return runs;
}

size_t run_index(const std::vector<MvsRun>& runs, const MvsRun& run) {
  const auto it = std::find(runs.begin(), runs.end(), run);
  FD_CHECK(it != runs.end(), "run_index: the schedule has no MVS run with reference ", run.ref);
  return static_cast<size_t>(it - runs.begin());
}

std::vector<torch::Tensor> run_mvs(nets::CascadeMvsNetImpl& net, const data::Batch& batch,
                                   const std::vector<MvsRun>& runs, int max_batch,
                                   std::vector<torch::Tensor>* log_vars) {
  FD_CHECK_ARG(max_batch >= 1, "run_mvs: max_batch must be >= 1");
  FD_CHECK_ARG(!batch.poses.empty(), "the fusion needs poses: the dataset has no poses file");
  torch::NoGradGuard no_grad;
  const int64_t b = batch.size();
  std::vector<torch::Tensor> depths(runs.size()), uncertainties(runs.size());
  // The feature pyramid of every frame the runs see, once (the paper's 12 runs see 5 frames):
  // row slot * b + sample, slot the frame's place in `frames`.
  std::vector<int> frames;
  for (const auto& run : runs) {
    for (int f : run.sources) frames.push_back(f);
    frames.push_back(run.ref);
  }
  std::sort(frames.begin(), frames.end());
  frames.erase(std::unique(frames.begin(), frames.end()), frames.end());
  std::map<int, int64_t> slot;
  std::vector<torch::Tensor> images;
  for (int f : frames) {
    slot[f] = static_cast<int64_t>(images.size());
    images.push_back(batch.image(f));
  }
  const auto pyramid = net.features(torch::cat(images, 0));
  const int64_t height = batch.image(frames[0]).size(2), width = batch.image(frames[0]).size(3);
  // Runs with the same number of sources share forwards; each forward stacks (run, sample) pairs:
  // pair k * b + i is run ids[k] on sample i.
  std::map<size_t, std::vector<size_t>> by_count;
  for (size_t r = 0; r < runs.size(); ++r) by_count[runs[r].sources.size()].push_back(r);
  for (const auto& [count, ids] : by_count) {
    std::vector<torch::Tensor> Ks;
    std::vector<std::vector<torch::Tensor>> poses(count);
    for (size_t r : ids) {
      const auto& run = runs[r];
      Ks.push_back(batch.K);
      const auto& world_from_ref = batch.poses[batch.slot(run.ref)];
      for (size_t i = 0; i < count; ++i) {
        poses[i].push_back(geometry::relative_pose(batch.poses[batch.slot(run.sources[i])], world_from_ref)
                               .to(torch::kFloat32));
      }
    }
    const auto K_all = torch::cat(Ks, 0);
    std::vector<torch::Tensor> pose_all;
    for (size_t i = 0; i < count; ++i) pose_all.push_back(torch::cat(poses[i], 0));
    const int64_t n = K_all.size(0);
    std::vector<torch::Tensor> out, out_log_var;
    for (int64_t start = 0; start < n; start += max_batch) {
      const int64_t len = std::min<int64_t>(max_batch, n - start);
      // The pyramid rows of view v (0 = reference) of every pair of the chunk, view after view.
      std::vector<int64_t> rows;
      for (size_t v = 0; v <= count; ++v) {
        for (int64_t p = start; p < start + len; ++p) {
          const auto& run = runs[ids[static_cast<size_t>(p / b)]];
          const int frame = v == 0 ? run.ref : run.sources[v - 1];
          rows.push_back(slot.at(frame) * b + p % b);
        }
      }
      const auto index = torch::tensor(rows, torch::kInt64).to(pyramid[0].device());
      std::vector<torch::Tensor> views;
      for (const auto& level : pyramid) views.push_back(level.index_select(0, index));
      std::vector<torch::Tensor> p;
      for (size_t i = 0; i < count; ++i) p.push_back(pose_all[i].narrow(0, start, len));
      const auto last = net.forward_features(views, height, width, K_all.narrow(0, start, len), p).stages.back();
      out.push_back(last.depth);
      out_log_var.push_back(last.log_var);
    }
    const auto all = torch::cat(out, 0);
    const auto all_log_var = out_log_var[0].defined() ? torch::cat(out_log_var, 0) : torch::Tensor();
    for (size_t k = 0; k < ids.size(); ++k) {
      depths[ids[k]] = all.narrow(0, static_cast<int64_t>(k) * b, b);
      if (all_log_var.defined()) uncertainties[ids[k]] = all_log_var.narrow(0, static_cast<int64_t>(k) * b, b);
    }
  }
  if (log_vars != nullptr) *log_vars = std::move(uncertainties);
  return depths;
}

std::vector<Observation> observe(const data::Batch& batch, const std::vector<MvsRun>& runs,
                                 const std::vector<torch::Tensor>& run_depths, const FusionOptions& options,
                                 const std::vector<torch::Tensor>& run_log_vars) {
  FD_CHECK_ARG(run_depths.size() == runs.size(), "observe: ", runs.size(), " runs but ", run_depths.size(), " depths");
  const double beta = options.consistency.uncertainty_weight;
  if (beta > 0) {
    FD_CHECK_ARG(run_log_vars.size() == runs.size() &&
                     std::all_of(run_log_vars.begin(), run_log_vars.end(), [](const auto& u) { return u.defined(); }),
                 "fusion.consistency.uncertainty_weight > 0 needs the MVSNet's log-variance of every run "
                 "(model.mvs.uncertainty: true)");
  }
  std::vector<Observation> out;
  std::vector<torch::Tensor> log_var_t;
  const auto& world_from_t = batch.poses[batch.slot(0)];
  for (const auto& set : options.view_sets) {
    const size_t t_run = run_index(runs, make_run(0, set));
    const auto& depth_t = run_depths[t_run];
    if (beta > 0) log_var_t.push_back(run_log_vars[t_run]);
    std::vector<torch::Tensor> depth_s, s_from_t;
    for (int s : set) {
      auto others = without(set, s);
      others.push_back(0);
      depth_s.push_back(run_depths[run_index(runs, make_run(s, others))]);
      s_from_t.push_back(geometry::relative_pose(batch.poses[batch.slot(s)], world_from_t).to(torch::kFloat32));
    }
    out.push_back(check_consistency(depth_t, depth_s, batch.K, batch.inv_K, s_from_t, options.consistency));
  }
  if (options.consistency.spread_weight > 0) add_view_set_spread(out, options.consistency.spread_weight);
  if (beta > 0) scale_by_mvs_uncertainty(out, log_var_t, beta);
  return out;
}

void scale_by_mvs_uncertainty(std::vector<Observation>& observations, const std::vector<torch::Tensor>& log_vars,
                              double weight) {
  FD_CHECK_ARG(weight >= 0 && std::isfinite(weight), "scale_by_mvs_uncertainty: weight must be >= 0, got ", weight);
  FD_CHECK_ARG(log_vars.size() == observations.size(), "scale_by_mvs_uncertainty: ", observations.size(),
               " observations but ", log_vars.size(), " log-variances");
  if (weight == 0) return;
  torch::NoGradGuard no_grad;
  for (size_t v = 0; v < observations.size(); ++v) {
    auto& o = observations[v];
    const auto& u = log_vars[v];
    FD_CHECK_ARG(u.defined() && u.sizes() == o.tau2.sizes(), "scale_by_mvs_uncertainty: log-variance ", v,
                 " must be ", o.tau2.sizes(), ", got ", u.defined() ? u.sizes() : c10::IntArrayRef{});
    auto median = torch::zeros({o.tau2.size(0), 1, 1, 1}, u.options());
    for (int64_t i = 0; i < o.tau2.size(0); ++i) {
      const auto seen = u[i].masked_select(o.valid[i]);
      if (seen.numel() > 0) median[i] = seen.median();
    }
    const auto factor = (weight * (u - median)).clamp(-30.0, 30.0).exp().to(o.tau2.dtype());
    o.tau2 = torch::where(o.valid, o.tau2 * factor, o.tau2);
  }
}

void add_view_set_spread(std::vector<Observation>& observations, double weight) {
  FD_CHECK_ARG(weight >= 0, "add_view_set_spread: weight must be >= 0, got ", weight);
  if (observations.size() < 2 || weight == 0) return;
  torch::NoGradGuard no_grad;
  std::vector<torch::Tensor> xs, valid;
  for (const auto& o : observations) {
    xs.push_back(o.inv_depth);
    valid.push_back(o.valid);
  }
  const auto v = torch::stack(valid, 0);                                                // [V,B,1,H,W]
  const auto x = torch::where(v, torch::stack(xs, 0), std::numeric_limits<double>::infinity());
  const auto sorted = std::get<0>(x.sort(0));                                           // valid first
  const auto n = v.sum(0, /*keepdim=*/true);                                            // [1,B,1,H,W]
  const auto lo = torch::div((n - 1).clamp_min(0), 2, "floor");
  const auto hi = torch::div(n, 2, "floor").clamp_max(static_cast<int64_t>(observations.size()) - 1);
  const auto median = 0.5 * (sorted.gather(0, lo) + sorted.gather(0, hi)).squeeze(0);  // [B,1,H,W]
  for (auto& o : observations) {
    const auto add = weight * (o.inv_depth - median).square();
    o.tau2 = torch::where(o.valid & (n.squeeze(0) >= 2), o.tau2 + add, o.tau2);
  }
}

std::vector<Observation> mvs_observations(nets::CascadeMvsNetImpl& net, const data::Batch& batch,
                                          const FusionOptions& options) {
  const auto runs = schedule_runs(options.view_sets);
  std::vector<torch::Tensor> log_vars;
  const auto depths = run_mvs(net, batch, runs, options.mvs_batch, &log_vars);
  return observe(batch, runs, depths, options, log_vars);
}

torch::Tensor reprojection_error(const data::Batch& views, const torch::Tensor& depth, double alpha) {
  FD_CHECK_ARG(!views.poses.empty(), "reprojection_error: the frames have no poses");
  FD_CHECK_ARG(views.frame_ids.size() >= 2, "reprojection_error: the frames need a source besides the target");
  torch::NoGradGuard no_grad;
  const auto& target = views.image(0);
  torch::Tensor best;
  for (int f : views.frame_ids) {
    if (f == 0) continue;
    const auto warped = geometry::warp_to_target(views.image(f), depth.to(target.dtype()), views.inv_K, views.K,
                                                 views.src_from_tgt(f));
    const auto e = losses::photometric_error(warped.image, target, alpha);
    best = best.defined() ? torch::minimum(best, e) : e;
  }
  return best;
}

FusionResult fuse(const torch::Tensor& mono_depth, const torch::Tensor& mono_inv_std,
                  const std::vector<Observation>& observations, const DepthFilterOptions& options,
                  bool align_scale, const data::Batch* views) {
  torch::NoGradGuard no_grad;
  FD_CHECK_ARG(mono_depth.defined() && mono_depth.dim() == 4 && mono_depth.size(1) == 1,
               "fuse: mono_depth must be [B,1,H,W]");
  FD_CHECK_ARG(!options.photometric_gate || views != nullptr,
               "fusion.filter.photometric_gate needs the frames of the observations (fuse's views)");
  const int64_t b = mono_depth.size(0);
  FusionResult r;
  r.scale = torch::ones({b}, mono_depth.options());
  r.aligned = torch::zeros({b}, torch::kBool);
  if (align_scale) {
    // Per image: median of D_mvs / D_mono = (1/x) / D_mono over every observation.
    for (int64_t i = 0; i < b; ++i) {
      std::vector<torch::Tensor> ratios;
      for (const auto& o : observations) {
        const auto v = o.valid[i];
        if (!v.any().item<bool>()) continue;
        ratios.push_back((1.0 / o.inv_depth[i].masked_select(v)) / mono_depth[i].masked_select(v));
      }
      if (ratios.empty()) continue;
      auto all = std::get<0>(torch::cat(ratios).sort());
      const int64_t n = all.size(0);
      const double med = n % 2 ? all[n / 2].item<double>()
                               : 0.5 * (all[n / 2 - 1].item<double>() + all[n / 2].item<double>());
      r.scale[i] = med;
      r.aligned[i] = true;
    }
  }
  const auto s = r.scale.view({b, 1, 1, 1});
  r.prior_depth = mono_depth * s;
  r.prior_sigma = mono_inv_std / s;
  r.state = init_depth_filter(r.prior_depth, r.prior_sigma, options);
  r.num_updates = torch::zeros_like(mono_depth, mono_depth.options().dtype(torch::kLong));
  const double k = options.max_depth_ratio;
  const auto mu0 = r.state.mu.clone();  // the prior: the gate's and the disagreement's reference
  const bool gaussian = options.reported_sigma == "gaussian";
  torch::Tensor precision;  // "gaussian": 1 / sigma0^2 (unfloored) + the taken observations' 1 / tau^2
  if (gaussian) precision = 1.0 / r.prior_sigma.square().clamp_min(1e-24);
  torch::Tensor prior_error;
  if (options.photometric_gate) prior_error = reprojection_error(*views, r.prior_depth);
  for (const auto& o : observations) {
    auto used = o.valid;
    if (k > 0) used = used & within_factor(o.inv_depth, mu0, k);
    if (options.photometric_gate) {
      const auto depth = torch::where(used, 1.0 / o.inv_depth.clamp_min(options.min_inv_depth), r.prior_depth);
      used = used & (reprojection_error(*views, depth) <= prior_error + options.photometric_margin);
    }
    const auto updated = update_depth_filter_masked(r.state, o.inv_depth, o.tau2, used);
    if (gaussian) precision = precision + torch::where(updated, 1.0 / o.tau2, torch::zeros_like(o.tau2));
    r.num_updates = r.num_updates + updated.to(torch::kLong);
    const int64_t n = used.sum().item<int64_t>();
    r.inliers.push_back(n);
    r.gated.push_back(k > 0 || options.photometric_gate ? o.valid.sum().item<int64_t>() - n : 0);
    r.used.push_back(used);
  }
  r.refined = r.num_updates > 0;
  r.depth = 1.0 / r.state.mu.clamp_min(options.min_inv_depth);
  const double c = options.disagreement_weight;
  const auto variance = gaussian ? (1.0 / precision).to(r.state.sigma2.dtype()) : r.state.sigma2;
  r.sigma = c > 0 ? (variance + c * (r.state.mu - mu0).square()).sqrt() : variance.sqrt();
  return r;
}

torch::Tensor nll_mask(const FusionResult& fused, double max_depth_ratio) {
  FD_CHECK_ARG(fused.refined.defined(), "nll_mask: the fusion result has no refined mask");
  FD_CHECK_ARG(max_depth_ratio == 0 || max_depth_ratio > 1, "nll_mask: max_depth_ratio must be 0 (off) or > 1, got ",
               max_depth_ratio);
  if (max_depth_ratio == 0) return fused.refined;
  return fused.refined & within_factor(fused.depth, fused.prior_depth, max_depth_ratio);
}

torch::Tensor pack_observations(const std::vector<Observation>& observations) {
  std::vector<torch::Tensor> parts;
  for (const auto& o : observations) {
    parts.push_back(o.inv_depth);
    parts.push_back(o.tau2);
    parts.push_back(o.valid.to(o.inv_depth.dtype()));
  }
  return torch::cat(parts, 1);
}

std::vector<Observation> unpack_observations(const torch::Tensor& packed) {
  FD_CHECK_ARG(packed.dim() == 4 && packed.size(1) % 3 == 0, "unpack_observations: expected [B,3V,H,W], got ",
               packed.sizes());
  std::vector<Observation> out;
  for (int64_t v = 0; v < packed.size(1) / 3; ++v) {
    Observation o;
    o.inv_depth = packed.slice(1, 3 * v, 3 * v + 1);
    o.tau2 = packed.slice(1, 3 * v + 1, 3 * v + 2);
    o.valid = packed.slice(1, 3 * v + 2, 3 * v + 3) > 0.5;
    out.push_back(o);
  }
  return out;
}

}  // namespace fd::fusion
