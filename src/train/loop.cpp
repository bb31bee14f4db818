#include "fusiondepth/train/loop.h"

#include <ATen/autocast_mode.h>
#include <ATen/detail/CUDAHooksInterface.h>
#include <torch/torch.h>

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cerrno>
#include <csignal>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <optional>

#include "fusiondepth/core/autocast.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/core/signals.h"
#include "fusiondepth/data/loader.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/train/adam.h"
#include "fusiondepth/train/distributed.h"
#include "fusiondepth/train/learning_curve.h"

namespace fd::train {

namespace fs = std::filesystem;

void clear_gradients(const std::vector<torch::Tensor>& parameters) {
  for (auto p : parameters) p.mutable_grad().reset();
}

torch::Device select_device(const std::string& device, int cuda_devices, int local_rank) {
  FD_CHECK_ARG(cuda_devices >= 0 && local_rank >= 0, "select_device: negative device count or local rank");
  FD_CHECK_ARG(is_device_spec(device), "train.device must be auto, cpu, cuda or cuda:N, got '", device, "'");
  if (device == "cpu" || (device == "auto" && cuda_devices == 0)) return torch::Device(torch::kCPU);
  FD_CHECK_ARG(cuda_devices > 0, "train.device is '", device,
               "' but this LibTorch build has no CUDA device available");
  if (device == "auto" || device == "cuda") {
    return torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(local_rank % cuda_devices));
  }
  const int index = std::stoi(device.substr(5));
  FD_CHECK_ARG(index < cuda_devices, "train.device is '", device, "' but this process sees ", cuda_devices,
               " CUDA device(s), cuda:0 to cuda:", cuda_devices - 1);
  return torch::Device(torch::kCUDA, static_cast<c10::DeviceIndex>(index));
}

torch::Device resolve_device(const std::string& device, int local_rank) {
  const int visible = torch::cuda::is_available() ? static_cast<int>(torch::cuda::device_count()) : 0;
  return select_device(device, visible, local_rank);
}

void check_validation_split(const data::DatasetOptions& data, const TrainOptions& train) {
  FD_CHECK_ARG(train.val_every == 0 || data.val_stride > 0 || !data.val_sequences.empty(), "train.val_every=",
               train.val_every, " needs a validation set: frames held out of the training sequences "
               "(data.val_stride, e.g. 10: every 10th frame) or sequences of their own (data.val_sequences), or "
               "train.val_every=0 (the test sequences never validate)");
}

std::unique_ptr<data::KittiOdometry> make_validation_set(const data::DatasetOptions& data, const TrainOptions& train,
                                                         bool require_poses) {
  if (train.val_every == 0) return nullptr;
  check_validation_split(data, train);
  using Split = data::KittiReadOptions::Split;
  if (!data.val_sequences.empty()) {
    return std::make_unique<data::KittiOdometry>(data, data.val_sequences,
                                                 data::training_read_options(data, Split::kAll, require_poses));
  }
  return std::make_unique<data::KittiOdometry>(data, data.train_sequences,
                                               data::training_read_options(data, Split::kValidation, require_poses));
}

torch::Device resolve_training_device(const std::string& device) {
  return resolve_device(device, distributed_options_from_environment().local_rank);
}

AutocastGuard::AutocastGuard(bool enabled, const torch::Device& device) : enabled_(enabled), cuda_(device.is_cuda()) {
  if (!enabled_) return;
  if (cuda_) {
    previous_ = core::autocast_enabled(c10::DeviceType::CUDA);
    previous_type_ = core::autocast_dtype(c10::DeviceType::CUDA);
    core::set_autocast_dtype(c10::DeviceType::CUDA, at::kBFloat16);
    core::set_autocast_enabled(c10::DeviceType::CUDA, true);
  } else {
    previous_ = core::autocast_enabled(c10::DeviceType::CPU);
    previous_type_ = core::autocast_dtype(c10::DeviceType::CPU);
    core::set_autocast_dtype(c10::DeviceType::CPU, at::kBFloat16);
    core::set_autocast_enabled(c10::DeviceType::CPU, true);
  }
}

