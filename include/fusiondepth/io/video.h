// Video files <-> frames, through OpenCV's VideoCapture / VideoWriter (every container and codec
// the installed OpenCV reads; Motion-JPEG in AVI is built into OpenCV and always works).
#pragma once

#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>

#include "fusiondepth/io/image.h"

namespace fd::io {

// True for the file extensions infer treats as video (.avi .mp4 .mkv .mov .webm .mpg .mpeg .m4v).
bool is_video_path(const std::string& path);

class VideoReader {
 public:
  // Throws FileError naming the path when the file is missing or OpenCV cannot decode it.
  explicit VideoReader(const std::string& path);
  ~VideoReader();
  VideoReader(const VideoReader&) = delete;
  VideoReader& operator=(const VideoReader&) = delete;

  // Next frame as float32 [3,H,W] RGB in [0,1] (resized as read_rgb does when height, width > 0);
  // false at the end of the stream. `native` receives the frame's own size.
  bool read(torch::Tensor& rgb, int height = 0, int width = 0, ImageSize* native = nullptr);
  int64_t frame_count() const;  // what the container says (0 when unknown; may be approximate)
  double fps() const;           // 0 when unknown
  ImageSize size() const;       // frame size the container declares

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_;
};

class VideoWriter {
 public:
  // Motion-JPEG (quality 95) in an AVI container at `fps`. The first frame fixes the size.
  VideoWriter(const std::string& path, double fps);
  ~VideoWriter();
  VideoWriter(const VideoWriter&) = delete;
  VideoWriter& operator=(const VideoWriter&) = delete;

  // rgb: [3,H,W] float in [0,1]. Throws when the size differs from the first frame's.
  void write(const torch::Tensor& rgb);
  // Finishes the file (also done by the destructor). Throws FileError when nothing was written
  // or the file is missing afterwards.
  void close();
  int64_t frames() const { return frames_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  std::string path_;
  double fps_;
  int64_t frames_ = 0;
};

}  // namespace fd::io
