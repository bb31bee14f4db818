#include "fusiondepth/eval/stream_infer.h"
#include "fusiondepth/eval/depth_stream.h"
#include "fusiondepth/eval/fuser.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <memory>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/geometry/voxel_grid.h"
#include "fusiondepth/io/colormap.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/preview.h"
#include "fusiondepth/io/npy.h"
#include "fusiondepth/io/ply.h"
#include "fusiondepth/io/point_render.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/io/video.h"

namespace fd::eval {

namespace fs = std::filesystem;
namespace F = torch::nn::functional;

void StreamInferOptions::Check() const {
  FD_CHECK_ARG(mode == "mono" || mode == "fused", "infer mode must be mono or fused, got '", mode, "'");
  FD_CHECK_ARG(format == "png" || format == "npy", "infer format must be png or npy, got '", format, "'");
  FD_CHECK_ARG(video_fps > 0, "infer: the preview video's frame rate must be positive, got ", video_fps);
  FD_CHECK_ARG(voxel_size > 0, "infer: the voxel size must be positive (metres), got ", voxel_size);
  FD_CHECK_ARG(ply_stride >= 1, "infer: the point-cloud frame stride must be >= 1, got ", ply_stride);
  FD_CHECK_ARG(!ply || mode == "fused", "infer --ply needs --mode fused (the points are the fused, "
               "consistency-checked depths)");
  model.depth.Check();
  model.eval.Check();
  if (mode == "fused") {
    check_fused_options(model);
  } else {
    FD_CHECK_ARG(!model.depth_checkpoint.empty(), "infer needs a DepthNet checkpoint");
  }
}

void write_point_cloud(const std::string& out_dir, const io::PointCloud& cloud, const torch::Tensor& first_pose) {
  io::write_ply((fs::path(out_dir) / "fused_points.ply").string(), cloud);
  if (cloud.points.size(0) == 0 || !first_pose.defined()) return;
  io::PointRenderOptions ro;
  const auto view = io::chase_view(cloud, first_pose.slice(0, 0, 3).select(1, 2), first_pose.slice(0, 0, 3).select(1, 1),
                                   55.0, ro);
  io::write_rgb((fs::path(out_dir) / "fused_points_view.png").string(), io::render_points(cloud, view, ro));
}

void check_stream_source(const data::FrameSource& source, const StreamInferOptions& o) {
  if (o.mode != "fused") return;
  FD_CHECK_ARG(source.has_intrinsics(), "infer --mode fused on ", source.description(),
               ": needs intrinsics (--calib FILE with a P2 row, or a sequence's calib.txt)");
  FD_CHECK_ARG(source.has_poses(), "infer --mode fused on ", source.description(),
               ": needs camera poses (--poses FILE, one 3x4 world_from_cam0 line per frame)");
}

namespace {

torch::Tensor resize_bilinear(const torch::Tensor& map, int height, int width) {  // [H,W] -> [h,w]
  if (map.size(0) == height && map.size(1) == width) return map;
  return F::interpolate(map.unsqueeze(0).unsqueeze(0), F::InterpolateFuncOptions()
                                                           .size(std::vector<int64_t>{height, width})
                                                           .mode(torch::kBilinear)
                                                           .align_corners(false))[0][0];
}

class Writer {
 public:
  Writer(const std::string& out_dir, const StreamInferOptions& o, geometry::VoxelGrid* cloud)
      : dir_(out_dir), o_(o), cloud_(cloud) {
    io::create_directories(out_dir);
    csv_path_ = (dir_ / "frames.csv").string();
    csv_.open(csv_path_, std::ios::trunc);
    FD_CHECK_FILE(csv_.good(), "cannot write ", csv_path_);
    csv_ << "index,name,fused,refined_fraction,scale,seconds\n";
    if (!o.preview_video.empty()) video_ = std::make_unique<io::VideoWriter>(o.preview_video, o.video_fps);
  }

