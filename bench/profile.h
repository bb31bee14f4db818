// The benchmarks' profile table, LibTorch's (legacy) CPU profiler events as self time per
// operator, largest first, and its yardstick, the matrix product's measured rate.
#pragma once

#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/torch.h>

#include <chrono>

#include <algorithm>
#include <cstdio>
#include <map>
#include <string>
#include <utility>
#include <vector>

// Self time per operator name from the profiler's push/pop ranges (each thread's ranges nest).
inline void print_profile(const torch::autograd::profiler::thread_event_lists& lists, double step_ms, size_t top,
                          const char* what = "one step") {
  using torch::autograd::profiler::EventKind;
  using torch::autograd::profiler::LegacyEvent;
  std::map<std::string, std::pair<double, int>> self_us;  // name -> (self time, calls)
  double backward_us = 0, total_us = 0;
  for (const auto& events : lists) {
    struct Open { const LegacyEvent* event; double children_us; };
    std::vector<Open> stack;
    for (const auto& e : events) {
      if (e.kind() == EventKind::PushRange) {
        stack.push_back({&e, 0});
      } else if (e.kind() == EventKind::PopRange && !stack.empty()) {
        const Open open = stack.back();
        stack.pop_back();
        const double us = open.event->cpuElapsedUs(e);
        const double self = std::max(0.0, us - open.children_us);
        std::string name = open.event->name();
        auto& entry = self_us[name];
        entry.first += self;
        entry.second += 1;
        total_us += self;
        if (name.find("Backward") != std::string::npos || name.find("backward") != std::string::npos) backward_us += self;
        if (!stack.empty()) stack.back().children_us += us;
      }
    }
  }
  std::vector<std::pair<double, std::string>> rows;
  for (const auto& [name, v] : self_us) rows.emplace_back(v.first, name);
  std::sort(rows.rbegin(), rows.rend());
  std::printf("profile of %s (%.0f ms wall; %.0f ms in operators, %.0f %% of it in backward nodes "
              "and the operators they call directly):\n", what, step_ms, total_us / 1e3, 100 * backward_us / std::max(total_us, 1.0));
  for (size_t i = 0; i < std::min<size_t>(rows.size(), top); ++i) {
    std::printf("  %6.1f ms %5.1f %%  %6d calls  %s\n", rows[i].first / 1e3, 100 * rows[i].first / std::max(total_us, 1.0),
                self_us[rows[i].second].second, rows[i].second.c_str());
  }
}

// Waits for the device's queued kernels (a no-op on the CPU).
inline void sync(const torch::Device& device) {
  if (device.is_cuda()) torch::cuda::synchronize(device.index());
}

// The matrix product's rate in the step's precision: float32 (on a GPU with TF32 as cuDNN's
// convolutions use it: LibTorch's default is on, cuBLAS's off) or, for a bf16 autocast step,
// bfloat16 (about twice float32 on CPUs with AVX512-BF16 and on GPUs).
inline double matmul_gflops(const torch::Device& device, bool bf16) {
  const bool tf32_cublas = at::globalContext().allowTF32CuBLAS();
  if (device.is_cuda()) at::globalContext().setAllowTF32CuBLAS(at::globalContext().allowTF32CuDNN());
  const int64_t n = device.is_cuda() ? 8192 : 2048;
  const auto options = torch::TensorOptions(device).dtype(bf16 ? torch::kBFloat16 : torch::kFloat32);
  auto a = torch::rand({n, n}, options), b = torch::rand({n, n}, options);
  torch::mm(a, b);
  sync(device);
  std::vector<double> rates;
  for (int i = 0; i < 5; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    auto c = torch::mm(a, b);
    sync(device);
    const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    rates.push_back(2.0 * n * n * n / dt / 1e9);
  }
  at::globalContext().setAllowTF32CuBLAS(tf32_cublas);
  std::sort(rates.begin(), rates.end());
  return rates[rates.size() / 2];
}