AutocastGuard::~AutocastGuard() {
  if (!enabled_) return;
  if (cuda_) {
    core::set_autocast_enabled(c10::DeviceType::CUDA, previous_);
    core::set_autocast_dtype(c10::DeviceType::CUDA, previous_type_);
  } else {
    core::set_autocast_enabled(c10::DeviceType::CPU, previous_);
    core::set_autocast_dtype(c10::DeviceType::CPU, previous_type_);
  }
  at::autocast::clear_cache();
}

std::string bf16_warning(const std::string& name, const std::string& autocast, const torch::Device& device,
                         std::optional<bool> native_bf16) {
  if (autocast != "bf16" || !native_bf16.has_value() || *native_bf16) return "";
  if (device.is_cuda()) {
    return name +
           ": warning: train.autocast is bf16 but LibTorch has no cuDNN bfloat16 convolutions on this GPU "
           "(compute capability below 8.0): they fall back to slow kernels (train.autocast: none)\n";
  }
  if (!device.is_cpu()) return "";
  return name +
         ": warning: train.autocast is bf16 but this CPU has no native bfloat16 (no avx512_bf16 or amx_bf16 in "
         "/proc/cpuinfo): oneDNN falls back to reference kernels, measured ~30x slower than float32 "
         "(train.autocast: none)\n";
}

bool autocast_enabled(const std::string& name, const std::string& autocast, const torch::Device& device) {
  if (autocast != "bf16") return false;
  const std::optional<bool> native =
      device.is_cuda() ? std::optional<bool>(at::detail::getCUDAHooks().supportsBFloat16ConvolutionWithCuDNNv8())
                       : core::cpu_has_native_bf16();
  const auto warning = bf16_warning(name, autocast, device, native);
  if (!warning.empty()) std::fputs(warning.c_str(), stderr);
  return true;
}

