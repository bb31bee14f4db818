#include "fusiondepth/train/mvs_trainer.h"

#include <torch/torch.h>

#include <memory>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/data/dtu.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/nets/cas_mvsnet.h"

namespace fd::train {

void MvsTrainerOptions::Check() const {
  data.Check();
  mvs.Check();
  loss.Check();
  train.Check();
  FD_CHECK_ARG(data.frame_ids.size() >= 2, "data.frame_ids needs at least one source frame besides 0");
  FD_CHECK_ARG(loss.stage_weights.size() == mvs.num_depths.size(), "loss.mvs_stage_weights has ",
               loss.stage_weights.size(), " entries but model.mvs.num_depths has ", mvs.num_depths.size());
}

namespace {

std::unique_ptr<data::Dataset> make_dataset(const data::DatasetOptions& d, const std::vector<std::string>& seqs,
                                            bool load_depth, data::KittiReadOptions::Split split) {
  if (d.format == "dtu") {
    FD_CHECK_ARG(split != data::KittiReadOptions::Split::kValidation,
                 "train.val_every: the DTU layout (data.format dtu) holds out no frames (data.val_stride); validate "
                 "on scans of their own (data.val_sequences)");
    data::DtuOptions o;
    o.root = d.root;
    o.scans.clear();
    for (const auto& s : seqs) o.scans.push_back(std::stoi(s));
    o.height = d.height;
    o.width = d.width;
    o.num_sources = static_cast<int>(d.frame_ids.size()) - 1;
    return std::make_unique<data::DtuDataset>(o);
  }
  // The cost volume needs known poses.
  auto read = data::training_read_options(d, split, true);
  read.load_depth = load_depth;
  return std::make_unique<data::KittiOdometry>(d, seqs, read);
}

}  // namespace

TrainResult train_mvs(const MvsTrainerOptions& o) {
  o.Check();
  core::seed_everything(o.train.seed);
  core::set_num_threads(o.train.threads);
  const auto device = resolve_training_device(o.train.device);
  const bool bf16 = autocast_enabled("train_mvs", o.train.autocast, device);
  const bool supervised = o.loss.mode == "supervised";
  using Split = data::KittiReadOptions::Split;
  auto dataset = make_dataset(o.data, o.data.train_sequences, supervised, Split::kTrain);
  std::unique_ptr<data::Dataset> val_dataset;
  if (o.train.val_every > 0) {
    check_validation_split(o.data, o.train);
    val_dataset = o.data.val_sequences.empty()
                      ? make_dataset(o.data, o.data.train_sequences, supervised, Split::kValidation)
                      : make_dataset(o.data, o.data.val_sequences, supervised, Split::kAll);
  }

  nets::CascadeMvsNet net(o.mvs);
  net->to(device);
  TrainLoop loop;
  loop.name = "train_mvs";
  loop.options = o.train;
  loop.num_workers = o.data.num_workers;
  loop.train_data = dataset.get();
  loop.val_data = val_dataset.get();
  loop.modules = {{"mvs", net.get()}};
  loop.parameters = net->parameters();
  loop.device = device;
  loop.config_yaml = o.config_yaml;
  for (size_t k = 0; k < o.mvs.num_depths.size(); ++k) loop.metric_names.push_back("stage" + std::to_string(k));
  loop.step = [&](const data::Batch& batch, bool /*training*/) {
    losses::MvsLossInputs in;
    in.ref_image = batch.image(0);
    in.K = batch.K;
    for (int f : batch.frame_ids) {
      if (f == 0) continue;
      in.src_images.push_back(batch.image(f));
      in.src_from_ref.push_back(batch.src_from_tgt(f));
    }
    if (supervised) {
      namespace F = torch::nn::functional;
      in.gt_depth = F::interpolate(batch.depth, F::InterpolateFuncOptions()
                                                    .size(std::vector<int64_t>{in.ref_image.size(2), in.ref_image.size(3)})
                                                    .mode(torch::kNearest));
    }
    nets::MvsOutput out;
    {
      // train.autocast: the feature pyramid and the cost regularisation in bfloat16, the rest of the
      // network and the loss in float32 (CascadeMvsNet keeps them so itself).
      AutocastGuard autocast(bf16, device);
      out = net->forward(in.ref_image, in.src_images, in.K, in.src_from_ref);
    }
    const auto loss = losses::mvs_loss(out, in, o.loss);
    StepOutput step;
    step.loss = loss.total;
    step.metrics = loss.stage_losses;
    return step;
  };
  return run_training(loop);
}

}  // namespace fd::train
