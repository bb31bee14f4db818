#include "fusiondepth/train/mono_trainer.h"

#include <torch/torch.h>

#include <cstdio>
#include <memory>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/train/checkpoint.h"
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

losses::MonoLossInputs mono_loss_inputs(const data::AugmentedBatch& aug, const std::vector<int>& source_ids,
                                        std::vector<torch::Tensor> disp, const std::string& pose_source,
                                        nets::PoseNetImpl* pose) {
  const auto& b = aug.batch;
  const auto& target_input = aug.inputs[b.slot(0)];
  FD_CHECK_ARG(pose_source == "gt" || pose != nullptr, "mono_loss_inputs: pose source '", pose_source,
               "' needs a PoseNet");
  losses::MonoLossInputs in;
  in.target = b.image(0);
  in.disp = std::move(disp);
  in.K = b.K;
  in.inv_K = b.inv_K;
  for (int f : source_ids) {
    in.sources.push_back(b.image(f));
    in.src_from_tgt.push_back(pose_source == "gt" ? b.src_from_tgt(f)
                                                  : pose->forward(target_input, aug.inputs[b.slot(f)], f));
  }
  return in;
}

nets::DepthNet load_depth_net(const nets::DepthNetOptions& options, const std::string& checkpoint,
                              const torch::Device& device) {
  nets::DepthNetOptions no_imagenet = options;
  no_imagenet.weights.clear();  // the checkpoint holds all weights
  nets::DepthNet net(no_imagenet);
  NamedModules named{{"depth", net.get()}};
  load_checkpoint(checkpoint, named, nullptr);
  net->to(device);
  net->eval();
  return net;
}

TrainResult train_mono(const MonoTrainerOptions& o) {
  o.Check();
  core::seed_everything(o.train.seed);
  core::set_num_threads(o.train.threads);
  const auto device = resolve_training_device(o.train.device);
  const bool bf16 = autocast_enabled("train_mono", o.train.autocast, device);

  using Split = data::KittiReadOptions::Split;
  const bool poses = o.pose.source == "gt";
  data::KittiOdometry dataset(o.data, o.data.train_sequences, data::training_read_options(o.data, Split::kTrain, poses));
  const auto val_dataset = make_validation_set(o.data, o.train, poses);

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
    std::vector<int> sources;
    for (int f : aug.batch.frame_ids) {
      if (f != 0) sources.push_back(f);
    }
    // train.autocast: the DepthNet and PoseNet in bfloat16, the geometry and the loss in float32
    // (PoseNet builds its rotation in float32 itself).
    std::vector<torch::Tensor> disp;
    losses::MonoLossInputs inputs;
    {
      AutocastGuard autocast(bf16, device);
      disp = depth->forward_disparity(aug.inputs[aug.batch.slot(0)]).disp;  // L_mono trains no uncertainty
      for (auto& d : disp) d = d.to(torch::kFloat32);
      inputs = mono_loss_inputs(aug, sources, disp, o.pose.source, pose ? pose.get() : nullptr);
    }
    const auto loss = losses::mono_loss(inputs, o.loss);
    StepOutput out;
    out.loss = loss.total;
    out.metrics = {loss.reprojection.empty() ? 0.0 : loss.reprojection[0].item<double>(), loss.automask_fraction};
    return out;
  };
  return run_training(loop);
}

}  // namespace fd::train