namespace {

// The augmentation stream of `rank` > 0 when a run starts (or resumes from a checkpoint without
// per-rank states): rank 0's state mixed with the rank (a golden-ratio multiple, so streams differ).
uint64_t rank_stream(uint64_t rank0_state, int rank) { return rank0_state ^ (0x9e3779b97f4a7c15ULL * rank); }

// log.csv with a header; on resume, rows after the checkpoint's step are dropped.
class CsvLog {
 public:
  CsvLog(const std::string& path, const std::string& header, int64_t keep_up_to_step) : path_(path) {
    std::string content = header + "\n";
    if (keep_up_to_step >= 0 && fs::exists(path)) {
      const auto lines = io::read_lines(path);
      for (size_t i = 1; i < lines.size(); ++i) {
        const auto comma = lines[i].find(',');
        if (comma == std::string::npos || comma == 0) continue;
        const std::string step = lines[i].substr(0, comma);
        if (step.find_first_not_of("0123456789") != std::string::npos) continue;  // torn line
        if (std::stoll(step) <= keep_up_to_step) content += lines[i] + "\n";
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
void prune_checkpoints(const fs::path& dir, int keep) {
  std::vector<std::pair<int64_t, fs::path>> found;
  for (const auto& e : fs::directory_iterator(dir)) {
    const auto name = e.path().filename().string();
    if (name.rfind("ckpt_", 0) != 0 || e.path().extension() != ".pt") continue;
    const std::string digits = name.substr(5, name.size() - 8);
    if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos) continue;
    found.emplace_back(std::stoll(digits), e.path());
  }
  std::sort(found.begin(), found.end());
  for (size_t i = 0; i + static_cast<size_t>(keep) < found.size(); ++i) fs::remove(found[i].second);
}

// An exclusive flock on out_dir/.lock for the lifetime of the run: two runs writing one folder
// would interleave their checkpoints and logs. The kernel releases it when the holder dies.
class DirLock {
 public:
  explicit DirLock(const fs::path& dir) {
    const auto path = (dir / ".lock").string();
    fd_ = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC, 0644);
    FD_CHECK_FILE(fd_ >= 0, "cannot create ", path, ": ", std::strerror(errno));
    if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
      const int err = errno;
      ::close(fd_);
      FD_CHECK_FILE(err != EWOULDBLOCK, "another fusiondepth run is using ", dir.string(), " (it holds ", path,
                    "); wait for it to finish or choose another train.out_dir");
      FD_CHECK_FILE(false, "cannot lock ", path, ": ", std::strerror(err));
    }
  }
  ~DirLock() { ::close(fd_); }
  DirLock(const DirLock&) = delete;
  DirLock& operator=(const DirLock&) = delete;

 private:
  int fd_ = -1;
};

void set_mode(const NamedModules& modules, bool training) {
  for (const auto& m : modules) m.second->train(training);
}

// The checkpoints a run leaves in `dir` (ckpt_N.pt and last.pt), sorted by name.
std::vector<fs::path> checkpoints_in(const fs::path& dir) {
  std::vector<fs::path> found;
  for (const auto& e : fs::directory_iterator(dir)) {
    const auto name = e.path().filename().string();
    if ((name.rfind("ckpt_", 0) == 0 && e.path().extension() == ".pt") || name == "last.pt") {
      found.push_back(e.path());
    }
  }
  std::sort(found.begin(), found.end());
  return found;
}

// "last.pt, ckpt_500.pt" (at most three names, then a count).
std::string describe_checkpoints(const std::vector<fs::path>& paths) {
  std::string names;
  for (size_t i = 0; i < paths.size() && i < 3; ++i) names += (i > 0 ? ", " : "") + paths[i].filename().string();
  if (paths.size() > 3) names += core::str_cat(" and ", paths.size() - 3, " more");
  return names;
}

std::string format_double(double v) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.6g", v);
  return buffer;
}

}  // namespace

namespace {

// One training run, step by step: what run_training does, in the order it does it.
class TrainingRun {
 public:
  explicit TrainingRun(TrainLoop& loop)
      : loop_(loop), o_(loop.options), out_dir_(o_.out_dir), last_((out_dir_ / "last.pt").string()),
        dist_(distributed_options(loop)), main_rank_(dist_.is_main()) {}

  TrainResult run() {
    lock_output();
    make_loaders();
    optimizer_ = std::make_unique<FusedAdam>(loop_.parameters, torch::optim::AdamOptions(o_.lr).betas({0.9, 0.999}));
    start_or_resume();
    open_log();
    train();
    return finish();
  }

 private:
  // Data-parallel when launched with RANK/WORLD_SIZE (torchrun, mpirun, a scheduler): every rank
  // runs this loop on its shard; rank 0 alone writes logs and checkpoints (out_dir must be on a
  // file system all ranks see, for resume).
  static DistributedOptions distributed_options(const TrainLoop& loop) {
    loop.options.Check();
    FD_CHECK_ARG(loop.train_data != nullptr && loop.step, loop.name, ": no training data or step function");
    DistributedOptions d = distributed_options_from_environment();
    // CUDA: NCCL where built and no two ranks share a GPU (FUSIONDEPTH_DIST_BACKEND overrides).
    d.device = loop.device;
    return d;
  }

  void lock_output() {
    if (!main_rank_) return;
    io::create_directories(out_dir_.string());
    lock_ = std::make_unique<DirLock>(out_dir_);
  }

