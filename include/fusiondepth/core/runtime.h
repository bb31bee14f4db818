// Process-wide runtime setup: thread count and RNG seeding.
#pragma once

#include <cstdint>

namespace fd::core {

// Sets LibTorch's intra-op thread count. threads = 0 means all hardware threads (Debian's
// libtorch defaults to 1). Returns the count in effect.
int set_num_threads(int threads);

// Number of hardware threads (at least 1).
int hardware_threads();

// Seeds LibTorch's global generators (CPU and, where present, CUDA).
void seed_everything(uint64_t seed);

}  // namespace fd::core
