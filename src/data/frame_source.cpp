#include "fusiondepth/data/frame_source.h"

#include <torch/torch.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/io/video.h"

namespace fd::data {

namespace fs = std::filesystem;

void FrameSource::set_calibration(int native_width, int native_height) {
  if (options_.intrinsics == "monodepth2") {
    K_ = geometry::monodepth2_kitti_intrinsics(options_.width, options_.height);
  } else if (calib_K_.defined()) {
    K_ = geometry::scale_intrinsics(calib_K_, native_width, native_height, options_.width, options_.height);
  }
}

torch::Tensor FrameSource::pose_of(int64_t index) const {
  if (!poses_.defined()) return {};
  FD_CHECK_FILE(index < poses_.size(0), options_.poses, ": ", poses_.size(0), " poses, but the input has frame ",
                index, " (one pose per frame is needed)");
  return poses_[index].clone();
}

namespace {

std::vector<fs::path> list_images(const fs::path& dir) {
  std::vector<fs::path> images;
  for (const auto& e : fs::directory_iterator(dir)) {
    auto ext = e.path().extension().string();
    std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
    if (e.is_regular_file() && (ext == ".png" || ext == ".jpg" || ext == ".jpeg")) images.push_back(e.path());
  }
  std::sort(images.begin(), images.end());
  return images;
}

class ImageFolderSource : public FrameSource {
 public:
  ImageFolderSource(const FrameSourceOptions& o, const fs::path& dir, std::string kind)
      : images_(list_images(dir)), kind_(std::move(kind)) {
    options_ = o;
    FD_CHECK_FILE(!images_.empty(), "no .png/.jpg images in ", dir.string());
    description_ = core::str_cat(images_.size(), " image(s) in ", dir.string());
  }
  bool next(Frame& f) override {
    if (next_ >= images_.size()) return false;
    const auto& path = images_[next_];
    f.index = static_cast<int64_t>(next_);
    f.name = path.stem().string();
    f.image = io::read_rgb(path.string(), options_.height, options_.width, &f.native);
    if (next_ == 0) {
      set_calibration(f.native.width, f.native.height);
      first_ = f.native;
    }
    FD_CHECK_FILE(f.native.width == first_.width && f.native.height == first_.height, path.string(), " is ",
                  f.native.width, "x", f.native.height, " but the first image is ", first_.width, "x", first_.height,
                  " (one camera per input)");
    f.pose = pose_of(f.index);
    ++next_;
    return true;
  }
  int64_t size_hint() const override { return static_cast<int64_t>(images_.size()); }
  std::string kind() const override { return kind_; }

 private:
  std::vector<fs::path> images_;
  std::string kind_;
  size_t next_ = 0;
  io::ImageSize first_;
};

class VideoSource : public FrameSource {
 public:
  explicit VideoSource(const FrameSourceOptions& o) : reader_(o.input) {
    options_ = o;
    const auto size = reader_.size();
    description_ = core::str_cat("video ", o.input, " (", size.width, "x", size.height,
                                 reader_.fps() > 0 ? core::str_cat(", ", reader_.fps(), " fps") : std::string(),
                                 reader_.frame_count() > 0 ? core::str_cat(", ", reader_.frame_count(), " frames")
                                                           : std::string(),
                                 ")");
  }
  bool next(Frame& f) override {
    if (!reader_.read(f.image, options_.height, options_.width, &f.native)) {
      FD_CHECK_FILE(next_ > 0, "video ", options_.input, ": no frame could be decoded");
      return false;
    }
    if (next_ == 0) set_calibration(f.native.width, f.native.height);
    f.index = next_;
    f.name = frame_name(static_cast<int>(next_));
    f.pose = pose_of(f.index);
    ++next_;
    return true;
  }
  int64_t size_hint() const override { return reader_.frame_count() > 0 ? reader_.frame_count() : -1; }
  std::string kind() const override { return "video"; }

 private:
  io::VideoReader reader_;
  int64_t next_ = 0;
};

}  // namespace

std::unique_ptr<FrameSource> open_frame_source(const FrameSourceOptions& o) {
  FD_CHECK_ARG(o.height > 0 && o.width > 0, "frame source: resolution must be positive");
  FD_CHECK_ARG(o.intrinsics == "calib" || o.intrinsics == "monodepth2",
               "intrinsics must be calib or monodepth2, got '", o.intrinsics, "'");
  FD_CHECK_FILE(!o.input.empty(), "no input given");
  FD_CHECK_FILE(fs::exists(o.input), "input not found: ", o.input);
  if (!o.calib.empty()) FD_CHECK_FILE(fs::is_regular_file(o.calib), "calib file not found: ", o.calib);
  if (!o.poses.empty()) FD_CHECK_FILE(fs::is_regular_file(o.poses), "poses file not found: ", o.poses);

  FrameSourceOptions opts = o;
  const fs::path input = fs::absolute(o.input).lexically_normal();
  const fs::path dir = input.filename().empty() ? input.parent_path() : input;

  std::unique_ptr<FrameSource> source;
  if (fs::is_regular_file(input)) {
    FD_CHECK_FILE(io::is_video_path(input.string()), o.input,
                  ": not a video (by extension: .avi .mp4 .mkv .mov .webm .mpg .mpeg .m4v) nor a folder");
    source = std::make_unique<VideoSource>(opts);
  } else {
    FD_CHECK_FILE(fs::is_directory(dir), o.input, " is neither a folder nor a video file");
    const bool sequence = fs::is_directory(dir / "image_2");
    if (sequence) {
      if (opts.calib.empty() && fs::is_regular_file(dir / "calib.txt")) opts.calib = (dir / "calib.txt").string();
      const auto poses = dir.parent_path().parent_path() / "poses" / (dir.filename().string() + ".txt");
      if (opts.poses.empty() && fs::is_regular_file(poses)) opts.poses = poses.string();
    }
    source = std::make_unique<ImageFolderSource>(opts, sequence ? dir / "image_2" : dir,
                                                 sequence ? "sequence" : "images");
  }

  // Calibration (K of camera 2 at the native size) and poses, moved from cam0 to camera 2 with
  // the calib's baseline (without a calib the poses are taken as the camera's own).
  std::unique_ptr<Calibration> calib;
  if (!opts.calib.empty()) {
    calib = std::make_unique<Calibration>(read_calibration(opts.calib));
    source->calib_K_ = calib->K(2).to(torch::kFloat32);
  }
  if (!opts.poses.empty()) {
    const auto world_from_cam0 = read_poses(opts.poses);
    // A folder's length is known up front; a video's only as it is read (pose_of checks each frame).
    if (source->kind() != "video") {
      FD_CHECK_FILE(world_from_cam0.size(0) >= source->size_hint(), opts.poses, ": ", world_from_cam0.size(0),
                    " poses for ", source->size_hint(), " images (one pose per frame)");
    }
    source->poses_ = calib ? torch::matmul(world_from_cam0, calib->cam0_from_cam(2)) : world_from_cam0;
  }
  return source;
}

}  // namespace fd::data
