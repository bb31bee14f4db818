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

TrainResult run_training(TrainLoop& loop) {
  const auto& o = loop.options;
  o.Check();
  FD_CHECK_ARG(loop.train_data != nullptr && loop.step, loop.name, ": no training data or step function");
  const fs::path out_dir(o.out_dir);
  // Data-parallel when launched with RANK/WORLD_SIZE (torchrun, mpirun, a scheduler): every rank
  // runs this loop on its shard; rank 0 alone writes logs and checkpoints (out_dir must be on a
  // file system all ranks see, for resume).
  DistributedOptions dist_options = distributed_options_from_environment();
  // CUDA: NCCL where built and no two ranks share a GPU (FUSIONDEPTH_DIST_BACKEND overrides).
  dist_options.device = loop.device;
  Distributed dist(dist_options);
  const bool main_rank = dist.is_main();
  std::unique_ptr<DirLock> lock;
  if (main_rank) {
    io::create_directories(out_dir.string());
    lock = std::make_unique<DirLock>(out_dir);
  }

  data::LoaderOptions lo;
  lo.batch_size = o.batch_size;
  lo.seed = o.seed;
  lo.num_workers = loop.num_workers;
  lo.rank = dist.rank();
  lo.world_size = dist.world_size();
  lo.pin_memory = loop.device.is_cuda();
  data::DataLoader loader(*loop.train_data, lo);
  const int64_t per_epoch = loader.batches_per_epoch();
  FD_CHECK_ARG(per_epoch > 0, loop.name, ": the training set (", loop.train_data->size(),
               " samples) is smaller than one batch of train.batch_size=", o.batch_size,
               dist.enabled() ? core::str_cat(" on each of ", dist.world_size(), " processes") : "");
  const int64_t total = o.num_steps > 0 ? o.num_steps : per_epoch * o.epochs;
  const auto decay_step = static_cast<int64_t>(std::llround(o.lr_decay_at * static_cast<double>(total)));
  std::unique_ptr<data::DataLoader> val_loader;
  if (o.val_every > 0) {
    FD_CHECK_ARG(loop.val_data != nullptr, loop.name, ": train.val_every > 0 needs validation data");
    data::LoaderOptions vo = lo;
    vo.shuffle = false;
    vo.num_workers = 0;
    vo.drop_last = false;
    vo.rank = 0;
    vo.world_size = 1;  // validation runs on rank 0 over the whole set
    val_loader = std::make_unique<data::DataLoader>(*loop.val_data, vo);
    FD_CHECK_ARG(val_loader->batches_per_epoch() > 0, loop.name, ": the validation set is empty");
  }

  FusedAdam optimizer(loop.parameters, torch::optim::AdamOptions(o.lr).betas({0.9, 0.999}));
  TrainState state;
  if (loop.rng) state.augment_rng = loop.rng->state();
  const std::string last = (out_dir / "last.pt").string();
  // Rank 0 decides (the others may not have looked yet when it starts writing).
  const bool resuming =
      dist.all_reduce_sum(torch::tensor(main_rank && o.resume && fs::exists(last) ? 1 : 0)).item<int>() > 0;
  // Temporary files of writes a killed run never finished (ckpt_N.pt.tmp.PID.K, last.pt.tmp).
  if (main_rank) {
    for (const auto& e : fs::directory_iterator(out_dir)) {
      if (e.path().filename().string().find(".tmp") != std::string::npos && e.is_regular_file()) fs::remove(e.path());
    }
  }
  // A fresh run over the checkpoints of an earlier run (days of training, perhaps) starts only when
  // asked to: all ranks refuse alike, before anything is written.
  std::vector<fs::path> earlier;
  if (!resuming && main_rank) earlier = checkpoints_in(out_dir);
  const bool refuse =
      dist.all_reduce_sum(torch::tensor(!earlier.empty() && !o.overwrite ? 1 : 0)).item<int>() > 0;
  FD_CHECK_ARG(!refuse, loop.name, ": ", out_dir.string(), " holds the checkpoints of an earlier run (",
               describe_checkpoints(earlier), o.resume
                   ? "), but no last.pt to resume from: start afresh over them with --overwrite (deletes them)"
                   : "): continue it with --set train.resume=true, or start afresh over it with --overwrite "
                     "(deletes them)");
  // A fresh run: checkpoints of an earlier run in out_dir would mix with this run's.
  for (const auto& path : earlier) fs::remove(path);
  // Only now: a refused run leaves the earlier run's config.yaml as it was.
  if (main_rank && !loop.config_yaml.empty()) io::write_file_atomic((out_dir / "config.yaml").string(), loop.config_yaml);
  // Each rank augments with its own stream (rank 0's is the single-process one).
  if (loop.rng && dist.rank() > 0) loop.rng->set_state(rank_stream(state.augment_rng, dist.rank()));
  if (resuming) {
    state = load_checkpoint(last, loop.modules, &optimizer);
    if (loop.rng) {
      const bool per_rank = state.augment_rng_ranks.size() == static_cast<size_t>(dist.world_size());
      loop.rng->set_state(per_rank ? state.augment_rng_ranks[static_cast<size_t>(dist.rank())]
                                   : rank_stream(state.augment_rng, dist.rank()));
    }
    if (main_rank) {
      std::fprintf(stderr, "%s: resumed from %s at step %lld\n", loop.name.c_str(), last.c_str(),
                   static_cast<long long>(state.step));
    }
  }
  // The same starting point everywhere (and the resumed one on a rank that read another file).
  std::vector<torch::Tensor> all_state;
  for (const auto& m : loop.modules) {
    for (auto& p : m.second->parameters()) all_state.push_back(p);
    for (auto& b : m.second->buffers()) all_state.push_back(b);
  }
  dist.broadcast(all_state);
  std::string header = "step,epoch,loss";
  for (const auto& m : loop.metric_names) header += "," + m;
  header += ",lr,images_per_s,val_loss,skipped";
  std::unique_ptr<CsvLog> log;
  if (main_rank) log = std::make_unique<CsvLog>((out_dir / "log.csv").string(), header, resuming ? state.step : -1);

  // Collective: every rank calls it; rank 0 writes.
  bool curve_warned = false;
  auto checkpoint = [&]() {
    const auto path = (out_dir / ("ckpt_" + std::to_string(state.step) + ".pt")).string();
    if (loop.rng) state.augment_rng = loop.rng->state();
    if (dist.enabled() && loop.rng) {
      auto slots = torch::zeros({dist.world_size()}, torch::kInt64);
      slots[dist.rank()] = static_cast<int64_t>(loop.rng->state());
      slots = dist.all_reduce_sum(slots);
      state.augment_rng_ranks.clear();
      for (int r = 0; r < dist.world_size(); ++r) state.augment_rng_ranks.push_back(static_cast<uint64_t>(slots[r].item<int64_t>()));
    }
    if (!main_rank) return;
    save_checkpoint(path, loop.modules, &optimizer, state);
    // last.pt: an atomic hard link to the newest checkpoint (no second copy of the weights).
    const auto tmp = (out_dir / "last.pt.tmp").string();
    fs::remove(tmp);
    fs::create_hard_link(path, tmp);
    fs::rename(tmp, last);
    prune_checkpoints(out_dir, o.keep_checkpoints);
    // The learning curve beside log.csv, redrawn with every checkpoint. A picture that cannot be
    // drawn (no gnuplot) is said once and costs nothing else.
    try {
      write_learning_curve((out_dir / "log.csv").string(), (out_dir / "learning_curve.png").string(),
                           loop.name + ": " + out_dir.string());
    } catch (const core::FileError& e) {
      if (!curve_warned) std::fprintf(stderr, "\n%s: warning: %s\n", loop.name.c_str(), e.what());
      curve_warned = true;
    }
  };

  // SIGINT/SIGTERM: finish the step, write a checkpoint, stop (a second signal kills at once).
  core::StopGuard stop_guard;
  core::ProgressOptions po;
  po.unit = "steps";
  if (!main_rank) po.stream = nullptr;
  core::Progress progress(loop.name, total - state.step, po);  // the steps of this run
  TrainResult result;
  const auto run_start = std::chrono::steady_clock::now();
  int64_t samples = 0, bad_in_row = 0, current_epoch = -1;
  double last_val = resuming ? state.last_val : NAN;
  set_mode(loop.modules, true);
  // Buffers (BatchNorm running statistics) are restored when a step is skipped: the forward pass
  // of a non-finite batch has already updated them.
  std::vector<torch::Tensor> buffers;
  for (const auto& m : loop.modules) {
    for (auto& b : m.second->buffers()) buffers.push_back(b);
  }
  std::vector<torch::Tensor> saved_buffers(buffers.size());
  while (state.step < total) {
    const int64_t epoch = state.step / per_epoch;
    if (epoch != current_epoch) {
      loader.start_epoch(epoch, state.step % per_epoch);
      current_epoch = epoch;
    }
    const auto t0 = std::chrono::steady_clock::now();
    auto batch = loader.next();
    FD_CHECK(batch.has_value(), "loader ran out of batches at step ", state.step);
    const double lr = state.step >= decay_step ? o.lr * o.lr_decay_factor : o.lr;
    set_lr(optimizer, lr);
    clear_gradients(loop.parameters);
    {
      torch::NoGradGuard no_grad;
      for (size_t i = 0; i < buffers.size(); ++i) saved_buffers[i] = buffers[i].clone();
    }
    auto out = loop.step(batch->to(loop.device), true);
    double value = out.loss.item<double>();
    bool good = std::isfinite(value);
    int stop = core::stop_signal();
    if (dist.enabled()) {
      // One small all-reduce decides for all ranks: the mean loss, whether any rank's loss is
      // non-finite (then every rank skips), and whether any rank was asked to stop.
      const auto agreed = dist.all_reduce_sum(
          torch::tensor({good ? value : 0.0, good ? 0.0 : 1.0, static_cast<double>(stop)}, torch::kFloat64));
      good = agreed[1].item<double>() == 0;
      value = good ? agreed[0].item<double>() / dist.world_size() : NAN;
      if (stop == 0 && agreed[2].item<double>() > 0) stop = SIGTERM;
    }
    if (good) {
      out.loss.backward();
      dist.average_gradients(loop.parameters);
      // One reduction per gradient and one synchronisation (no squared copies).
      std::vector<torch::Tensor> norms;
      for (const auto& p : loop.parameters) {
        if (p.grad().defined()) norms.push_back(p.grad().detach().norm().to(torch::kFloat64));
      }
      const double norm2 = norms.empty() ? 0.0 : torch::stack(norms).pow(2).sum().item<double>();
      good = std::isfinite(norm2);
    }
    if (good) {
      optimizer.step();
      // BatchNorm statistics follow rank 0's, as PyTorch's DDP does (broadcast_buffers).
      dist.broadcast(buffers);
      bad_in_row = 0;
      state.last_loss = value;
    } else {
      ++state.skipped_steps;
      ++bad_in_row;
      clear_gradients(loop.parameters);
      {
        torch::NoGradGuard no_grad;
        for (size_t i = 0; i < buffers.size(); ++i) buffers[i].copy_(saved_buffers[i]);
      }
      if (main_rank) {
        std::fprintf(stderr, "\n%s: step %lld: non-finite loss or gradient (loss %g), step skipped\n",
                     loop.name.c_str(), static_cast<long long>(state.step), value);
      }
      FD_CHECK(bad_in_row < o.max_bad_steps, bad_in_row,
               " consecutive steps with a non-finite loss or gradient at step ", state.step,
               "; stopping. The last good checkpoint is ", last);
    }
    ++state.step;
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    // Throughput of all ranks together.
    const double ips = static_cast<double>(batch->size() * dist.world_size()) / dt;
    samples += batch->size() * dist.world_size();
    if (main_rank && val_loader && state.step % o.val_every == 0) {
      torch::NoGradGuard no_grad;
      set_mode(loop.modules, false);
      val_loader->start_epoch(0);
      double sum = 0;
      int n = 0;
      while (n < o.val_batches) {
        auto vb = val_loader->next();
        if (!vb) break;
        sum += loop.step(vb->to(loop.device), false).loss.item<double>();
        ++n;
      }
      last_val = n > 0 ? sum / n : NAN;
      state.last_val = last_val;
      set_mode(loop.modules, true);
    }
    std::string row = std::to_string(state.step) + "," + std::to_string(epoch) + "," + format_double(value);
    for (size_t i = 0; i < loop.metric_names.size(); ++i) {
      row += "," + format_double(i < out.metrics.size() ? out.metrics[i] : NAN);
    }
    row += "," + format_double(lr) + "," + format_double(ips) + "," + format_double(last_val) + "," +
           std::to_string(state.skipped_steps);
    if (log) log->row(row);
    char extra[128];
    if (std::isfinite(last_val)) {
      std::snprintf(extra, sizeof(extra), "loss %.4f val %.4f lr %.1e %.2f img/s", value, last_val, lr, ips);
    } else {
      std::snprintf(extra, sizeof(extra), "loss %.4f lr %.1e %.2f img/s", value, lr, ips);
    }
    progress.step(1, extra);
    const bool written = (o.checkpoint_every > 0 && state.step % o.checkpoint_every == 0) || state.step == total;
    if (written) checkpoint();
    if (const int signal = stop; signal != 0 && state.step < total) {
      if (!written) checkpoint();
      progress.finish();
      throw core::Interrupted(core::str_cat(loop.name, ": ", core::signal_name(signal), " received: stopped after step ",
                                            state.step, " of ", total, " with checkpoint ", last,
                                            "; continue with --set train.resume=true"),
                              signal);
    }
  }
  progress.finish();
  const bool have_last = dist.all_reduce_sum(torch::tensor(main_rank && fs::exists(last) ? 1 : 0)).item<int>() > 0;
  if (!have_last) checkpoint();
  dist.barrier();
  result.steps = state.step;
  result.skipped_steps = state.skipped_steps;
  result.final_loss = state.last_loss;
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - run_start).count();
  result.images_per_s = result.seconds > 0 ? static_cast<double>(samples) / result.seconds : 0;
  result.checkpoint = last;
  return result;
}

}  // namespace fd::train
