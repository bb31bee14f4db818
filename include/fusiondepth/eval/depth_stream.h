// The depth of every frame of a FrameSource, in order, each handed over as soon as the frame's
// window of neighbours has been read: the core of `fusiondepth infer` (eval/stream_infer.h) and of
// fd::DepthEstimator::stream. Memory stays bounded by the window, however long the input.
#pragma once

#include <torch/torch.h>

#include <cstdint>
#include <functional>

#include "fusiondepth/data/frame_source.h"
#include "fusiondepth/eval/fuser.h"

namespace fd::eval {

// One frame's depth at the network resolution, on the CPU.
struct FrameDepth {
  torch::Tensor depth;    // [H,W] metres
  torch::Tensor inv_std;  // [H,W] inverse-depth std (1/m), or undefined (no uncertainty head)
  torch::Tensor refined;  // [H,W] bool: pixels with at least one inlier observation (fused), or undefined
  double scale = 1.0;     // the DepthNet's alignment to the poses' scale (aligned fusion), else 1
  bool fused = false;     // false: the DepthNet's depth (mono mode, or no full window)
  double seconds = 0;     // compute time of this frame (networks + fusion)
};

// Sample 0 of a fused pass, or of Fuser::mono's (depth, inverse-depth std), as a FrameDepth on
// the CPU (seconds not set).
FrameDepth fused_frame_depth(const Fuser::Pass& pass);
FrameDepth mono_frame_depth(const std::pair<torch::Tensor, torch::Tensor>& estimate);

using FrameDepthCallback = std::function<void(const data::Frame& frame, const FrameDepth& depth)>;

struct DepthStreamStats {
  int64_t frames = 0;          // frames handed over (every eval.frame_stride-th)
  int64_t fused_frames = 0;    // of which fused (a full window)
  double latency_frames = 0;   // frames read ahead before a frame is handed over
  torch::Tensor first_pose;    // [4,4] world_from_cam of the first frame (undefined without poses)
};

// Reads `source` to its end and calls on_frame for every fuser.options().eval.frame_stride-th
// frame, in order. fused (needs fuser.has_mvs(), intrinsics and poses): frames without their full
// window of neighbours (fusion.view_sets: the first and last few) get the DepthNet's depth. When
// the fusion aligns scale (PoseNet depth), a frame without inlier observations of its own takes
// the scale of the nearest frame that had some (the previous one, or the next one: it waits, at
// most 64 frames, so frames stay in order). Throws when the source cannot feed the mode.
DepthStreamStats stream_depths(data::FrameSource& source, Fuser& fuser, bool fused, const FrameDepthCallback& on_frame);

}  // namespace fd::eval