  // Writes the frame's files and its frames.csv row; the writing time is added to `seconds`.
  void write(const data::Frame& f, const FrameDepth& out, const torch::Tensor& K) {
    const auto t0 = FuserClock::now();
    const auto stem = (dir_ / f.name).string();
    const auto depth = io::resize_depth(out.depth, f.native.height, f.native.width);
    torch::Tensor std_m;  // depth std in metres, first order: sigma_z / z^2 = sigma_z * d^2
    if (out.inv_std.defined()) {
      std_m = resize_bilinear(out.inv_std * out.depth * out.depth, f.native.height, f.native.width);
    }
    if (o_.format == "png") {
      io::write_depth_png(stem + ".png", depth);
      if (std_m.defined()) io::write_depth_png(stem + "_std.png", std_m);
    } else {
      io::write_npy(stem + ".npy", depth.contiguous());
      if (std_m.defined()) io::write_npy(stem + "_std.npy", std_m.contiguous());
    }
    if (o_.previews || video_) {
      io::PreviewSheet sheet(/*side_by_side=*/true);
      sheet.add("input", f.image);
      const double scale = io::inverse_depth_scale(out.depth);
      sheet.add(out.fused ? "fused depth" : "DepthNet depth", io::colorize_depth(out.depth, scale),
                io::depth_scale(scale));
      if (out.inv_std.defined()) {
        const auto rel = (out.inv_std * out.depth).to(torch::kFloat32);  // sigma_z / z
        const double top = std::max(1e-6, torch::quantile(rel.flatten(), 0.95).item<double>());
        sheet.add("uncertainty", io::apply_colormap(rel, 0.0, top, io::Colormap::kViridis),
                  io::value_scale("std / depth", 0.0, top));
      }
      const auto image = sheet.image();
      if (o_.previews) io::write_rgb(stem + "_preview.png", image);
      if (video_) video_->write(image);
    }
    double refined_fraction = 0;
    if (out.refined.defined()) {
      refined_fraction = out.refined.to(torch::kFloat64).mean().item<double>();
      if (cloud_ != nullptr && (fused_written_++ % o_.ply_stride) == 0 && f.pose.defined()) add_points(f, out, K);
    }
    const double seconds = out.seconds + seconds_since(t0);
    csv_ << f.index << "," << f.name << "," << (out.fused ? 1 : 0) << "," << refined_fraction << "," << out.scale
         << "," << seconds << "\n";
    csv_.flush();
    FD_CHECK_FILE(csv_.good(), "cannot write ", csv_path_);
    ++frames_;
    seconds_ += seconds;
  }

  void finish() {
    csv_.close();
    if (video_) video_->close();
  }
  int64_t frames() const { return frames_; }
  double seconds() const { return seconds_; }

 private:
  // Refined pixels only (the ones the consistency check confirmed), in the world frame.
  void add_points(const data::Frame& f, const FrameDepth& out, const torch::Tensor& K) {
    const auto depth = out.depth.unsqueeze(0).unsqueeze(0);
    const auto cam = geometry::backproject(depth, torch::inverse(K).unsqueeze(0))[0];  // [3,N]
    const auto world_from_cam = f.pose.to(torch::kFloat32);
    const auto world = torch::matmul(world_from_cam.slice(0, 0, 3).slice(1, 0, 3), cam) +
                       world_from_cam.slice(0, 0, 3).slice(1, 3, 4);
    const auto keep = out.refined.reshape({-1}) & (out.depth.reshape({-1}) < o_.model.eval.max_depth);
    cloud_->add(world.t().index({keep}), f.image.reshape({3, -1}).t().index({keep}));
  }

  fs::path dir_;
  const StreamInferOptions& o_;
  geometry::VoxelGrid* cloud_;
  std::string csv_path_;
  std::ofstream csv_;
  std::unique_ptr<io::VideoWriter> video_;
  int64_t frames_ = 0, fused_written_ = 0;
  double seconds_ = 0;
};

}  // namespace

StreamInferResult infer_stream(data::FrameSource& source, const std::string& out_dir,
                               const StreamInferOptions& o, geometry::VoxelGrid* cloud) {
  o.Check();
  check_stream_source(source, o);
  const bool fused = o.mode == "fused";
  std::unique_ptr<geometry::VoxelGrid> own_cloud;
  if (o.ply && cloud == nullptr) {
    own_cloud = std::make_unique<geometry::VoxelGrid>(o.voxel_size);
    cloud = own_cloud.get();
  }
  Fuser fuser(o.model, /*with_mvs=*/fused);
  Writer writer(out_dir, o, o.ply ? cloud : nullptr);
  const auto stats = stream_depths(source, fuser, fused, [&](const data::Frame& f, const FrameDepth& d) {
    writer.write(f, d, source.K());
  });
  writer.finish();
  StreamInferResult result;
  result.frames = writer.frames();
  result.fused_frames = stats.fused_frames;
  result.latency_frames = stats.latency_frames;
  result.first_pose = stats.first_pose;
  result.seconds_per_frame = result.frames > 0 ? writer.seconds() / static_cast<double>(result.frames) : 0.0;
  if (own_cloud) write_point_cloud(out_dir, own_cloud->cloud(), result.first_pose);
  if (cloud != nullptr) {
    result.ply_points = cloud->size();
    result.ply_input_points = cloud->points_added();
  }
  return result;
}

}  // namespace fd::eval
