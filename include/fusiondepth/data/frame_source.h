// Frames in order from a folder of images, a KITTI-layout sequence folder or a video file, for
// streaming inference: each frame is read when asked for, so a long video never sits in memory.
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>

#include "fusiondepth/io/image.h"

namespace fd::data {

struct FrameSourceOptions {
  // A folder of .png/.jpg images (sorted by name), a sequence folder ROOT/sequences/SS (with
  // image_2/; calib.txt and ROOT/poses/SS.txt are used when present), or a video file.
  std::string input;
  // KITTI calib.txt (row P2 gives K, and with P0 the cam0 -> cam2 offset of the poses). Default:
  // the sequence's calib.txt; none for a folder or a video.
  std::string calib;
  // KITTI poses file: one 3x4 world_from_cam0 row-major matrix per frame. Default: the sequence's
  // ROOT/poses/SS.txt when it exists.
  std::string poses;
  int height = 192, width = 640;      // network resolution: frames are resized, K is scaled
  std::string intrinsics = "calib";   // "calib" or "monodepth2" (Monodepth2's fixed KITTI K)
};

struct Frame {
  int64_t index = 0;      // position in the stream, from 0
  std::string name;       // output stem: the image's file stem, or NNNNNN for a video
  torch::Tensor image;    // [3,H,W] float32 RGB in [0,1] at the network resolution
  io::ImageSize native;   // the source frame's size
  torch::Tensor pose;     // [4,4] float64 world_from_cam (camera 2); undefined without poses
};

class FrameSource;
std::unique_ptr<FrameSource> open_frame_source(const FrameSourceOptions& options);

class FrameSource {
 public:
  virtual ~FrameSource() = default;
  // The next frame; false at the end. Throws FileError naming the file for a bad frame.
  virtual bool next(Frame& frame) = 0;
  // Number of frames if known in advance (-1 otherwise: a video that does not say).
  virtual int64_t size_hint() const = 0;
  // "video", "images" or "sequence".
  virtual std::string kind() const = 0;
  // [4,4] float32 intrinsics at the network resolution; undefined without calibration.
  const torch::Tensor& K() const { return K_; }
  bool has_poses() const { return poses_.defined(); }
  // K will be known once the first frame is read: a calib file, or Monodepth2's fixed K.
  bool has_intrinsics() const { return calib_K_.defined() || options_.intrinsics == "monodepth2"; }
  const std::string& description() const { return description_; }

 protected:
  friend std::unique_ptr<FrameSource> open_frame_source(const FrameSourceOptions& options);
  // Called by the sources once the native size is known (before the first frame is returned).
  void set_calibration(int native_width, int native_height);
  torch::Tensor pose_of(int64_t index) const;  // checks the poses file covers the frame

  FrameSourceOptions options_;
  torch::Tensor K_;
  torch::Tensor poses_;           // [N,4,4] float64 world_from_cam2
  torch::Tensor calib_K_;         // [4,4] float32 at the native size, undefined without calib
  std::string description_;
};

// Opens the input the options name (a video by its extension: .avi .mp4 .mkv .mov ...).
// Throws FileError naming what is missing (the input, the calib, the poses file) or wrong.
std::unique_ptr<FrameSource> open_frame_source(const FrameSourceOptions& options);

}  // namespace fd::data