  // The rank's shard of the training set; validation on rank 0 over the whole set.
  void make_loaders() {
    data::LoaderOptions lo;
    lo.batch_size = o_.batch_size;
    lo.seed = o_.seed;
    lo.num_workers = loop_.num_workers;
    lo.rank = dist_.rank();
    lo.world_size = dist_.world_size();
    lo.pin_memory = loop_.device.is_cuda();
    loader_ = std::make_unique<data::DataLoader>(*loop_.train_data, lo);
    per_epoch_ = loader_->batches_per_epoch();
    FD_CHECK_ARG(per_epoch_ > 0, loop_.name, ": the training set (", loop_.train_data->size(),
                 " samples) is smaller than one batch of train.batch_size=", o_.batch_size,
                 dist_.enabled() ? core::str_cat(" on each of ", dist_.world_size(), " processes") : "");
    total_ = o_.num_steps > 0 ? o_.num_steps : per_epoch_ * o_.epochs;
    decay_step_ = static_cast<int64_t>(std::llround(o_.lr_decay_at * static_cast<double>(total_)));
    if (o_.val_every > 0) {
      FD_CHECK_ARG(loop_.val_data != nullptr, loop_.name, ": train.val_every > 0 needs validation data");
      data::LoaderOptions vo = lo;
      vo.shuffle = false;
      vo.num_workers = 0;
      vo.drop_last = false;
      vo.rank = 0;
      vo.world_size = 1;
      val_loader_ = std::make_unique<data::DataLoader>(*loop_.val_data, vo);
      FD_CHECK_ARG(val_loader_->batches_per_epoch() > 0, loop_.name, ": the validation set is empty");
    }
  }

  // Resume from last.pt, or start afresh (refusing over an earlier run's checkpoints unless told);
  // then every rank holds the same weights.
  void start_or_resume() {
    if (loop_.rng) state_.augment_rng = loop_.rng->state();
    // Rank 0 decides (the others may not have looked yet when it starts writing).
    resuming_ =
        dist_.all_reduce_sum(torch::tensor(main_rank_ && o_.resume && fs::exists(last_) ? 1 : 0)).item<int>() > 0;
    // Temporary files of writes a killed run never finished (ckpt_N.pt.tmp.PID.K, last.pt.tmp).
    if (main_rank_) {
      for (const auto& e : fs::directory_iterator(out_dir_)) {
        if (e.path().filename().string().find(".tmp") != std::string::npos && e.is_regular_file()) fs::remove(e.path());
      }
    }
    // A fresh run over the checkpoints of an earlier run (days of training, perhaps) starts only when
    // asked to: all ranks refuse alike, before anything is written.
    std::vector<fs::path> earlier;
    if (!resuming_ && main_rank_) earlier = checkpoints_in(out_dir_);
    const bool refuse =
        dist_.all_reduce_sum(torch::tensor(!earlier.empty() && !o_.overwrite ? 1 : 0)).item<int>() > 0;
    FD_CHECK_ARG(!refuse, loop_.name, ": ", out_dir_.string(), " holds the checkpoints of an earlier run (",
                 describe_checkpoints(earlier), o_.resume
                     ? "), but no last.pt to resume from: start afresh over them with --overwrite (deletes them)"
                     : "): continue it with --set train.resume=true, or start afresh over it with --overwrite "
                       "(deletes them)");
    // A fresh run: checkpoints of an earlier run in out_dir would mix with this run's.
    for (const auto& path : earlier) fs::remove(path);
    // Only now: a refused run leaves the earlier run's config.yaml as it was.
    if (main_rank_ && !loop_.config_yaml.empty()) {
      io::write_file_atomic((out_dir_ / "config.yaml").string(), loop_.config_yaml);
    }
    // Each rank augments with its own stream (rank 0's is the single-process one).
    if (loop_.rng && dist_.rank() > 0) loop_.rng->set_state(rank_stream(state_.augment_rng, dist_.rank()));
    if (resuming_) {
      state_ = load_checkpoint(last_, loop_.modules, optimizer_.get());
      if (loop_.rng) {
        const bool per_rank = state_.augment_rng_ranks.size() == static_cast<size_t>(dist_.world_size());
        loop_.rng->set_state(per_rank ? state_.augment_rng_ranks[static_cast<size_t>(dist_.rank())]
                                      : rank_stream(state_.augment_rng, dist_.rank()));
      }
      if (main_rank_) {
        std::fprintf(stderr, "%s: resumed from %s at step %lld\n", loop_.name.c_str(), last_.c_str(),
                     static_cast<long long>(state_.step));
      }
    }
    // The same starting point everywhere (and the resumed one on a rank that read another file).
    std::vector<torch::Tensor> all_state;
    for (const auto& m : loop_.modules) {
      for (auto& p : m.second->parameters()) all_state.push_back(p);
      for (auto& b : m.second->buffers()) all_state.push_back(b);
    }
    dist_.broadcast(all_state);
  }

