#include "fusiondepth/api/depth_estimator.h"

#include <algorithm>
#include <filesystem>
#include <set>
#include <utility>

#include "fusiondepth/config/config.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/data/sample.h"
#include "fusiondepth/eval/depth_stream.h"
#include "fusiondepth/eval/fuser.h"

namespace fd {

namespace fs = std::filesystem;
namespace F = torch::nn::functional;

torch::Tensor DepthResult::depth_std() const {
  if (!inv_depth_std.defined()) return {};
  return inv_depth_std * depth * depth;
}

Window& Window::add(int offset, torch::Tensor image, torch::Tensor world_from_cam) {
  images[offset] = std::move(image);
  poses[offset] = std::move(world_from_cam);
  return *this;
}

struct DepthEstimator::Impl {
  config::Config config;
  eval::FusedEvalOptions model;
  std::unique_ptr<eval::Fuser> fuser;
  bool with_mvs = false;

  DepthResult result(const eval::FrameDepth& d) const {
    DepthResult r;
    r.depth = d.depth;
    r.inv_depth_std = d.inv_std;
    r.refined = d.refined;
    r.scale = d.scale;
    r.fused = d.fused;
    return r;
  }
};

namespace {

// A relative checkpoint path of a run's config names the file from the folder training ran in,
// usually an ancestor of the run folder: the first of the run folder and its ancestors under
// which the path exists (or the path as given, for load_checkpoint's message).
std::string resolve_from_run(const std::string& path, const fs::path& run_dir) {
  if (path.empty() || fs::path(path).is_absolute() || fs::exists(path)) return path;
  for (auto dir = fs::absolute(run_dir); !dir.empty(); dir = dir.parent_path()) {
    if (fs::exists(dir / path)) return (dir / path).string();
    if (dir == dir.parent_path()) break;
  }
  return path;
}

}  // namespace

std::unique_ptr<DepthEstimator::Impl> DepthEstimator::load(const std::string& config_yaml,
                                                           const EstimatorOptions& options,
                                                           const std::string& run_dir) {
  auto impl = std::make_unique<DepthEstimator::Impl>();
  impl->config = config::load_config(config_yaml, options.overrides);
  const auto& c = impl->config;
  if (options.threads >= 0) core::set_num_threads(options.threads > 0 ? options.threads : c.train.threads);
  std::string depth_checkpoint = options.depth_checkpoint;
  if (depth_checkpoint.empty()) {
    depth_checkpoint = run_dir.empty() ? c.train.out_dir + "/last.pt" : (fs::path(run_dir) / "last.pt").string();
  }
  impl->model = config::fused_eval_options(c, depth_checkpoint);
  if (!options.mvs_checkpoint.empty()) impl->model.mvs_checkpoint = options.mvs_checkpoint;
  if (!run_dir.empty()) impl->model.mvs_checkpoint = resolve_from_run(impl->model.mvs_checkpoint, run_dir);
  if (!options.device.empty()) impl->model.device = options.device;
  impl->with_mvs = !impl->model.mvs_checkpoint.empty();
  // No dataset is read here: the window is the view sets' offsets, whatever data.frame_ids trains on.
  auto& ids = impl->model.data.frame_ids;
  for (int off : impl->model.fusion.offsets()) {
    if (std::find(ids.begin(), ids.end(), off) == ids.end()) ids.push_back(off);
  }
  if (impl->with_mvs) eval::check_fused_options(impl->model);
  impl->fuser = std::make_unique<eval::Fuser>(impl->model, impl->with_mvs);
  return impl;
}

DepthEstimator DepthEstimator::from_run(const std::string& run_dir, EstimatorOptions options) {
  const auto yaml = (fs::path(run_dir) / "config.yaml").string();
  FD_CHECK_FILE(fs::is_regular_file(yaml), "not a run folder (no config.yaml): ", run_dir);
  return DepthEstimator(load(yaml, options, run_dir));
}

DepthEstimator::DepthEstimator(const std::string& config_yaml, EstimatorOptions options)
    : impl_(load(config_yaml, options, "")) {}

DepthEstimator::DepthEstimator(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
DepthEstimator::~DepthEstimator() = default;
DepthEstimator::DepthEstimator(DepthEstimator&&) noexcept = default;
DepthEstimator& DepthEstimator::operator=(DepthEstimator&&) noexcept = default;

int DepthEstimator::height() const { return impl_->config.data.height; }
int DepthEstimator::width() const { return impl_->config.data.width; }
bool DepthEstimator::can_fuse() const { return impl_->with_mvs; }

std::vector<int> DepthEstimator::window_offsets() const {
  const auto offsets = impl_->model.fusion.offsets();
  std::set<int> sorted(offsets.begin(), offsets.end());
  return {sorted.begin(), sorted.end()};
}

DepthResult DepthEstimator::estimate(const torch::Tensor& image) {
  FD_CHECK_ARG(image.defined() && image.dim() == 3 && image.size(0) == 3,
               "DepthEstimator::estimate: the image must be [3,H,W] RGB, got ",
               image.defined() ? image.sizes() : torch::IntArrayRef{});
  auto x = image.to(torch::kFloat32).unsqueeze(0);
  if (x.size(2) != height() || x.size(3) != width()) {
    x = F::interpolate(x, F::InterpolateFuncOptions()
                              .size(std::vector<int64_t>{height(), width()})
                              .mode(torch::kBilinear)
                              .align_corners(false));
  }
  return impl_->result(eval::mono_frame_depth(impl_->fuser->mono(x.to(impl_->fuser->device()))));
}

DepthResult DepthEstimator::fuse(const Window& window) {
  FD_CHECK_ARG(can_fuse(), "DepthEstimator::fuse needs an MVSNet: EstimatorOptions::mvs_checkpoint or the "
               "config's fusion.mvs_checkpoint");
  FD_CHECK_ARG(window.K.defined() && window.K.dim() == 2 &&
                   ((window.K.size(0) == 3 && window.K.size(1) == 3) || (window.K.size(0) == 4 && window.K.size(1) == 4)),
               "DepthEstimator::fuse: the window's K must be [3,3] or [4,4]");
  data::Sample s;
  s.frame_ids = {0};
  for (int off : impl_->model.fusion.offsets()) s.frame_ids.push_back(off);
  auto K = torch::eye(4, torch::kFloat32);
  K.slice(0, 0, 3).slice(1, 0, 3).copy_(window.K.to(torch::kFloat32).slice(0, 0, 3).slice(1, 0, 3));
  s.K = K;
  for (int id : s.frame_ids) {
    const auto image = window.images.find(id);
    const auto pose = window.poses.find(id);
    FD_CHECK_ARG(image != window.images.end() && pose != window.poses.end(),
                 "DepthEstimator::fuse: the window has no frame at offset ", id, " (it needs 0 and each of ",
                 "window_offsets())");
    FD_CHECK_ARG(image->second.dim() == 3 && image->second.size(0) == 3 && image->second.size(1) == height() &&
                     image->second.size(2) == width(),
                 "DepthEstimator::fuse: the image at offset ", id, " must be [3,", height(), ",", width(),
                 "] (the network resolution), got ", image->second.sizes());
    FD_CHECK_ARG(pose->second.dim() == 2 && pose->second.size(0) == 4 && pose->second.size(1) == 4,
                 "DepthEstimator::fuse: the pose at offset ", id, " must be [4,4] world_from_cam");
    s.images.push_back(image->second.to(torch::kFloat32));
    s.poses.push_back(pose->second.to(torch::kFloat64));
  }
  s.sequence = "window";
  const auto batch = data::collate({s}).to(impl_->fuser->device());
  return impl_->result(eval::fused_frame_depth(impl_->fuser->run(batch)));
}

int64_t DepthEstimator::stream(data::FrameSource& source, const FrameCallback& on_frame, bool fused) {
  const auto stats = eval::stream_depths(source, *impl_->fuser, fused, [&](const data::Frame& f, const eval::FrameDepth& d) {
    on_frame(f, impl_->result(d));
  });
  return stats.frames;
}

std::unique_ptr<data::FrameSource> DepthEstimator::open(const std::string& input, const std::string& calib,
                                                        const std::string& poses) const {
  data::FrameSourceOptions so;
  so.input = input;
  so.calib = calib;
  so.poses = poses;
  so.height = height();
  so.width = width();
  so.intrinsics = impl_->config.data.intrinsics;
  return data::open_frame_source(so);
}

}  // namespace fd
