#include "fusiondepth/io/video.h"

#include <torch/torch.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <opencv2/core/utils/logger.hpp>
#include <opencv2/videoio.hpp>

#include "fusiondepth/core/check.h"
#include "mat.h"

namespace fd::io {

namespace fs = std::filesystem;

bool is_video_path(const std::string& path) {
  auto ext = fs::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
  for (const char* v : {".avi", ".mp4", ".mkv", ".mov", ".webm", ".mpg", ".mpeg", ".m4v"}) {
    if (ext == v) return true;
  }
  return false;
}

struct VideoReader::Impl {
  cv::VideoCapture capture;
};

VideoReader::VideoReader(const std::string& path) : impl_(std::make_unique<Impl>()), path_(path) {
  FD_CHECK_FILE(fs::is_regular_file(path), "video file not found: ", path);
  // FFmpeg first, then OpenCV's own Motion-JPEG reader; not GStreamer or the image-sequence
  // backend, whose failures print several lines of their own. OpenCV's log is silenced while
  // probing so that a bad file gives our one line.
  const auto level = cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
  bool opened = false;
  for (int api : {cv::CAP_FFMPEG, cv::CAP_OPENCV_MJPEG}) {
    try {
      opened = impl_->capture.open(path, api) && impl_->capture.isOpened();
    } catch (const cv::Exception&) {
      opened = false;
    }
    if (opened) break;
  }
  cv::utils::logging::setLogLevel(level);
  FD_CHECK_FILE(opened, "cannot open the video ", path, " (neither FFmpeg nor OpenCV's Motion-JPEG reader decodes it)");
}

VideoReader::~VideoReader() = default;

bool VideoReader::read(torch::Tensor& rgb, int height, int width, ImageSize* native) {
  cv::Mat bgr;
  if (!impl_->capture.read(bgr) || bgr.empty()) return false;
  FD_CHECK_FILE(bgr.depth() == CV_8U && bgr.channels() == 3, "video ", path_,
                ": expected 8-bit colour frames, got ", bgr.channels(), " channel(s)");
  if (native != nullptr) *native = {bgr.cols, bgr.rows};
  rgb = detail::bgr_to_rgb_tensor(bgr, height, width);
  return true;
}

int64_t VideoReader::frame_count() const {
  const double n = impl_->capture.get(cv::CAP_PROP_FRAME_COUNT);
  return n > 0 ? static_cast<int64_t>(n + 0.5) : 0;
}

double VideoReader::fps() const {
  const double f = impl_->capture.get(cv::CAP_PROP_FPS);
  return f > 0 ? f : 0.0;
}

ImageSize VideoReader::size() const {
  return {static_cast<int>(impl_->capture.get(cv::CAP_PROP_FRAME_WIDTH)),
          static_cast<int>(impl_->capture.get(cv::CAP_PROP_FRAME_HEIGHT))};
}

struct VideoWriter::Impl {
  cv::VideoWriter writer;
  cv::Size size;
};

VideoWriter::VideoWriter(const std::string& path, double fps)
    : impl_(std::make_unique<Impl>()), path_(path), fps_(fps) {
  FD_CHECK_ARG(fps > 0, "video ", path, ": frame rate must be positive, got ", fps);
  const auto parent = fs::path(path).parent_path();
  FD_CHECK_FILE(parent.empty() || fs::is_directory(parent), "cannot write the video ", path,
                ": no folder ", parent.string());
}

VideoWriter::~VideoWriter() {
  try {
    if (impl_->writer.isOpened()) impl_->writer.release();
  } catch (...) {
  }
}

void VideoWriter::write(const torch::Tensor& rgb) {
  const cv::Mat bgr = detail::rgb_tensor_to_bgr(rgb);
  if (!impl_->writer.isOpened()) {
    impl_->size = bgr.size();
    // The built-in Motion-JPEG writer: no codec library involved, readable everywhere.
    const bool ok = impl_->writer.open(path_, cv::CAP_OPENCV_MJPEG, cv::VideoWriter::fourcc('M', 'J', 'P', 'G'),
                                       fps_, impl_->size, {cv::VIDEOWRITER_PROP_QUALITY, 95});
    FD_CHECK_FILE(ok && impl_->writer.isOpened(), "cannot write the video ", path_);
  }
  FD_CHECK_ARG(bgr.size() == impl_->size, "video ", path_, ": frame ", frames_, " is ", bgr.cols, "x", bgr.rows,
               ", the first was ", impl_->size.width, "x", impl_->size.height);
  impl_->writer.write(bgr);
  ++frames_;
}

void VideoWriter::close() {
  FD_CHECK_ARG(frames_ > 0, "video ", path_, ": no frame was written");
  impl_->writer.release();
  FD_CHECK_FILE(fs::is_regular_file(path_) && fs::file_size(path_) > 0, "video ", path_, " was not written");
}

}  // namespace fd::io