  void open_log() {
    std::string header = "step,epoch,loss";
    for (const auto& m : loop_.metric_names) header += "," + m;
    header += ",lr,images_per_s,val_loss,skipped";
    if (main_rank_) {
      log_ = std::make_unique<CsvLog>((out_dir_ / "log.csv").string(), header, resuming_ ? state_.step : -1);
    }
  }

  // Collective: every rank calls it; rank 0 writes ckpt_STEP.pt, last.pt and the learning curve.
  void checkpoint() {
    const auto path = (out_dir_ / ("ckpt_" + std::to_string(state_.step) + ".pt")).string();
    if (loop_.rng) state_.augment_rng = loop_.rng->state();
    if (dist_.enabled() && loop_.rng) {
      auto slots = torch::zeros({dist_.world_size()}, torch::kInt64);
      slots[dist_.rank()] = static_cast<int64_t>(loop_.rng->state());
      slots = dist_.all_reduce_sum(slots);
      state_.augment_rng_ranks.clear();
      for (int r = 0; r < dist_.world_size(); ++r) {
        state_.augment_rng_ranks.push_back(static_cast<uint64_t>(slots[r].item<int64_t>()));
      }
    }
    if (!main_rank_) return;
    save_checkpoint(path, loop_.modules, optimizer_.get(), state_);
    // last.pt: an atomic hard link to the newest checkpoint (no second copy of the weights).
    const auto tmp = (out_dir_ / "last.pt.tmp").string();
    fs::remove(tmp);
    fs::create_hard_link(path, tmp);
    fs::rename(tmp, last_);
    prune_checkpoints(out_dir_, o_.keep_checkpoints);
    // The learning curve beside log.csv, redrawn with every checkpoint. A picture that cannot be
    // drawn (no gnuplot) is said once and costs nothing else.
    try {
      write_learning_curve((out_dir_ / "log.csv").string(), (out_dir_ / "learning_curve.png").string(),
                           loop_.name + ": " + out_dir_.string());
    } catch (const core::FileError& e) {
      if (!curve_warned_) std::fprintf(stderr, "\n%s: warning: %s\n", loop_.name.c_str(), e.what());
      curve_warned_ = true;
    }
  }

  struct StepOutcome {
    double loss = NAN;  // mean over the ranks; NaN when the step was skipped
    std::vector<double> metrics;
    int stop = 0;       // the signal any rank was asked to stop with, or 0
  };

