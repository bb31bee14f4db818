#include "fusiondepth/train/mono_trainer.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/data/kitti_odometry.h"
#include "fusiondepth/data/loader.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/pose_net.h"
#include "fusiondepth/train/checkpoint.h"

namespace fd::train {

namespace fs = std::filesystem;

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

torch::Device resolve_device(const std::string& device) {
  if (device == "auto") return torch::cuda::is_available() ? torch::Device(torch::kCUDA) : torch::Device(torch::kCPU);
  if (device == "cpu") return torch::Device(torch::kCPU);
  FD_CHECK_ARG(torch::cuda::is_available(), "train.device is '", device,
               "' but this LibTorch build has no CUDA device available");
  return torch::Device(device);
}

namespace {

// log.csv with a header; on resume, rows after the checkpoint's step are dropped.
class CsvLog {
 public:
  CsvLog(const std::string& path, const std::string& header, int64_t keep_up_to_step) : path_(path) {
    std::string content = header + "\n";
    if (keep_up_to_step >= 0 && fs::exists(path)) {
      const auto lines = io::read_lines(path);
      for (size_t i = 1; i < lines.size(); ++i) {
        const auto comma = lines[i].find(',');
        if (comma == std::string::npos) continue;
        if (std::stoll(lines[i].substr(0, comma)) <= keep_up_to_step) content += lines[i] + "\n";
      }
    }
    io::write_file_atomic(path, content);
    out_.open(path, std::ios::app);
    FD_CHECK_FILE(out_.good(), "cannot append to ", path);
  }
  void row(const std::string& line) {
    out_ << line << '\n';
    out_.flush();
    FD_CHECK_FILE(out_.good(), "cannot write ", path_, " (disk full?)");
  }

