#include "fusiondepth/eval/depth_stream.h"

#include <algorithm>
#include <cstdio>
#include <deque>
#include <optional>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"

namespace fd::eval {

namespace {

FrameDepth scaled(FrameDepth out, double scale) {
  out.depth = out.depth * scale;
  if (out.inv_std.defined()) out.inv_std = out.inv_std / scale;
  out.scale = scale;
  return out;
}

}  // namespace

FrameDepth fused_frame_depth(const Fuser::Pass& pass) {
  FrameDepth d;
  d.depth = pass.fused.depth[0][0].cpu();
  d.inv_std = pass.fused.sigma[0][0].cpu();
  d.refined = pass.fused.refined[0][0].cpu();
  d.scale = pass.fused.scale[0].item<double>();
  d.fused = true;
  return d;
}

FrameDepth mono_frame_depth(const std::pair<torch::Tensor, torch::Tensor>& estimate) {
  FrameDepth d;
  d.depth = estimate.first[0][0].cpu();
  if (estimate.second.defined()) d.inv_std = estimate.second[0][0].cpu();
  return d;
}

DepthStreamStats stream_depths(data::FrameSource& source, Fuser& fuser, bool fused, const FrameDepthCallback& on_frame) {
  const auto& o = fuser.options();
  if (fused) {
    FD_CHECK_ARG(fuser.has_mvs(), "the fused depth of ", source.description(), " needs the MVSNet (fusion.mvs_checkpoint)");
    FD_CHECK_ARG(source.has_intrinsics(), "the fused depth of ", source.description(),
                 " needs intrinsics (a calib file with a P2 row, or a sequence's calib.txt)");
    FD_CHECK_ARG(source.has_poses(), "the fused depth of ", source.description(),
                 " needs camera poses (a KITTI poses file, one 3x4 world_from_cam0 line per frame)");
  }
  const torch::Device device = fuser.device();
  const int64_t stride = o.eval.frame_stride;

  // Window of frame offsets around a target: the view sets' (fused) or just the frame (mono).
  std::vector<int> ids{0};
  if (fused) {
    for (int off : o.fusion.offsets()) ids.push_back(off);
  }
  const int lo = *std::min_element(ids.begin(), ids.end());
  const int hi = *std::max_element(ids.begin(), ids.end());
  const bool align = fused && o.align_scale();

  core::ProgressOptions po;
  po.unit = "frames";
  const auto hint = source.size_hint();
  core::Progress progress(fused ? "infer fused" : "infer mono", hint > 0 ? hint : 0, po);
  DepthStreamStats stats;
  stats.latency_frames = hi;

  std::deque<data::Frame> window;  // consecutive frames, indices window.front().index ..
  int64_t newest = -1;
  auto frame_at = [&](int64_t index) -> const data::Frame& {
    return window.at(static_cast<size_t>(index - window.front().index));
  };
  auto hand_over = [&](const data::Frame& f, const FrameDepth& d) {
    on_frame(f, d);
    ++stats.frames;
  };

  // Frames waiting for a scale: with alignment, the first frames (no full window) until a fused
  // frame with inlier observations gives one. At most -lo of them; they hold their own frame.
  struct Pending {
    data::Frame frame;
    FrameDepth depth;
  };
  std::vector<Pending> pending;
  std::optional<double> last_scale;
  auto flush_pending = [&](double scale) {
    for (auto& p : pending) hand_over(p.frame, scaled(p.depth, scale));
    pending.clear();
  };

  // With alignment, a frame without inlier observations of its own (an edge frame, or a fused frame
  // whose check kept nothing: its depth is then the unaligned prior) takes the scale of the nearest
  // frame that had some: the last one, or the next one (it waits; outputs stay in order).
  constexpr size_t kMaxPending = 64;
  auto hand_over_or_defer = [&](const data::Frame& f, const FrameDepth& d) {
    if (last_scale) {
      hand_over(f, scaled(d, *last_scale));
      return;
    }
    pending.push_back({f, d});
    if (pending.size() >= kMaxPending) {
      std::fprintf(stderr, "infer: no inlier observation to align the scale in the first %zu frames; writing them "
                   "at the DepthNet's own scale\n", pending.size());
      last_scale = 1.0;
      flush_pending(1.0);
    }
  };

  auto process = [&](int64_t t) {
    if (t % stride != 0) return;
    const auto t0 = FuserClock::now();
    const bool full = fused && t + lo >= 0 && t + hi <= newest;
    FrameDepth out;
    if (full) {
      data::Sample s;
      s.frame_ids = ids;
      s.K = source.K();
      for (int id : ids) {
        const auto& f = frame_at(t + id);
        s.images.push_back(f.image);
        s.poses.push_back(f.pose);
      }
      s.sequence = "stream";
      s.frame = static_cast<int>(t);
      const auto batch = data::collate({s}).to(device);
      out = fused_frame_depth(fuser.run(batch));
      ++stats.fused_frames;
    } else {
      out = mono_frame_depth(fuser.mono(frame_at(t).image.unsqueeze(0).to(device)));
    }
    out.seconds = seconds_since(t0);
    if (!align) {
      hand_over(frame_at(t), out);
    } else if (out.refined.defined() && out.refined.any().item<bool>()) {
      last_scale = out.scale;
      flush_pending(out.scale);
      hand_over(frame_at(t), out);
    } else {
      hand_over_or_defer(frame_at(t), out);
    }
  };

  int64_t next_target = 0;
  data::Frame frame;
  while (source.next(frame)) {
    newest = frame.index;
    if (newest == 0 && frame.pose.defined()) stats.first_pose = frame.pose.clone();
    window.push_back(std::move(frame));
    frame = data::Frame();
    while (next_target + hi <= newest) process(next_target++);
    while (!window.empty() && window.front().index < next_target + lo) window.pop_front();
    progress.step();
  }
  FD_CHECK_FILE(newest >= 0, "no frame in ", source.description());
  while (next_target <= newest) process(next_target++);
  if (!pending.empty()) {
    std::fprintf(stderr, "infer: no frame had inlier observations to align the scale; %zu frame(s) written "
                 "at the DepthNet's own scale\n", pending.size());
    flush_pending(1.0);
  }
  progress.finish();
  return stats;
}

}  // namespace fd::eval
