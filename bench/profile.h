// The benchmarks' profile table: LibTorch's (legacy) CPU profiler events as self time per
// operator, largest first.
#pragma once

#include <torch/csrc/autograd/profiler_legacy.h>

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