  // One optimisation step on `batch`. A non-finite loss or gradient on any rank skips the step on
  // every rank, with the BatchNorm statistics restored (the forward pass has already updated them).
  StepOutcome optimise(const data::Batch& batch, double lr) {
    set_lr(*optimizer_, lr);
    clear_gradients(loop_.parameters);
    {
      torch::NoGradGuard no_grad;
      for (size_t i = 0; i < buffers_.size(); ++i) saved_buffers_[i] = buffers_[i].clone();
    }
    auto out = loop_.step(batch.to(loop_.device), true);
    StepOutcome r;
    r.metrics = out.metrics;
    double value = out.loss.item<double>();
    bool good = std::isfinite(value);
    r.stop = core::stop_signal();
    if (dist_.enabled()) {
      // One small all-reduce decides for all ranks: the mean loss, whether any rank's loss is
      // non-finite (then every rank skips), and whether any rank was asked to stop.
      const auto agreed = dist_.all_reduce_sum(
          torch::tensor({good ? value : 0.0, good ? 0.0 : 1.0, static_cast<double>(r.stop)}, torch::kFloat64));
      good = agreed[1].item<double>() == 0;
      value = good ? agreed[0].item<double>() / dist_.world_size() : NAN;
      if (r.stop == 0 && agreed[2].item<double>() > 0) r.stop = SIGTERM;
    }
    if (good) {
      out.loss.backward();
      dist_.average_gradients(loop_.parameters);
      // One reduction per gradient and one synchronisation (no squared copies).
      std::vector<torch::Tensor> norms;
      for (const auto& p : loop_.parameters) {
        if (p.grad().defined()) norms.push_back(p.grad().detach().norm().to(torch::kFloat64));
      }
      const double norm2 = norms.empty() ? 0.0 : torch::stack(norms).pow(2).sum().item<double>();
      good = std::isfinite(norm2);
    }
    r.loss = value;
    if (good) {
      optimizer_->step();
      // BatchNorm statistics follow rank 0's, as PyTorch's DDP does (broadcast_buffers).
      dist_.broadcast(buffers_);
      bad_in_row_ = 0;
      state_.last_loss = value;
      return r;
    }
    ++state_.skipped_steps;
    ++bad_in_row_;
    clear_gradients(loop_.parameters);
    {
      torch::NoGradGuard no_grad;
      for (size_t i = 0; i < buffers_.size(); ++i) buffers_[i].copy_(saved_buffers_[i]);
    }
    if (main_rank_) {
      std::fprintf(stderr, "\n%s: step %lld: non-finite loss or gradient (loss %g), step skipped\n",
                   loop_.name.c_str(), static_cast<long long>(state_.step), value);
    }
    FD_CHECK(bad_in_row_ < o_.max_bad_steps, bad_in_row_,
             " consecutive steps with a non-finite loss or gradient at step ", state_.step,
             "; stopping. The last good checkpoint is ", last_);
    return r;
  }

  // The mean loss of train.val_batches validation batches (rank 0), in eval mode.
  double validate() {
    torch::NoGradGuard no_grad;
    set_mode(loop_.modules, false);
    val_loader_->start_epoch(0);
    double sum = 0;
    int n = 0;
    while (n < o_.val_batches) {
      auto vb = val_loader_->next();
      if (!vb) break;
      sum += loop_.step(vb->to(loop_.device), false).loss.item<double>();
      ++n;
    }
    set_mode(loop_.modules, true);
    return n > 0 ? sum / n : NAN;
  }

  // log.csv's row and the progress line of the step just done.
  void report(int64_t epoch, const StepOutcome& r, double lr, double ips) {
    std::string row = std::to_string(state_.step) + "," + std::to_string(epoch) + "," + format_double(r.loss);
    for (size_t i = 0; i < loop_.metric_names.size(); ++i) {
      row += "," + format_double(i < r.metrics.size() ? r.metrics[i] : NAN);
    }
    row += "," + format_double(lr) + "," + format_double(ips) + "," + format_double(last_val_) + "," +
           std::to_string(state_.skipped_steps);
    if (log_) log_->row(row);
    char extra[128];
    if (std::isfinite(last_val_)) {
      std::snprintf(extra, sizeof(extra), "loss %.4f val %.4f lr %.1e %.2f img/s", r.loss, last_val_, lr, ips);
    } else {
      std::snprintf(extra, sizeof(extra), "loss %.4f lr %.1e %.2f img/s", r.loss, lr, ips);
    }
    progress_->step(1, extra);
  }

