#include "fusiondepth/core/runtime.h"

#include <torch/torch.h>

#include <thread>

#include "fusiondepth/core/check.h"

namespace fd::core {

int hardware_threads() {
  const unsigned n = std::thread::hardware_concurrency();
  return n == 0 ? 1 : static_cast<int>(n);
}

int set_num_threads(int threads) {
  FD_CHECK_ARG(threads >= 0, "thread count must be >= 0 (0 = all hardware threads), got ", threads);
  const int n = threads == 0 ? hardware_threads() : threads;
  torch::set_num_threads(n);
  return n;
}

void seed_everything(uint64_t seed) { torch::manual_seed(seed); }

}  // namespace fd::core
