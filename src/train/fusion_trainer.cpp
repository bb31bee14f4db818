#include "fusiondepth/train/fusion_trainer.h"

#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <memory>
#include <set>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/fusion/fusion.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/losses/fusion_loss.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/pose_net.h"
#include "fusiondepth/train/checkpoint.h"
#include "fusiondepth/train/mono_trainer.h"

namespace fd::train {

namespace fs = std::filesystem;

void FusionTrainerOptions::Check() const {
  data.Check();
  augment.Check();
  depth.Check();
  pose_net.Check();
  pose.Check();
  mvs.Check();
  loss.Check();
  fusion.Check();
  train.Check();
  FD_CHECK_ARG(train.autocast == "none", "train.autocast is supported by train_mono and train_mvs only so far, got '",
               train.autocast, "' for train_fusion");
  fusion.CheckHeads(depth.uncertainty, mvs.uncertainty);
  FD_CHECK_ARG(!mono_frame_ids.empty(), "train_fusion needs at least one L_mono source frame");
  std::set<int> ids(data.frame_ids.begin(), data.frame_ids.end());
  FD_CHECK_ARG(!data.frame_ids.empty() && data.frame_ids[0] == 0, "data.frame_ids must start with 0");
  for (int f : mono_frame_ids) {
    FD_CHECK_ARG(f != 0 && ids.count(f), "data.frame_ids must contain the L_mono source frame ", f);
  }
  for (int f : fusion.offsets()) {
    FD_CHECK_ARG(ids.count(f), "data.frame_ids must contain frame offset ", f, " of fusion.view_sets");
  }
  FD_CHECK_ARG(!fusion.depth_checkpoint.empty(), "fusion.depth_checkpoint (train_mono's last.pt) is not set");
  FD_CHECK_ARG(!fusion.mvs_checkpoint.empty(), "fusion.mvs_checkpoint (train_mvs's last.pt) is not set");
}

bool FusionTrainerOptions::align_scale() const {
  if (fusion.align_scale == "auto") return pose.source != "gt";
  return fusion.align_scale == "true";
}

namespace {

// Rows `rows` of a batch.
data::Batch select_rows(const data::Batch& batch, const std::vector<int64_t>& rows) {
  const auto index = torch::tensor(rows, torch::kLong).to(batch.K.device());
  data::Batch out;
  out.frame_ids = batch.frame_ids;
  for (const auto& t : batch.images) out.images.push_back(t.index_select(0, index));
  for (const auto& t : batch.poses) out.poses.push_back(t.index_select(0, index));
  out.K = batch.K.index_select(0, index);
  out.inv_K = batch.inv_K.index_select(0, index);
  for (int64_t r : rows) {
    out.sequences.push_back(batch.sequences[static_cast<size_t>(r)]);
    out.cameras.push_back(batch.cameras[static_cast<size_t>(r)]);
    out.frames.push_back(batch.frames[static_cast<size_t>(r)]);
  }
  return out;
}

// Packed observations [1,3V,H,W] of each training frame, computed once with the frozen MVSNet.
class ObservationStore {
 public:
  // `identity` names what the observations depend on (MVSNet weights, view sets, check options,
  // resolution); a cache written under another identity is cleared. The folder is looked at only
  // at the first batch, inside the training loop: a run that the loop refuses (out_dir holds an
  // earlier run's checkpoints) leaves the cache as it was.
  ObservationStore(nets::CascadeMvsNetImpl& net, const fusion::FusionOptions& options, std::string dir,
                   std::string identity)
      : net_(net), options_(options), dir_(std::move(dir)), identity_(std::move(identity)) {}

