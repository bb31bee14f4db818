#include "fusiondepth/train/mono_trainer.h"

#include <torch/torch.h>

#include <memory>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/pose_net.h"

namespace fd::train {

void MonoTrainerOptions::Check() const {
  data.Check();
  augment.Check();
  depth.Check();
  pose_net.Check();
  pose.Check();
  loss.Check();
  train.Check();
  FD_CHECK_ARG(data.frame_ids.size() >= 2, "data.frame_ids needs at least one source frame besides 0");
}

TrainResult train_mono(const MonoTrainerOptions& o) {
  o.Check();
  core::seed_everything(o.train.seed);
  core::set_num_threads(o.train.threads);
  const auto device = resolve_device(o.train.device);

  data::KittiReadOptions read;
  read.require_poses = o.pose.source == "gt";
  data::KittiOdometry dataset(o.data, o.data.train_sequences, read);
  std::unique_ptr<data::KittiOdometry> val_dataset;
  if (o.train.val_every > 0) {
    val_dataset = std::make_unique<data::KittiOdometry>(o.data, o.data.test_sequences, read);
  }

  nets::DepthNet depth(o.depth);
  depth->to(device);
  nets::PoseNet pose{nullptr};
  TrainLoop loop;
  loop.parameters = depth->parameters();
  loop.modules = {{"depth", depth.get()}};
  if (o.pose.source == "posenet") {
    pose = nets::PoseNet(o.pose_net);
    pose->to(device);
    for (auto& p : pose->parameters()) loop.parameters.push_back(p);
    loop.modules.emplace_back("pose", pose.get());
  }
  data::Rng rng(o.train.seed ^ 0x5eed5eed5eedULL);
  loop.name = "train_mono";
  loop.options = o.train;
  loop.num_workers = o.data.num_workers;
  loop.train_data = &dataset;
  loop.val_data = val_dataset.get();
  loop.rng = &rng;
  loop.device = device;
  loop.config_yaml = o.config_yaml;
  loop.metric_names = {"reprojection", "automask"};
  loop.step = [&](const data::Batch& batch, bool training) {
    // The networks see jittered images; the loss uses the originals (flips apply to both).
    data::AugmentedBatch aug;
    if (training) {
      aug = data::augment(batch, o.augment, rng);
    } else {
      aug.batch = batch;
      aug.inputs = batch.images;
    }
    const auto& b = aug.batch;
    const auto& target_input = aug.inputs[b.slot(0)];
    losses::MonoLossInputs in;
    in.target = b.image(0);
    in.disp = depth->forward(target_input).disp;
    in.K = b.K;
    in.inv_K = b.inv_K;
    for (int f : b.frame_ids) {
      if (f == 0) continue;
      in.sources.push_back(b.image(f));
      in.src_from_tgt.push_back(o.pose.source == "gt" ? b.src_from_tgt(f)
                                                      : pose->forward(target_input, aug.inputs[b.slot(f)], f));
    }
    const auto loss = losses::mono_loss(in, o.loss);
    StepOutput out;
    out.loss = loss.total;
    out.metrics = {loss.reprojection.empty() ? 0.0 : loss.reprojection[0].item<double>(), loss.automask_fraction};
    return out;
  };
  return run_training(loop);
}

}  // namespace fd::train
