// Process-wide runtime setup: thread count and RNG seeding.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

namespace fd::core {

// Sets LibTorch's intra-op thread count. threads = 0 means all hardware threads (Debian's
// libtorch defaults to 1). Returns the count in effect.
int set_num_threads(int threads);

// Number of hardware threads (at least 1).
int hardware_threads();

// Whether a /proc/cpuinfo text lists a CPU instruction set with native bfloat16 arithmetic
// (AVX512-BF16 or AMX-BF16: flags "avx512_bf16", "amx_bf16").
bool cpuinfo_has_native_bf16(const std::string& cpuinfo);

// The same for this machine (/proc/cpuinfo); nullopt where it cannot be read (not Linux). Without
// it oneDNN runs bfloat16 convolutions in reference kernels: bench_train_step --bf16 1 measured 0.135
// against 4.43 img/s in float32 on an AVX2-only Zen 3.
std::optional<bool> cpu_has_native_bf16();

// Seeds LibTorch's global generators (CPU and, where present, CUDA).
void seed_everything(uint64_t seed);

}  // namespace fd::core
