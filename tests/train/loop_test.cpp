#include <gtest/gtest.h>
#include <ATen/autocast_mode.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <csignal>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <sstream>

#include "fusiondepth/core/autocast.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/core/signals.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/train/adam.h"
#include "fusiondepth/train/distributed.h"
#include "fusiondepth/train/learning_curve.h"
#include "fusiondepth/train/loop.h"
#include "test_utils.h"

namespace fd::train {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;

// train.autocast: bf16 turns autocast on; the one-line warning is for a CPU that /proc/cpuinfo says
// lacks native bfloat16 or a GPU without cuDNN bfloat16 convolutions only (not for none, a capable
// device or an unknown CPU), and this machine gets it exactly when its own cpuinfo says so. The
// guard turns autocast on and restores the state.
TEST(Autocast, EnabledForBf16WarnsOnlyWithoutNativeBfloat16) {
  const torch::Device cpu(torch::kCPU), cuda(torch::kCUDA, 0);
  const std::string line =
      "train_x: warning: train.autocast is bf16 but this CPU has no native bfloat16 (no avx512_bf16 or amx_bf16 "
      "in /proc/cpuinfo): oneDNN falls back to reference kernels, measured ~30x slower than float32 "
      "(train.autocast: none)\n";
  EXPECT_EQ(bf16_warning("train_x", "bf16", cpu, false), line);
  EXPECT_EQ(bf16_warning("train_x", "bf16", cpu, true), "");
  EXPECT_EQ(bf16_warning("train_x", "bf16", cpu, std::nullopt), "");
  EXPECT_EQ(bf16_warning("train_x", "bf16", cuda, true), "");
  EXPECT_EQ(bf16_warning("train_x", "bf16", cuda, std::nullopt), "");
  EXPECT_EQ(bf16_warning("train_x", "none", cuda, false), "");
  EXPECT_EQ(bf16_warning("train_x", "bf16", cuda, false),
            "train_x: warning: train.autocast is bf16 but LibTorch has no cuDNN bfloat16 convolutions on this GPU "
            "(compute capability below 8.0): they fall back to slow kernels (train.autocast: none)\n");
  EXPECT_EQ(bf16_warning("train_x", "none", cpu, false), "");

  ::testing::internal::CaptureStderr();
  EXPECT_FALSE(autocast_enabled("train_x", "none", cpu));
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
  ::testing::internal::CaptureStderr();
  EXPECT_TRUE(autocast_enabled("train_x", "bf16", cpu));
  EXPECT_EQ(::testing::internal::GetCapturedStderr(),
            bf16_warning("train_x", "bf16", cpu, core::cpu_has_native_bf16()));
  ASSERT_FALSE(core::autocast_enabled(c10::DeviceType::CPU));
  {
    AutocastGuard on(true, cpu);
    EXPECT_TRUE(core::autocast_enabled(c10::DeviceType::CPU));
    EXPECT_EQ(torch::mm(torch::ones({2, 2}), torch::ones({2, 2})).scalar_type(), torch::kBFloat16);
    AutocastGuard off(false, cpu);
    EXPECT_TRUE(core::autocast_enabled(c10::DeviceType::CPU));
  }
  EXPECT_FALSE(core::autocast_enabled(c10::DeviceType::CPU));
}

// Every process of a data-parallel launch takes the GPU of its LOCAL_RANK ("auto"/"cuda"; modulo
// the visible count, and cuda:0 when each process sees one GPU); "cuda:N" is the same device for
// all; CPU without CUDA for "auto"; asking for CUDA without one, or past the visible devices, fails
// naming the value. resolve_device() on this machine agrees with its CUDA count.
TEST(Devices, EachLocalRankTakesItsOwnGpu) {
  const torch::Device cpu(torch::kCPU);
  EXPECT_EQ(select_device("cpu", 4, 3), cpu);
  EXPECT_EQ(select_device("auto", 0, 0), cpu);
  EXPECT_EQ(select_device("auto", 0, 3), cpu);
  for (int rank = 0; rank < 4; ++rank) {
    EXPECT_EQ(select_device("auto", 4, rank), torch::Device(torch::kCUDA, rank));
    EXPECT_EQ(select_device("cuda", 4, rank), torch::Device(torch::kCUDA, rank));
    EXPECT_EQ(select_device("cuda", 1, rank), torch::Device(torch::kCUDA, 0));
    EXPECT_EQ(select_device("cuda:2", 4, rank), torch::Device(torch::kCUDA, 2));
  }
  EXPECT_EQ(select_device("cuda", 2, 3), torch::Device(torch::kCUDA, 1));  // two processes per GPU
  EXPECT_EQ(select_device("cuda:11", 12), torch::Device(torch::kCUDA, 11));
  EXPECT_NE(error_of([] { select_device("cuda", 0); }).find("'cuda' but this LibTorch build has no CUDA"),
            std::string::npos);
  EXPECT_NE(error_of([] { select_device("cuda:1", 0); }).find("'cuda:1'"), std::string::npos);
  EXPECT_NE(error_of([] { select_device("cuda:2", 2); }).find("'cuda:2' but this process sees 2 CUDA device(s), "
                                                            "cuda:0 to cuda:1"),
            std::string::npos);
  EXPECT_NE(error_of([] { select_device("gpu", 2); }).find("train.device must be auto, cpu, cuda or cuda:N, got 'gpu'"),
            std::string::npos);
  EXPECT_NE(error_of([] { select_device("cuda:99999", 2); }).find("got 'cuda:99999'"), std::string::npos);
  EXPECT_NE(error_of([] { select_device("cuda", 2, -1); }).find("negative"), std::string::npos);

  const int visible = torch::cuda::is_available() ? static_cast<int>(torch::cuda::device_count()) : 0;
  EXPECT_EQ(resolve_device("auto", 1), select_device("auto", visible, 1));
  EXPECT_EQ(resolve_device("cpu"), cpu);
}

// The collective backend: NCCL for a CUDA device where the build has it, Gloo otherwise or when
// asked; asking for NCCL without it or off CUDA fails naming FUSIONDEPTH_DIST_BACKEND, before any
// rendezvous (so the launch fails at once, not after a timeout); a bad value in the environment
// fails naming the variable. This Debian build (CPU LibTorch) has no NCCL.
TEST(Distributed, BackendIsNcclOnCudaWhereBuiltElseGloo) {
  const torch::Device cpu(torch::kCPU), cuda(torch::kCUDA, 1);
  EXPECT_EQ(select_backend("auto", cpu, true), "gloo");
  EXPECT_EQ(select_backend("auto", cuda, true), "nccl");
  EXPECT_EQ(select_backend("auto", cuda, false), "gloo");
  EXPECT_EQ(select_backend("gloo", cuda, true), "gloo");
  EXPECT_EQ(select_backend("gloo", cpu, false), "gloo");
  EXPECT_EQ(select_backend("nccl", cuda, true), "nccl");
  EXPECT_NE(error_of([&] { select_backend("nccl", cuda, false); }).find("FUSIONDEPTH_DIST_BACKEND=nccl, but this build has no NCCL"),
            std::string::npos);
  EXPECT_NE(error_of([&] { select_backend("nccl", cpu, true); }).find("needs a CUDA device, but training runs on cpu"),
            std::string::npos);
  EXPECT_NE(error_of([&] { select_backend("mpi", cpu, true); }).find("FUSIONDEPTH_DIST_BACKEND='mpi' is not one of auto, gloo, nccl"),
            std::string::npos);
#if !defined(USE_C10D_NCCL)
  EXPECT_FALSE(nccl_built());
#endif
  // NCCL cannot put two processes on one GPU: "auto" falls back to Gloo, "nccl" is refused.
  EXPECT_EQ(select_backend("auto", cuda, true, /*gpu_shared=*/true), "gloo");
  EXPECT_NE(error_of([&] { select_backend("nccl", cuda, true, true); }).find("needs one GPU per process"),
            std::string::npos);
  // Who shares is what the ranks post at the rendezvous: the host and the GPU, named as
  // CUDA_VISIBLE_DEVICES names it where set (a scheduler's narrowing: cuda:0 on every rank, each
  // its own GPU), else by index.
  EXPECT_EQ(gpu_identity("n1", nullptr, 1), "n1/1");
  EXPECT_EQ(gpu_identity("n1", "3", 0), "n1/3");
  EXPECT_EQ(gpu_identity("n1", "2, 5 ,GPU-8f1c", 1), "n1/5");
  EXPECT_EQ(gpu_identity("n1", "2, 5 ,GPU-8f1c", 2), "n1/GPU-8f1c");
  EXPECT_EQ(gpu_identity("n1", "2,5", 2), "n1/2");  // past the list: the index
  EXPECT_EQ(gpu_identity("n1", "", 0), "n1/0");
  EXPECT_EQ(gpu_identity("n1", "4,,6", 1), "n1/1");
  // Narrowed to one GPU each: four ranks on cuda:0 of one host, none shared.
  std::vector<std::string> narrowed;
  for (const char* v : {"0", "1", "2", "3"}) narrowed.push_back(gpu_identity("n1", v, 0));
  EXPECT_FALSE(identities_repeat(narrowed));
  // Every GPU visible: local ranks 0-3 on cuda:(r mod 2) share; on cuda:r they do not; the
  // same index on two hosts is two GPUs.
  EXPECT_TRUE(identities_repeat({gpu_identity("n1", nullptr, 0), gpu_identity("n1", nullptr, 1),
                                 gpu_identity("n1", nullptr, 0), gpu_identity("n1", nullptr, 1)}));
  EXPECT_FALSE(identities_repeat({"n1/0", "n1/1", "n1/2", "n1/3"}));
  EXPECT_FALSE(identities_repeat({"n1/0", "n2/0"}));
  EXPECT_TRUE(identities_repeat({"n1/0", "n2/0", "n1/0"}));
  EXPECT_FALSE(identities_repeat({"n1/0"}));

  DistributedOptions two;
  two.world_size = 2;
  two.master_port = 1;  // never reached: the backend is refused first
  two.backend = "nccl";
  const std::string refused = error_of([&] { Distributed d(two); });
  EXPECT_NE(refused.find(nccl_built() ? "needs a CUDA device" : "has no NCCL"), std::string::npos) << refused;
  EXPECT_EQ(Distributed(DistributedOptions{}).backend(), "none");

  ::setenv("FUSIONDEPTH_DIST_BACKEND", "gloo", 1);
  EXPECT_EQ(distributed_options_from_environment().backend, "gloo");
  EXPECT_EQ(distributed_options_from_environment().local_world_size, 0);
  ::setenv("FUSIONDEPTH_DIST_BACKEND", "NCCL", 1);
  EXPECT_NE(error_of([] { distributed_options_from_environment(); }).find("FUSIONDEPTH_DIST_BACKEND='NCCL'"),
            std::string::npos);
  ::unsetenv("FUSIONDEPTH_DIST_BACKEND");
  EXPECT_EQ(distributed_options_from_environment().backend, "auto");
}

// Samples carry their index as a 1x1 "image".
class TinyDataset : public data::Dataset {
 public:
  size_t size() const override { return 8; }
  data::Sample get(size_t i) const override {
    data::Sample s;
    s.frame_ids = {0};
    s.images = {torch::full({1, 1, 1}, static_cast<float>(i + 1))};
    s.K = torch::eye(4);
    s.sequence = "00";
    s.frame = static_cast<int>(i);
    return s;
  }
};

struct Net : torch::nn::Module {
  Net() {
    linear = register_module("linear", torch::nn::Linear(1, 1));
    bn = register_module("bn", torch::nn::BatchNorm1d(1));
  }
  torch::Tensor forward(const torch::Tensor& x) { return linear(bn(x)); }
  torch::nn::Linear linear{nullptr};
  torch::nn::BatchNorm1d bn{nullptr};
};

// Non-finite losses: the step is skipped and counted, the weights and the BatchNorm statistics
// stay as they were, and after train.max_bad_steps in a row the run stops with the checkpoint path.
TEST(TrainLoop, SkipsNonFiniteStepsAndStopsAfterTooMany) {
  const auto dir = temp_dir();
  TinyDataset dataset;
  auto net = std::make_shared<Net>();
  TrainLoop loop;
  loop.name = "loop_test";
  loop.options.out_dir = dir;
  loop.options.batch_size = 2;
  loop.options.num_steps = 6;
  loop.options.lr = 1e-2;
  loop.options.checkpoint_every = 0;
  loop.options.max_bad_steps = 3;
  loop.num_workers = 0;
  loop.train_data = &dataset;
  loop.modules = {{"net", net.get()}};
  loop.parameters = net->parameters();
  std::vector<int> poison;  // steps (0-based calls) whose loss is NaN
  int calls = 0;
  loop.step = [&](const data::Batch& batch, bool) {
    const int call = calls++;
    auto x = batch.images[0].view({-1, 1});
    auto loss = net->forward(x).pow(2).mean();
    const bool bad = std::find(poison.begin(), poison.end(), call) != poison.end();
    StepOutput out;
    out.loss = bad ? loss * std::nan("") : loss;
    return out;
  };
  // Steps 2 and 3 are poisoned: both skipped, training goes on.
  poison = {2, 3};
  const auto r = run_training(loop);
  EXPECT_EQ(r.steps, 6);
  EXPECT_EQ(r.skipped_steps, 2);
  EXPECT_TRUE(std::isfinite(r.final_loss));
  EXPECT_TRUE(torch::isfinite(net->bn->running_mean).all().item<bool>());
  EXPECT_TRUE(torch::isfinite(net->linear->weight).all().item<bool>());
  const auto log = io::read_lines(dir + "/log.csv");
  ASSERT_EQ(log.size(), 7u);
  EXPECT_NE(log[4].find("nan"), std::string::npos) << log[4];  // step 3's loss is logged as nan
  EXPECT_EQ(log[6].substr(log[6].rfind(',') + 1), "2");        // skipped count
  // The learning curve is drawn beside log.csv with the checkpoint (the NaN steps left out).
  EXPECT_EQ(io::read_image_size(dir + "/learning_curve.png").width, 800);

  // A skipped step leaves weights and BatchNorm statistics untouched.
  {
    auto fresh = std::make_shared<Net>();
    TrainLoop one = loop;
    one.options.out_dir = dir + "/one";
    one.options.num_steps = 1;
    one.modules = {{"net", fresh.get()}};
    one.parameters = fresh->parameters();
    auto weight = fresh->linear->weight.detach().clone();
    auto mean = fresh->bn->running_mean.clone();
    one.step = [&](const data::Batch& batch, bool) {
      StepOutput out;
      out.loss = fresh->forward(batch.images[0].view({-1, 1})).pow(2).mean() * std::nan("");
      return out;
    };
    const auto skipped = run_training(one);
    EXPECT_EQ(skipped.skipped_steps, 1);
    EXPECT_TRUE(torch::equal(fresh->linear->weight, weight));
    EXPECT_TRUE(torch::equal(fresh->bn->running_mean, mean));
  }

  // Three in a row: the run stops and names the last good checkpoint.
  calls = 0;
  poison = {1, 2, 3, 4, 5};
  loop.options.out_dir = dir + "/stop";
  const auto msg = error_of([&] { run_training(loop); });
  EXPECT_NE(msg.find("3 consecutive steps with a non-finite loss"), std::string::npos) << msg;
  EXPECT_NE(msg.find("last.pt"), std::string::npos) << msg;

  // With periodic checkpoints, the one named in the message is intact and holds finite weights.
  calls = 0;
  poison = {3, 4, 5, 6, 7, 8};
  loop.options.out_dir = dir + "/stop_ckpt";
  loop.options.num_steps = 12;
  loop.options.checkpoint_every = 2;
  const auto msg2 = error_of([&] { run_training(loop); });
  EXPECT_NE(msg2.find(dir + "/stop_ckpt/last.pt"), std::string::npos) << msg2;
  auto restored = std::make_shared<Net>();
  NamedModules named{{"net", restored.get()}};
  const auto state = load_checkpoint(dir + "/stop_ckpt/last.pt", named, nullptr);
  EXPECT_GE(state.step, 2);
  EXPECT_TRUE(torch::isfinite(restored->linear->weight).all().item<bool>());
  EXPECT_TRUE(torch::isfinite(restored->bn->running_mean).all().item<bool>());
}

// SIGINT/SIGTERM during a step: the step finishes, a checkpoint is written (none is due with
// checkpoint_every = 0), Interrupted carries the signal, and resuming reaches the loss curve of an
// uninterrupted run; outside the loop the previous handlers are back.
TEST(TrainLoop, StopsCleanlyOnSigintAndSigtermAndResumes) {
  const auto dir = temp_dir();
  TinyDataset dataset;
  auto make_loop = [&](std::shared_ptr<Net> net, const std::string& out, int raise_at, int signal) {
    TrainLoop loop;
    loop.name = "signal_test";
    loop.options.out_dir = out;
    loop.options.batch_size = 2;
    loop.options.num_steps = 6;
    loop.options.lr = 1e-2;
    loop.options.checkpoint_every = 0;
    loop.options.seed = 3;
    loop.num_workers = 0;
    loop.train_data = &dataset;
    loop.modules = {{"net", net.get()}};
    loop.parameters = net->parameters();
    auto calls = std::make_shared<int>(0);
    loop.step = [net, calls, raise_at, signal](const data::Batch& batch, bool) {
      if ((*calls)++ == raise_at) std::raise(signal);
      StepOutput out;
      out.loss = net->forward(batch.images[0].view({-1, 1})).pow(2).mean();
      return out;
    };
    return loop;
  };
  torch::manual_seed(1);
  auto reference_net = std::make_shared<Net>();
  auto reference = make_loop(reference_net, dir + "/ref", -1, 0);
  run_training(reference);
  for (const int signal : {SIGINT, SIGTERM}) {
    std::signal(signal, SIG_DFL);  // whatever the test runner left (an ignored SIGINT stays ignored)
    const auto out = dir + "/" + core::signal_name(signal);
    torch::manual_seed(1);
    auto net = std::make_shared<Net>();
    auto loop = make_loop(net, out, 2, signal);
    int caught = 0;
    std::string what;
    try {
      run_training(loop);
    } catch (const core::Interrupted& e) {
      caught = e.signal();
      what = e.what();
    }
    EXPECT_EQ(caught, signal);
    EXPECT_NE(what.find(core::signal_name(signal) + " received: stopped after step 3 of 6"), std::string::npos) << what;
    struct sigaction now {};
    sigaction(signal, nullptr, &now);
    EXPECT_EQ(now.sa_handler, SIG_DFL) << "handler not restored";
    ASSERT_TRUE(std::filesystem::exists(out + "/last.pt"));
    auto resumed = make_loop(net, out, -1, 0);
    resumed.options.resume = true;
    EXPECT_EQ(run_training(resumed).steps, 6);
    EXPECT_EQ(io::read_lines(out + "/log.csv").size(), 7u);
    EXPECT_TRUE(torch::equal(net->linear->weight, reference_net->linear->weight)) << core::signal_name(signal);
  }
}

// A run that does not resume never deletes the checkpoints of an earlier run in its out_dir: it
// refuses with one message naming the folder, the files and both choices, before it writes
// anything. train.overwrite starts afresh over them; train.resume continues them.
TEST(TrainLoop, RefusesToStartAfreshOverCheckpointsUnlessTold) {
  const auto dir = temp_dir() + "/run";
  TinyDataset dataset;
  auto net = std::make_shared<Net>();
  TrainLoop loop;
  loop.name = "safety_test";
  loop.options.out_dir = dir;
  loop.options.batch_size = 2;
  loop.options.num_steps = 4;
  loop.options.checkpoint_every = 2;
  loop.num_workers = 0;
  loop.train_data = &dataset;
  loop.modules = {{"net", net.get()}};
  loop.parameters = net->parameters();
  int calls = 0;
  loop.step = [&](const data::Batch& batch, bool) {
    ++calls;
    StepOutput out;
    out.loss = net->forward(batch.images[0].view({-1, 1})).pow(2).mean();
    return out;
  };
  loop.config_yaml = "first run\n";
  EXPECT_EQ(run_training(loop).steps, 4);
  namespace fs = std::filesystem;
  ASSERT_TRUE(fs::exists(dir + "/last.pt"));
  ASSERT_TRUE(fs::exists(dir + "/ckpt_4.pt"));
  const auto slurp = [](const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    return std::string((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  };
  const auto last_bytes = slurp(dir + "/last.pt");
  const auto log_before = io::read_lines(dir + "/log.csv");

  calls = 0;
  loop.config_yaml = "second run\n";
  const auto msg = error_of([&] { run_training(loop); });
  EXPECT_NE(msg.find("safety_test: " + dir + " holds the checkpoints of an earlier run (ckpt_2.pt, ckpt_4.pt, last.pt)"),
            std::string::npos) << msg;
  EXPECT_NE(msg.find("--set train.resume=true"), std::string::npos) << msg;
  EXPECT_NE(msg.find("--overwrite"), std::string::npos) << msg;
  EXPECT_EQ(calls, 0) << "no step before the refusal";
  EXPECT_EQ(slurp(dir + "/last.pt"), last_bytes);
  EXPECT_EQ(io::read_lines(dir + "/log.csv"), log_before);
  EXPECT_EQ(slurp(dir + "/config.yaml"), "first run\n") << "the refused run wrote its config";

  // Only ckpt_N.pt without last.pt (a resume has nothing to continue from): refused all the same.
  fs::rename(dir + "/last.pt", dir + "/kept.pt");
  loop.options.resume = true;
  const auto no_last = error_of([&] { run_training(loop); });
  EXPECT_NE(no_last.find("(ckpt_2.pt, ckpt_4.pt), but no last.pt to resume from: start afresh over them with "
                         "--overwrite"), std::string::npos) << no_last;
  fs::rename(dir + "/kept.pt", dir + "/last.pt");

  // Resume continues (nothing left to do); overwrite deletes them and trains afresh.
  EXPECT_EQ(run_training(loop).steps, 4);
  EXPECT_EQ(calls, 0);
  loop.options.resume = false;
  loop.options.overwrite = true;
  loop.options.num_steps = 2;
  loop.options.checkpoint_every = 0;
  EXPECT_EQ(run_training(loop).steps, 2);
  EXPECT_EQ(calls, 2);
  EXPECT_FALSE(fs::exists(dir + "/ckpt_4.pt"));
  EXPECT_EQ(io::read_lines(dir + "/log.csv").size(), 3u);
}

// train.val_every validates on data.val_stride's held-out frames; without a split it is refused
// naming both keys (the test sequences never validate).
TEST(TrainLoop, ValidationNeedsAHeldOutSplit) {
  data::DatasetOptions data;
  TrainOptions train;
  check_validation_split(data, train);  // no validation: fine
  train.val_every = 100;
  const auto msg = error_of([&] { check_validation_split(data, train); });
  EXPECT_NE(msg.find("train.val_every=100"), std::string::npos) << msg;
  EXPECT_NE(msg.find("data.val_stride"), std::string::npos) << msg;
  data.val_stride = 10;
  check_validation_split(data, train);
}

TEST(TrainLoop, RejectsATrainingSetSmallerThanOneBatch) {
  TinyDataset dataset;
  Net net;
  TrainLoop loop;
  loop.options.out_dir = temp_dir();
  loop.options.batch_size = 16;
  loop.options.num_steps = 1;
  loop.num_workers = 0;
  loop.train_data = &dataset;
  loop.modules = {{"net", &net}};
  loop.parameters = net.parameters();
  loop.step = [&](const data::Batch&, bool) { return StepOutput{torch::zeros({}, torch::requires_grad()), {}}; };
  EXPECT_NE(error_of([&] { run_training(loop); }).find("smaller than one batch"), std::string::npos);
}

// Parameters of assorted sizes (one larger than a task's grain, one that gets no gradient) and
// gradients that change from step to step.
std::vector<torch::Tensor> adam_params(torch::ScalarType dtype) {
  torch::manual_seed(11);
  return {torch::randn({70000}, dtype).requires_grad_(), torch::randn({3, 5}, dtype).requires_grad_(),
          torch::randn({7}, dtype).requires_grad_(), torch::randn({2}, dtype).requires_grad_()};
}

void adam_steps(torch::optim::Optimizer& optimizer, const std::vector<torch::Tensor>& params, int first, int steps) {
  for (int s = first; s < first + steps; ++s) {
    for (size_t i = 0; i + 1 < params.size(); ++i) {  // the last parameter gets no gradient
      torch::manual_seed(100 + s * 10 + static_cast<int>(i));
      params[i].mutable_grad() = torch::randn_like(params[i]) * static_cast<double>(i + 1) + 0.1 * s;
    }
    optimizer.step();
  }
}

TEST(FusedAdam, MatchesLibTorchsAdamAndItsCheckpoints) {
  for (double weight_decay : {0.0, 0.01}) {
    const auto options = torch::optim::AdamOptions(3e-3).betas({0.9, 0.999}).weight_decay(weight_decay);
    auto expected = adam_params(torch::kFloat32), actual = adam_params(torch::kFloat32);
    torch::optim::Adam reference(expected, options);
    FusedAdam fused(actual, options);
    adam_steps(reference, expected, 0, 5);
    adam_steps(fused, actual, 0, 5);
    EXPECT_TRUE(fused.last_step_fused());
    for (size_t i = 0; i < expected.size(); ++i) {
      EXPECT_TRUE(torch::allclose(actual[i], expected[i], 1e-6, 1e-7))
          << "parameter " << i << ", weight decay " << weight_decay << ": "
          << (actual[i] - expected[i]).abs().max().item<float>();
    }
    // The parameters moved by more than the tolerance, and the one without gradient not at all.
    EXPECT_GT((actual[0] - adam_params(torch::kFloat32)[0]).abs().max().item<float>(), 1e-3);
    EXPECT_TRUE(torch::equal(actual[3], adam_params(torch::kFloat32)[3]));
    // Its state is Adam's: saved by one, loaded by the other, both continue alike.
    torch::serialize::OutputArchive archive;
    fused.save(archive);
    std::ostringstream bytes;
    archive.save_to(bytes);
    auto continued = actual;
    for (auto& p : continued) p = p.detach().clone().requires_grad_();
    torch::optim::Adam loaded(continued, options);
    torch::serialize::InputArchive in;
    std::istringstream read(bytes.str());
    in.load_from(read);
    loaded.load(in);
    adam_steps(loaded, continued, 5, 3);
    adam_steps(fused, actual, 5, 3);
    adam_steps(reference, expected, 5, 3);
    for (size_t i = 0; i < expected.size(); ++i) {
      EXPECT_TRUE(torch::allclose(actual[i], continued[i], 1e-6, 1e-7)) << "after load, parameter " << i;
      EXPECT_TRUE(torch::allclose(actual[i], expected[i], 1e-6, 1e-7)) << "after 8 steps, parameter " << i;
    }
  }
}

TEST(FusedAdam, EveryKernelCopyThisCpuRunsGivesTheSameBits) {
  // step() takes the widest copy; resuming on another CPU must not change the arithmetic.
  const auto copies = detail::fused_adam_kernels();
  ASSERT_FALSE(copies.empty());
  EXPECT_EQ(copies.back(), "baseline");
  for (float wd : {0.f, 0.01f}) {
    detail::AdamCoefficients k{0.9f, 0.1f, 0.999f, 0.001f, wd, 0.3f, 1e-8f, 2e-3f};
    torch::manual_seed(2);
    const int64_t n = 1000 + 7;  // a ragged vector tail
    const auto p0 = torch::randn({n}), g = torch::randn({n}) * 1e-3, m0 = torch::randn({n}) * 1e-3,
               v0 = torch::rand({n}) * 1e-6;
    torch::Tensor first_p;
    for (const auto& isa : copies) {
      auto p = p0.clone(), m = m0.clone(), v = v0.clone();
      detail::fused_adam_update(isa, p.data_ptr<float>(), g.data_ptr<float>(), m.data_ptr<float>(),
                                v.data_ptr<float>(), n, k);
      EXPECT_FALSE(torch::equal(p, p0)) << isa;
      if (!first_p.defined()) {
        first_p = p;
      } else {
        EXPECT_TRUE(torch::equal(p, first_p)) << isa << " differs from " << copies.front() << ", wd " << wd << ": "
                                              << (p - first_p).abs().max().item<float>();
      }
    }
  }
}

TEST(FusedAdam, FallsBackToLibTorchsStepOutsideTheFusedCase) {
  // float64 parameters and amsgrad take torch::optim::Adam's own step: identical results.
  for (bool amsgrad : {false, true}) {
    const auto dtype = amsgrad ? torch::kFloat32 : torch::kFloat64;
    const auto options = torch::optim::AdamOptions(1e-2).amsgrad(amsgrad);
    auto expected = adam_params(dtype), actual = adam_params(dtype);
    torch::optim::Adam reference(expected, options);
    FusedAdam fused(actual, options);
    adam_steps(reference, expected, 0, 4);
    adam_steps(fused, actual, 0, 4);
    EXPECT_FALSE(fused.last_step_fused());
    for (size_t i = 0; i < expected.size(); ++i) {
      EXPECT_TRUE(torch::equal(actual[i], expected[i])) << "amsgrad " << amsgrad << ", parameter " << i;
    }
  }
}

TEST(LearningCurve, DrawsLossValidationAndRateAndNamesABadLog) {
  const auto dir = temp_dir();
  std::string csv = "step,epoch,loss,photometric,lr,images_per_s,val_loss,skipped\n";
  for (int step = 1; step <= 40; ++step) {
    csv += std::to_string(step) + ",0," + std::to_string(1.0 / step) + ",0.1," + (step > 30 ? "1e-5" : "1e-4") +
           ",3.5," + (step % 10 == 0 ? std::to_string(1.2 / step) : std::string("nan")) + ",0\n";
  }
  io::write_file_atomic(dir + "/log.csv", csv);
  write_learning_curve(dir + "/log.csv", dir + "/learning_curve.png", "train_mono: runs/x");
  const auto image = io::read_rgb(dir + "/learning_curve.png");
  EXPECT_EQ(image.sizes(), (std::vector<int64_t>{3, 500, 800}));
  // The validation loss's marks are drawn in the second palette colour (tab10 orange, #ff7f0e).
  const auto orange = (image[0] > 0.9) & (image[1] > 0.4) & (image[1] < 0.6) & (image[2] < 0.15);
  EXPECT_GT(orange.sum().item<int64_t>(), 20);
  io::write_file_atomic(dir + "/bad.csv", "step,loss\n1,0.5\n");
  const auto msg = error_of([&] { write_learning_curve(dir + "/bad.csv", dir + "/bad.png", "x"); });
  EXPECT_NE(msg.find(dir + "/bad.csv: no 'val_loss' column"), std::string::npos) << msg;
  io::write_file_atomic(dir + "/empty.csv", "step,loss,val_loss,lr\n");
  EXPECT_THROW(write_learning_curve(dir + "/empty.csv", dir + "/empty.png", "x"), core::FileError);
}

}  // namespace
}  // namespace fd::train