  // Steps to the end, with validation, logging and checkpoints; SIGINT/SIGTERM finish the step,
  // write a checkpoint and stop (a second signal kills at once).
  void train() {
    core::StopGuard stop_guard;
    core::ProgressOptions po;
    po.unit = "steps";
    if (!main_rank_) po.stream = nullptr;
    progress_ = std::make_unique<core::Progress>(loop_.name, total_ - state_.step, po);  // the steps of this run
    run_start_ = std::chrono::steady_clock::now();
    last_val_ = resuming_ ? state_.last_val : NAN;
    set_mode(loop_.modules, true);
    for (const auto& m : loop_.modules) {
      for (auto& b : m.second->buffers()) buffers_.push_back(b);
    }
    saved_buffers_.resize(buffers_.size());
    int64_t current_epoch = -1;
    while (state_.step < total_) {
      const int64_t epoch = state_.step / per_epoch_;
      if (epoch != current_epoch) {
        loader_->start_epoch(epoch, state_.step % per_epoch_);
        current_epoch = epoch;
      }
      const auto t0 = std::chrono::steady_clock::now();
      auto batch = loader_->next();
      FD_CHECK(batch.has_value(), "loader ran out of batches at step ", state_.step);
      const double lr = state_.step >= decay_step_ ? o_.lr * o_.lr_decay_factor : o_.lr;
      const auto outcome = optimise(*batch, lr);
      ++state_.step;
      const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      // Throughput of all ranks together.
      const double ips = static_cast<double>(batch->size() * dist_.world_size()) / dt;
      samples_ += batch->size() * dist_.world_size();
      if (main_rank_ && val_loader_ && state_.step % o_.val_every == 0) {
        last_val_ = validate();
        state_.last_val = last_val_;
      }
      report(epoch, outcome, lr, ips);
      const bool written = (o_.checkpoint_every > 0 && state_.step % o_.checkpoint_every == 0) || state_.step == total_;
      if (written) checkpoint();
      if (const int signal = outcome.stop; signal != 0 && state_.step < total_) {
        if (!written) checkpoint();
        progress_->finish();
        throw core::Interrupted(core::str_cat(loop_.name, ": ", core::signal_name(signal),
                                              " received: stopped after step ", state_.step, " of ", total_,
                                              " with checkpoint ", last_, "; continue with --set train.resume=true"),
                                signal);
      }
    }
    progress_->finish();
  }

  // A run resumed at its end still leaves last.pt; all ranks leave together.
  TrainResult finish() {
    const bool have_last =
        dist_.all_reduce_sum(torch::tensor(main_rank_ && fs::exists(last_) ? 1 : 0)).item<int>() > 0;
    if (!have_last) checkpoint();
    dist_.barrier();
    TrainResult result;
    result.steps = state_.step;
    result.skipped_steps = state_.skipped_steps;
    result.final_loss = state_.last_loss;
    result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - run_start_).count();
    result.images_per_s = result.seconds > 0 ? static_cast<double>(samples_) / result.seconds : 0;
    result.checkpoint = last_;
    return result;
  }

  TrainLoop& loop_;
  const TrainOptions& o_;
  const fs::path out_dir_;
  const std::string last_;
  Distributed dist_;
  const bool main_rank_;
  std::unique_ptr<DirLock> lock_;
  std::unique_ptr<data::DataLoader> loader_, val_loader_;
  int64_t per_epoch_ = 0, total_ = 0, decay_step_ = 0;
  std::unique_ptr<FusedAdam> optimizer_;
  TrainState state_;
  bool resuming_ = false;
  std::unique_ptr<CsvLog> log_;
  std::unique_ptr<core::Progress> progress_;
  bool curve_warned_ = false;
  std::vector<torch::Tensor> buffers_, saved_buffers_;
  std::chrono::steady_clock::time_point run_start_ = std::chrono::steady_clock::now();
  int64_t samples_ = 0, bad_in_row_ = 0;
  double last_val_ = NAN;
};

}  // namespace

TrainResult run_training(TrainLoop& loop) { return TrainingRun(loop).run(); }

}  // namespace fd::train
