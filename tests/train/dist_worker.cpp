// A process of the distributed tests (tests/dist_test.sh): trains a tiny network with
// train::run_training, distributed or not according to the launch variables, and saves the final
// parameters; or compares two such files.
//   dist_worker train identical|halves OUT_DIR RESULT BATCH STEPS [FAIL_AT_STEP]   (RESULT: {rank} -> rank)
//   dist_worker compare A B TOLERANCE
//   dist_worker collectives        (checks average_gradients, broadcast, all_reduce_sum)
#include <torch/torch.h>

#include <cstdio>
#include <cstdlib>
#include <stdexcept>
#include <string>

#include "../support/fault_injection.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/core/runtime.h"
#include "fusiondepth/core/signals.h"
#include "fusiondepth/train/distributed.h"
#include "fusiondepth/train/loop.h"

namespace {

using namespace fd;

// 16 samples, each a 1x1x2 "image": all equal (identical) or all different (halves).
class TinyDataset : public data::Dataset {
 public:
  explicit TinyDataset(bool identical) : identical_(identical) {}
  size_t size() const override { return 16; }
  data::Sample get(size_t i) const override {
    data::Sample s;
    s.frame_ids = {0};
    const float a = identical_ ? 0.7f : 0.1f * static_cast<float>(i) - 0.8f;
    const float b = identical_ ? -0.3f : 0.05f * static_cast<float>(i * i % 7);
    s.images = {torch::tensor({a, b}).view({1, 1, 2})};
    s.K = torch::eye(4);
    s.sequence = "00";
    s.frame = static_cast<int>(i);
    return s;
  }

