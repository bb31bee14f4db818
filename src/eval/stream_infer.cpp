#include "fusiondepth/eval/stream_infer.h"

#include <torch/torch.h>

#include <algorithm>
#include <deque>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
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
#include "fuser.h"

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
    detail::check_options(model);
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

// One frame's result at the network resolution.
struct Output {
  torch::Tensor depth;    // [H,W] metres
  torch::Tensor inv_std;  // [H,W] inverse-depth std (1/m), or undefined
  torch::Tensor refined;  // [H,W] bool (fused), or undefined
  double scale = 1.0;
  bool fused = false;
};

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
  void write(const data::Frame& f, const Output& out, const torch::Tensor& K, double seconds) {
    const auto t0 = detail::FuserClock::now();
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
    seconds += detail::seconds_since(t0);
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
  void add_points(const data::Frame& f, const Output& out, const torch::Tensor& K) {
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
  std::unique_ptr<detail::Fuser> fuser;
  nets::DepthNet net{nullptr};
  torch::Device device(torch::kCPU);
  if (fused) {
    fuser = std::make_unique<detail::Fuser>(o.model);
    device = fuser->device;
  } else {
    device = train::resolve_device(o.model.device);
    net = train::load_depth_net(o.model.depth, o.model.depth_checkpoint, device);
  }
  Writer writer(out_dir, o, o.ply ? cloud : nullptr);
  const int64_t stride = o.model.eval.frame_stride;

  // Window of frame offsets around a target: the view sets' (fused) or just the frame (mono).
  std::vector<int> ids{0};
  if (fused) {
    for (int off : o.model.fusion.offsets()) ids.push_back(off);
  }
  const int lo = *std::min_element(ids.begin(), ids.end());
  const int hi = *std::max_element(ids.begin(), ids.end());
  const bool align = fused && o.model.align_scale();

  core::ProgressOptions po;
  po.unit = "frames";
  const auto hint = source.size_hint();
  core::Progress progress("infer " + o.mode, hint > 0 ? hint : 0, po);
  StreamInferResult result;
  result.latency_frames = hi;

  std::deque<data::Frame> window;  // consecutive frames, indices window.front().index ..
  int64_t newest = -1;
  auto frame_at = [&](int64_t index) -> const data::Frame& { return window.at(static_cast<size_t>(index - window.front().index)); };

  // Frames waiting for a scale: with alignment, the first frames (no full window) until a fused
  // frame with inlier observations gives one. At most -lo of them; they hold their own frame.
  struct Pending {
    data::Frame frame;
    Output out;
    double seconds;
  };
  std::vector<Pending> pending;
  std::optional<double> last_scale;

  auto mono_output = [&](const data::Frame& f) {
    torch::NoGradGuard no_grad;
    Output out;
    const auto image = f.image.unsqueeze(0).to(device);
    nets::DepthEstimate e;
    if (fused) {
      std::tie(e.depth, e.inv_depth_std) = fuser->mono(image);
    } else {
      e = nets::depth_estimate(net->forward(image), o.model.depth);
    }
    out.depth = e.depth[0][0].cpu();
    if (e.inv_depth_std.defined()) out.inv_std = e.inv_depth_std[0][0].cpu();
    return out;
  };
  auto scaled = [](Output out, double scale) {
    out.depth = out.depth * scale;
    if (out.inv_std.defined()) out.inv_std = out.inv_std / scale;
    out.scale = scale;
    return out;
  };
  auto flush_pending = [&](double scale) {
    for (auto& p : pending) writer.write(p.frame, scaled(p.out, scale), source.K(), p.seconds);
    pending.clear();
  };

  // With alignment, a frame without inlier observations of its own (an edge frame, or a fused frame
  // whose check kept nothing: its depth is then the unaligned prior) takes the scale of the nearest
  // frame that had some: the last one, or the next one (it waits; outputs stay in order).
  constexpr size_t kMaxPending = 64;
  auto write_or_defer = [&](const data::Frame& f, const Output& out, double seconds) {
    if (last_scale) {
      writer.write(f, scaled(out, *last_scale), source.K(), seconds);
      return;
    }
    pending.push_back({f, out, seconds});
    if (pending.size() >= kMaxPending) {
      std::fprintf(stderr, "infer: no inlier observation to align the scale in the first %zu frames; writing them "
                   "at the DepthNet's own scale\n", pending.size());
      last_scale = 1.0;
      flush_pending(1.0);
    }
  };

  auto process = [&](int64_t t) {
    if (t % stride != 0) return;
    const auto t0 = detail::FuserClock::now();
    const bool full = fused && t + lo >= 0 && t + hi <= newest;
    Output out;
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
      const auto pass = fuser->run(batch);
      out.depth = pass.fused.depth[0][0].cpu();
      out.inv_std = pass.fused.sigma[0][0].cpu();
      out.refined = pass.fused.refined[0][0].cpu();
      out.scale = pass.fused.scale[0].item<double>();
      out.fused = true;
      ++result.fused_frames;
    } else {
      out = mono_output(frame_at(t));
    }
    const double seconds = detail::seconds_since(t0);
    if (!align) {
      writer.write(frame_at(t), out, source.K(), seconds);
    } else if (out.refined.defined() && out.refined.any().item<bool>()) {
      last_scale = out.scale;
      flush_pending(out.scale);
      writer.write(frame_at(t), out, source.K(), seconds);
    } else {
      write_or_defer(frame_at(t), out, seconds);
    }
  };

  int64_t next_target = 0;
  data::Frame frame;
  while (source.next(frame)) {
    newest = frame.index;
    if (newest == 0 && frame.pose.defined()) result.first_pose = frame.pose.clone();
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
  writer.finish();
  result.frames = writer.frames();
  result.seconds_per_frame = result.frames > 0 ? writer.seconds() / static_cast<double>(result.frames) : 0.0;
  if (own_cloud) write_point_cloud(out_dir, own_cloud->cloud(), result.first_pose);
  if (cloud != nullptr) {
    result.ply_points = cloud->size();
    result.ply_input_points = cloud->points_added();
  }
  return result;
}

}  // namespace fd::eval