  // Clears a cache written under another identity.
  void prepare() {
    prepared_ = true;
    if (dir_.empty()) return;
    io::create_directories(dir_);
    const auto id_path = (fs::path(dir_) / "identity.txt").string();
    std::string old;
    if (fs::exists(id_path)) {
      std::ifstream in(id_path);
      old.assign(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
    }
    if (old != identity_) {
      for (const auto& e : fs::directory_iterator(dir_)) {
        if (e.path().extension() == ".pt") fs::remove(e.path());
      }
      io::write_file_atomic(id_path, identity_);
    }
  }

  // [B,3V,H,W] for the (un-augmented) batch on its device.
  torch::Tensor get(const data::Batch& batch) {
    if (!prepared_) prepare();
    const int64_t b = batch.size();
    std::vector<torch::Tensor> rows(static_cast<size_t>(b));
    std::vector<int64_t> missing;
    for (int64_t i = 0; i < b; ++i) {
      rows[static_cast<size_t>(i)] = load(key(batch, i));
      if (!rows[static_cast<size_t>(i)].defined()) missing.push_back(i);
    }
    if (!missing.empty()) {
      const auto sub = select_rows(batch, missing);
      const auto packed = fusion::pack_observations(fusion::mvs_observations(net_, sub, options_));
      computed_ += static_cast<int64_t>(missing.size());
      for (size_t k = 0; k < missing.size(); ++k) {
        auto row = packed.narrow(0, static_cast<int64_t>(k), 1).contiguous();
        store(key(batch, missing[k]), row);
        rows[static_cast<size_t>(missing[k])] = row;
      }
    }
    // Cached rows load on the CPU, computed ones are on the batch's device: one device for cat.
    for (auto& row : rows) row = row.to(batch.K.device());
    return torch::cat(rows, 0);
  }

  int64_t computed() const { return computed_; }

 private:
  // "SS_NNNNNN" for camera 2 (as always), "SS_image_3_NNNNNN" for camera 3.
  static std::string key(const data::Batch& batch, int64_t i) {
    const auto r = static_cast<size_t>(i);
    const int camera = r < batch.cameras.size() ? batch.cameras[r] : 2;
    return batch.sequences[r] + (camera == 2 ? "" : "_image_" + std::to_string(camera)) + "_" +
           data::frame_name(batch.frames[r]);
  }

  torch::Tensor load(const std::string& k) {
    if (dir_.empty()) return {};
    const auto path = (fs::path(dir_) / (k + ".pt")).string();
    if (!fs::exists(path)) return {};
    torch::Tensor t;
    try {
      torch::load(t, path);
    } catch (const c10::Error&) {
      return {};  // unreadable (a foreign file): recomputed and rewritten
    }
    return t;
  }

  void store(const std::string& k, const torch::Tensor& row) {
    if (dir_.empty()) return;
    std::ostringstream buffer;
    torch::save(row.cpu(), buffer);
    io::write_file_atomic((fs::path(dir_) / (k + ".pt")).string(), buffer.str());
  }

  nets::CascadeMvsNetImpl& net_;
  const fusion::FusionOptions& options_;
  std::string dir_;
  std::string identity_;
  bool prepared_ = false;
  int64_t computed_ = 0;
};

}  // namespace

TrainResult train_fusion(const FusionTrainerOptions& o) {
  o.Check();
  core::seed_everything(o.train.seed);
  core::set_num_threads(o.train.threads);
  const auto device = resolve_training_device(o.train.device);

  // The MVSNet needs known poses.
  using Split = data::KittiReadOptions::Split;
  data::KittiOdometry dataset(o.data, o.data.train_sequences, data::training_read_options(o.data, Split::kTrain, true));
  const auto val_dataset = make_validation_set(o.data, o.train, true);

  auto depth = load_depth_net(o.depth, o.fusion.depth_checkpoint, device);  // the loop sets train mode
  NamedModules stage1{{"depth", depth.get()}};
  nets::PoseNet pose{nullptr};
  if (o.pose.source == "posenet") {
    auto pn = o.pose_net;
    pn.weights.clear();
    pose = nets::PoseNet(pn);
    NamedModules p{{"pose", pose.get()}};
    load_checkpoint(o.fusion.depth_checkpoint, p, nullptr);
    pose->to(device);
    stage1.emplace_back("pose", pose.get());
  }
  // The filter's prior during training: the frozen stage-1 DepthNet (default) or the online one.
  nets::DepthNet prior{nullptr};
  if (o.fusion.training_prior == "pretrained") {
    prior = load_depth_net(o.depth, o.fusion.depth_checkpoint, device);
    for (auto& t : prior->parameters()) t.set_requires_grad(false);
  }

  nets::CascadeMvsNet mvs(o.mvs);
  NamedModules mvs_named{{"mvs", mvs.get()}};
  load_checkpoint(o.fusion.mvs_checkpoint, mvs_named, nullptr);
  mvs->to(device);
  mvs->eval();
  for (auto& p : mvs->parameters()) p.set_requires_grad(false);

  std::ostringstream identity;
  identity << "mvs_checkpoint " << fs::absolute(o.fusion.mvs_checkpoint).string() << " "
           << fs::last_write_time(o.fusion.mvs_checkpoint).time_since_epoch().count() << "\nsize " << o.data.height
           << "x" << o.data.width << "\nview_sets";
  for (const auto& set : o.fusion.view_sets) {
    identity << " [";
    for (int f : set) identity << " " << f;
    identity << " ]";
  }
  const auto& c = o.fusion.consistency;
  identity.precision(17);
  identity << "\nconsistency " << c.max_reprojection_error << " " << c.max_relative_depth_error << " "
           << c.min_consistent_views << " " << c.pixel_noise;
  if (c.spread_weight > 0) identity << " spread " << c.spread_weight;  // older caches (no spread) stay valid
  if (c.uncertainty_weight > 0) identity << " uncertainty " << c.uncertainty_weight;
  identity << "\n";
  ObservationStore store(*mvs, o.fusion,
                         o.fusion.cache_observations ? (fs::path(o.train.out_dir) / "observations").string() : "",
                         identity.str());
  const bool align = o.align_scale();

  TrainLoop loop;
  loop.parameters = depth->parameters();
  loop.modules = stage1;
  if (pose) {
    for (auto& p : pose->parameters()) loop.parameters.push_back(p);
  }
  data::Rng rng(o.train.seed ^ 0xf05e0f05e0ULL);
  loop.name = "train_fusion";
  loop.options = o.train;
  loop.num_workers = o.data.num_workers;
  loop.train_data = &dataset;
  loop.val_data = val_dataset.get();
  loop.rng = &rng;
  loop.device = device;
  loop.config_yaml = o.config_yaml;
  loop.metric_names = {"reprojection", "automask", "nll", "refined", "inliers", "learned"};
  loop.step = [&](const data::Batch& batch, bool training) {
    // Observations of the un-augmented frames (the MVSNet is frozen); flipped with the sample.
    auto packed = store.get(batch);
    data::AugmentedBatch aug;
    if (training) {
      aug = data::augment(batch, o.augment, rng);
    } else {
      aug.batch = batch;
      aug.inputs = batch.images;
    }
    if (!aug.flipped.empty()) {
      std::vector<int64_t> rows;
      for (size_t i = 0; i < aug.flipped.size(); ++i) {
        if (aug.flipped[i]) rows.push_back(static_cast<int64_t>(i));
      }
      if (!rows.empty()) {
        const auto index = torch::tensor(rows, torch::kLong).to(packed.device());
        packed = packed.clone();
        packed.index_put_({index}, packed.index({index}).flip({3}));
      }
    }
    const auto& b = aug.batch;
    const auto out = depth->forward(aug.inputs[b.slot(0)]);
    const auto mono = losses::mono_loss(
        mono_loss_inputs(aug, o.mono_frame_ids, out.disp, o.pose.source, pose ? pose.get() : nullptr), o.loss);

    // The fusion, without gradients, from the prior's depth and uncertainty (the frozen stage-1
    // DepthNet on the un-jittered, possibly flipped target, or the network being trained).
    fusion::FusionResult fused;
    {
      torch::NoGradGuard no_grad;
      const auto prior_out = prior ? prior->forward(b.image(0)) : nets::DepthNetOutput{};
      const auto& p = prior ? prior_out : out;
      const auto e = nets::depth_estimate(p, o.depth);
      fused = fusion::fuse(e.depth, e.inv_depth_std, fusion::unpack_observations(packed), o.fusion.filter, align, &b);
    }
    // Target inverse depth in the network's own scale (the filter ran in the MVS scale).
    const auto target = (fused.state.mu * fused.scale.view({-1, 1, 1, 1})).detach();
    const double refined = fused.refined.to(torch::kFloat64).mean().item<double>();
    const auto learned = fusion::nll_mask(fused, o.fusion.nll_max_depth_ratio);
    std::vector<torch::Tensor> inv_depth;
    for (const auto& disp : out.disp) inv_depth.push_back(nets::disp_to_inv_depth(disp, o.depth.min_depth, o.depth.max_depth));
    const auto nll = losses::fused_depth_nll(target, learned, inv_depth, out.log_var);
    StepOutput step;
    step.loss = mono.total + o.fusion.nll_weight * nll;
    int64_t inliers = 0;
    for (auto n : fused.inliers) inliers += n;
    step.metrics = {mono.reprojection.empty() ? 0.0 : mono.reprojection[0].item<double>(), mono.automask_fraction,
                    nll.item<double>(), refined,
                    static_cast<double>(inliers) / static_cast<double>(std::max<int64_t>(1, b.size())),
                    learned.to(torch::kFloat64).mean().item<double>()};
    return step;
  };
  return run_training(loop);
}

}  // namespace fd::train