 private:
  std::string path_;
  std::ofstream out_;
};

void set_lr(torch::optim::Optimizer& optimizer, double lr) {
  for (auto& group : optimizer.param_groups()) {
    static_cast<torch::optim::AdamOptions&>(group.options()).lr(lr);
  }
}

// Keeps the newest `keep` ckpt_STEP.pt files in dir.
void prune_checkpoints(const std::string& dir, int keep) {
  std::vector<std::pair<int64_t, fs::path>> found;
  for (const auto& e : fs::directory_iterator(dir)) {
    const auto name = e.path().filename().string();
    if (name.rfind("ckpt_", 0) == 0 && e.path().extension() == ".pt") {
      try {
        found.emplace_back(std::stoll(name.substr(5)), e.path());
      } catch (const std::exception&) {
      }
    }
  }
  std::sort(found.begin(), found.end());
  for (size_t i = 0; i + static_cast<size_t>(keep) < found.size(); ++i) fs::remove(found[i].second);
}

struct Models {
  nets::DepthNet depth{nullptr};
  nets::PoseNet pose{nullptr};
  NamedModules named() {
    NamedModules m{{"depth", depth.get()}};
    if (!pose.is_empty()) m.emplace_back("pose", pose.get());
    return m;
  }
};

// L_mono of one batch; `inputs` are the (jittered) images the networks see.
losses::MonoLossResult forward_loss(Models& models, const data::Batch& batch,
                                    const std::vector<torch::Tensor>& inputs,
                                    const MonoTrainerOptions& o) {
  const auto out = models.depth->forward(inputs[batch.slot(0)]);
  losses::MonoLossInputs in;
  in.target = batch.image(0);
  in.disp = out.disp;
  in.K = batch.K;
  in.inv_K = batch.inv_K;
  for (int f : batch.frame_ids) {
    if (f == 0) continue;
    in.sources.push_back(batch.image(f));
    if (o.pose.source == "gt") {
      in.src_from_tgt.push_back(batch.src_from_tgt(f));
    } else {
      in.src_from_tgt.push_back(models.pose->forward(inputs[batch.slot(0)], inputs[batch.slot(f)], f));
    }
  }
  return losses::mono_loss(in, o.loss);
}

}  // namespace

TrainResult train_mono(const MonoTrainerOptions& o) {
  o.Check();
  core::seed_everything(o.train.seed);
  core::set_num_threads(o.train.threads);
  const auto device = resolve_device(o.train.device);
  io::create_directories(o.train.out_dir);
  if (!o.config_yaml.empty()) io::write_file_atomic((fs::path(o.train.out_dir) / "config.yaml").string(), o.config_yaml);

  data::KittiReadOptions read;
  read.require_poses = o.pose.source == "gt";
  data::KittiOdometry dataset(o.data, o.data.train_sequences, read);
  data::LoaderOptions lo;
  lo.batch_size = o.train.batch_size;
  lo.seed = o.train.seed;
  lo.num_workers = o.data.num_workers;
  data::DataLoader loader(dataset, lo);
  const int64_t per_epoch = loader.batches_per_epoch();
  const int64_t total = o.train.num_steps > 0 ? o.train.num_steps : per_epoch * o.train.epochs;
  const auto decay_step = static_cast<int64_t>(std::llround(o.train.lr_decay_at * static_cast<double>(total)));

  std::unique_ptr<data::KittiOdometry> val_dataset;
  std::unique_ptr<data::DataLoader> val_loader;
  if (o.train.val_every > 0) {
    val_dataset = std::make_unique<data::KittiOdometry>(o.data, o.data.test_sequences, read);
    data::LoaderOptions vo = lo;
    vo.shuffle = false;
    vo.num_workers = 0;
    val_loader = std::make_unique<data::DataLoader>(*val_dataset, vo);
  }

  Models models;
  models.depth = nets::DepthNet(o.depth);
  models.depth->to(device);
  std::vector<torch::Tensor> params = models.depth->parameters();
  if (o.pose.source == "posenet") {
    models.pose = nets::PoseNet(o.pose_net);
    models.pose->to(device);
    for (auto& p : models.pose->parameters()) params.push_back(p);
  }
  torch::optim::Adam optimizer(params, torch::optim::AdamOptions(o.train.lr).betas({0.9, 0.999}));

  TrainState state;
  data::Rng rng(o.train.seed ^ 0x5eed5eed5eedULL);
  state.augment_rng = rng.state();
  const std::string last = (fs::path(o.train.out_dir) / "last.pt").string();
  const bool resuming = o.train.resume && fs::exists(last);
  if (resuming) {
    auto named = models.named();
    state = load_checkpoint(last, named, &optimizer);
    rng.set_state(state.augment_rng);
    std::fprintf(stderr, "train_mono: resumed from %s at step %lld\n", last.c_str(),
                 static_cast<long long>(state.step));
  }
  CsvLog log((fs::path(o.train.out_dir) / "log.csv").string(),
             "step,epoch,loss,reprojection,automask,lr,images_per_s,val_loss,skipped", resuming ? state.step : -1);

  auto checkpoint = [&]() {
    const auto dir = fs::path(o.train.out_dir);
    const auto path = (dir / ("ckpt_" + std::to_string(state.step) + ".pt")).string();
    state.augment_rng = rng.state();
    save_checkpoint(path, models.named(), &optimizer, state);
    // last.pt: an atomic hard link to the newest checkpoint (no second copy of the weights).
    const auto tmp = (dir / "last.pt.tmp").string();
    fs::remove(tmp);
    fs::create_hard_link(path, tmp);
    fs::rename(tmp, last);
    prune_checkpoints(dir.string(), o.train.keep_checkpoints);
  };

  core::ProgressOptions po;
  po.unit = "steps";
  core::Progress progress("train_mono", total - state.step, po);  // the steps of this run
  TrainResult result;
  const auto run_start = std::chrono::steady_clock::now();
  int64_t images = 0, bad_in_row = 0, current_epoch = -1;
  double last_val = NAN;
  models.depth->train();
  if (!models.pose.is_empty()) models.pose->train();
  while (state.step < total) {
    const int64_t epoch = state.step / per_epoch;
    if (epoch != current_epoch) {
      loader.start_epoch(epoch, state.step % per_epoch);
      current_epoch = epoch;
    }
    const auto t0 = std::chrono::steady_clock::now();
    auto batch = loader.next();
    FD_CHECK(batch.has_value(), "loader ran out of batches at step ", state.step);
    auto aug = data::augment(batch->to(device), o.augment, rng);
    const double lr = state.step >= decay_step ? o.train.lr * o.train.lr_decay_factor : o.train.lr;
    set_lr(optimizer, lr);
    optimizer.zero_grad();
    auto loss = forward_loss(models, aug.batch, aug.inputs, o);
    const double value = loss.total.item<double>();
    bool good = std::isfinite(value);
    if (good) {
      loss.total.backward();
      double norm2 = 0;
      for (const auto& p : params) {
        if (p.grad().defined()) norm2 += p.grad().pow(2).sum().item<double>();
      }
      good = std::isfinite(norm2);
    }
    if (good) {
      optimizer.step();
      bad_in_row = 0;
      state.last_loss = value;
    } else {
      ++state.skipped_steps;
      ++bad_in_row;
      optimizer.zero_grad();
      std::fprintf(stderr, "\ntrain_mono: step %lld: non-finite loss or gradient (loss %g), step skipped\n",
                   static_cast<long long>(state.step), value);
      FD_CHECK(bad_in_row < o.train.max_bad_steps, bad_in_row,
               " consecutive steps with a non-finite loss or gradient at step ", state.step,
               "; stopping. The last good checkpoint is ", last);
    }
    ++state.step;
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    const double ips = static_cast<double>(aug.batch.size()) / dt;
    images += aug.batch.size();
    if (val_loader && state.step % o.train.val_every == 0) {
      torch::NoGradGuard no_grad;
      models.depth->eval();
      if (!models.pose.is_empty()) models.pose->eval();
      val_loader->start_epoch(0);
      double sum = 0;
      int n = 0;
      while (n < o.train.val_batches) {
        auto vb = val_loader->next();
        if (!vb) break;
        auto moved = vb->to(device);
        sum += forward_loss(models, moved, moved.images, o).total.item<double>();
        ++n;
      }
      last_val = n > 0 ? sum / n : NAN;
      models.depth->train();
      if (!models.pose.is_empty()) models.pose->train();
    }
    char row[256];
    std::snprintf(row, sizeof(row), "%lld,%lld,%.6g,%.6g,%.4f,%.3g,%.3f,%.6g,%lld",
                  static_cast<long long>(state.step), static_cast<long long>(epoch), value,
                  loss.reprojection.empty() ? NAN : loss.reprojection[0].item<double>(),
                  loss.automask_fraction, lr, ips, last_val, static_cast<long long>(state.skipped_steps));
    log.row(row);
    char extra[96];
    std::snprintf(extra, sizeof(extra), "loss %.4f lr %.1e %.2f img/s", value, lr, ips);
    progress.step(1, extra);
    if ((o.train.checkpoint_every > 0 && state.step % o.train.checkpoint_every == 0) || state.step == total) {
      checkpoint();
    }
  }
  progress.finish();
  result.steps = state.step;
  result.skipped_steps = state.skipped_steps;
  result.final_loss = state.last_loss;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - run_start).count();
  result.images_per_s = result.seconds > 0 ? static_cast<double>(images) / result.seconds : 0;
  result.checkpoint = last;
  if (!fs::exists(last)) checkpoint();
  return result;
}

}  // namespace fd::train
