// Streaming inference (`fusiondepth infer`): frames from a FrameSource (image folder, KITTI
// sequence, video) in order; each output is written as soon as the frame's window of neighbours
// has been read, so the first depth maps appear after a few frames and memory stays bounded by the
// window, however long the input.
//
// Per frame, into out_dir (NAME = the image's stem, or NNNNNN for a video):
//   NAME.png / NAME.npy           depth at the source frame's size (16-bit PNG: metres * 256; NPY:
//                                 float32 metres)
//   NAME_std.png / NAME_std.npy   its standard deviation in metres, sigma_z / z^2 (first order from
//                                 the inverse-depth std sigma_z; absent without uncertainty head)
//   NAME_preview.png              input | depth | relative uncertainty (colour maps), side by side,
//                                 labelled, with colour bars under them (io::PreviewSheet)
//   frames.csv                    index, name, fused (0/1), refined fraction, scale, seconds
//   fused_points.ply, fused_points_view.png   (fused --ply) the map and a rendered view of it
// and optionally the previews as a video, and (fused) the refined points of all frames as one
// coloured PLY point cloud, averaged on a voxel grid.
#pragma once

#include <cstdint>
#include <string>

#include "fusiondepth/data/frame_source.h"
#include "fusiondepth/eval/fusion_eval.h"
#include "fusiondepth/io/ply.h"

namespace fd::geometry {
class VoxelGrid;
}

namespace fd::eval {

struct StreamInferOptions {
  std::string mode = "mono";     // "mono": the DepthNet alone; "fused": DepthNet + MVSNet + filter
  // The model: mono uses depth, depth_checkpoint and device; fused uses all of it (fusion.view_sets
  // decide the window), eval.frame_stride (every n-th frame written) and eval.max_depth (points).
  FusedEvalOptions model;
  std::string format = "png";    // "png" or "npy"
  bool previews = true;          // NAME_preview.png
  std::string preview_video;     // "" = none; else this Motion-JPEG AVI of the previews
  double video_fps = 10.0;
  bool ply = false;              // fused: out_dir/fused_points.ply
  double voxel_size = 0.05;      // metres; one averaged point per occupied voxel
  int ply_stride = 1;            // every n-th written frame into the cloud

  void Check() const;
};

struct StreamInferResult {
  int64_t frames = 0;            // frames written
  int64_t fused_frames = 0;      // of which with a full window (fused); the others: DepthNet depth
  int64_t ply_points = 0;        // points in the PLY (voxels)
  int64_t ply_input_points = 0;  // refined points that went into the voxel grid
  double seconds_per_frame = 0;  // compute per written frame (networks + fusion + writing)
  double latency_frames = 0;     // frames read ahead before a frame's output is written (window)
  torch::Tensor first_pose;      // [4,4] world_from_cam of the first frame (undefined without poses)
};

// Writes out_dir/fused_points.ply and, when it has points, out_dir/fused_points_view.png: the
// cloud rendered from behind and above the camera of `first_pose` (io/point_render.h).
void write_point_cloud(const std::string& out_dir, const io::PointCloud& cloud, const torch::Tensor& first_pose);

// Throws when the source cannot feed the mode: fused needs intrinsics and poses.
void check_stream_source(const data::FrameSource& source, const StreamInferOptions& options);

// Frames without their full window of neighbours (the first and last few of a sequence in fused
// mode) get the DepthNet's depth; frames.csv marks them fused = 0. When the fusion aligns scale
// (PoseNet depth), a frame without inlier observations of its own takes the scale of the nearest
// frame that had some (the previous one, or the next one: it waits, at most 64 frames, so outputs
// stay in order). With `cloud` given, fused points go into it (and no PLY
// is written here): several inputs into one map.
StreamInferResult infer_stream(data::FrameSource& source, const std::string& out_dir,
                               const StreamInferOptions& options, geometry::VoxelGrid* cloud = nullptr);

}  // namespace fd::eval