 private:
  bool identical_;
};

struct Net : torch::nn::Module {
  Net() {
    fc1 = register_module("fc1", torch::nn::Linear(2, 8));
    bn = register_module("bn", torch::nn::BatchNorm1d(8));
    fc2 = register_module("fc2", torch::nn::Linear(8, 1));
  }
  torch::Tensor forward(const torch::Tensor& x) { return fc2(bn(torch::tanh(fc1(x)))); }
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
  torch::nn::BatchNorm1d bn{nullptr};
};

int run_train(int argc, char** argv) {
  if (argc < 7) throw std::invalid_argument("train needs MODE OUT_DIR RESULT BATCH STEPS [FAIL_AT_STEP]");
  const std::string mode = argv[2];
  const bool identical = mode == "identical";
  const int fail_at = argc > 7 ? std::atoi(argv[7]) : -1;
  core::set_num_threads(1);
  torch::manual_seed(42);  // the same initial weights everywhere (rank 0's are broadcast anyway)
  auto net = std::make_shared<Net>();
  TinyDataset dataset(identical);
  train::TrainLoop loop;
  loop.name = "dist_worker";
  loop.options.out_dir = argv[3];
  loop.options.batch_size = std::atoi(argv[5]);
  loop.options.num_steps = std::atoi(argv[6]);
  loop.options.lr = 1e-2;
  loop.options.lr_decay_at = 0.5;
  loop.options.checkpoint_every = 4;
  loop.options.seed = 5;
  loop.options.resume = true;  // continues from out_dir/last.pt when a killed run left one
  loop.num_workers = 0;
  loop.train_data = &dataset;
  loop.modules = {{"net", net.get()}};
  loop.parameters = net->parameters();
  const int rank = train::distributed_options_from_environment().rank;
  int calls = 0;
  loop.step = [&](const data::Batch& batch, bool) {
    if (calls++ == fail_at && rank == 1) throw std::runtime_error("rank 1 fails on purpose");
    // Halves: BatchNorm in eval mode, so a sample's output does not depend on its batch.
    if (!identical) net->bn->eval();
    auto x = batch.images[0].view({-1, 2});
    auto target = torch::sin(3 * x.select(1, 0)) + x.select(1, 1);
    train::StepOutput out;
    out.loss = (net->forward(x).squeeze(1) - target).pow(2).mean();
    return out;
  };
  const auto r = train::run_training(loop);
  std::vector<torch::Tensor> params;
  for (const auto& p : net->parameters()) params.push_back(p.detach().clone());
  for (const auto& b : net->buffers()) params.push_back(b.detach().clone());
  std::string result = argv[4];  // "{rank}" is replaced by the rank
  if (const auto at = result.find("{rank}"); at != std::string::npos) result.replace(at, 6, std::to_string(rank));
  torch::save(params, result);
  std::printf("dist_worker: rank %d: %lld steps, final loss %.9g\n", rank, static_cast<long long>(r.steps), r.final_loss);
  return 0;
}

// The collectives themselves, with buckets of 64 bytes (several per call): gradients are the
// mean over ranks (Adam would hide a sum), an undefined gradient counts as zeros, broadcast copies
// rank 0's values, all_reduce_sum sums.
int collectives() {
  auto o = train::distributed_options_from_environment();
  o.bucket_bytes = 64;
  train::Distributed dist(o);
  const double r = dist.rank() + 1;  // 1 and 2: mean 1.5, sum 3
  std::vector<torch::Tensor> params = {torch::zeros({5}, torch::requires_grad()),
                                       torch::zeros({7, 3}, torch::requires_grad()),
                                       torch::zeros({2}, torch::requires_grad()),   // no gradient
                                       torch::zeros({40}, torch::requires_grad())};
  params[0].mutable_grad() = torch::full({5}, r);
  params[1].mutable_grad() = torch::arange(21, torch::kFloat32).view({7, 3}) * r;
  params[3].mutable_grad() = torch::full({40}, -r);
  dist.average_gradients(params);
  const double mean = (1.0 + dist.world_size()) / 2;  // of 1..world_size
  bool ok = torch::allclose(params[0].grad(), torch::full({5}, mean)) &&
            torch::allclose(params[1].grad(), torch::arange(21, torch::kFloat32).view({7, 3}) * mean) &&
            params[2].grad().defined() && params[2].grad().abs().sum().item<double>() == 0 &&
            torch::allclose(params[3].grad(), torch::full({40}, -mean));
  std::vector<torch::Tensor> mine = {torch::full({3}, r), torch::full({2, 2}, 10 * r, torch::kFloat64)};
  dist.broadcast(mine);
  ok = ok && torch::equal(mine[0], torch::full({3}, 1.0)) && torch::equal(mine[1], torch::full({2, 2}, 10.0, torch::kFloat64));
  const auto sum = dist.all_reduce_sum(torch::tensor({r}, torch::kFloat64));
  ok = ok && sum.item<double>() == dist.world_size() * mean;
  dist.barrier();
  std::printf("dist_worker: rank %d: collectives %s\n", dist.rank(), ok ? "correct" : "WRONG");
  return ok ? 0 : 1;
}

int compare(char** argv) {
  std::vector<torch::Tensor> a, b;
  torch::load(a, argv[2]);
  torch::load(b, argv[3]);
  const double tolerance = std::atof(argv[4]);
  if (a.size() != b.size()) throw std::runtime_error("different tensor counts");
  double worst = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    worst = std::max(worst, (a[i].to(torch::kFloat64) - b[i].to(torch::kFloat64)).abs().max().item<double>());
  }
  std::printf("dist_worker: max |a - b| = %.3g (tolerance %.3g)\n", worst, tolerance);
  return worst <= tolerance ? 0 : 1;
}

}  // namespace

int main(int argc, char** argv) {
  fd::testing_support::install_fault_injection_from_environment();
  try {
    if (argc >= 2 && std::string(argv[1]) == "train") return run_train(argc, argv);
    if (argc >= 5 && std::string(argv[1]) == "compare") return compare(argv);
    if (argc >= 2 && std::string(argv[1]) == "collectives") return collectives();
    std::fprintf(stderr, "usage: dist_worker train MODE OUT RESULT BATCH STEPS [FAIL_AT] | compare A B TOL\n");
    return 2;
  } catch (const core::Interrupted& e) {
    std::fprintf(stderr, "dist_worker: %s\n", e.what());
    return 128 + e.signal();
  } catch (const std::exception& e) {
    std::string msg = e.what();
    std::fprintf(stderr, "dist_worker: error: %s\n", fd::core::first_line(msg).c_str());
    return 1;
  }
}
