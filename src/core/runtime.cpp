#include "fusiondepth/core/runtime.h"

#include <torch/torch.h>

#include <sched.h>

#include <fstream>
#include <sstream>
#include <thread>

#include "fusiondepth/core/check.h"

namespace fd::core {

int hardware_threads() {
  // The CPUs this process may run on (affinity masks of containers and schedulers).
  cpu_set_t set;
  if (sched_getaffinity(0, sizeof(set), &set) == 0) {
    const int n = CPU_COUNT(&set);
    if (n > 0) return n;
  }
  const unsigned n = std::thread::hardware_concurrency();
  return n == 0 ? 1 : static_cast<int>(n);
}

int set_num_threads(int threads) {
  FD_CHECK_ARG(threads >= 0, "thread count must be >= 0 (0 = all hardware threads), got ", threads);
  const int n = threads == 0 ? hardware_threads() : threads;
  torch::set_num_threads(n);
  return n;
}

bool cpuinfo_has_native_bf16(const std::string& cpuinfo) {
  std::istringstream lines(cpuinfo);
  for (std::string line; std::getline(lines, line);) {
    if (line.rfind("flags", 0) != 0) continue;
    std::istringstream words(line.substr(line.find(':') == std::string::npos ? line.size() : line.find(':') + 1));
    for (std::string flag; words >> flag;) {
      if (flag == "avx512_bf16" || flag == "amx_bf16") return true;
    }
  }
  return false;
}

std::optional<bool> cpu_has_native_bf16() {
  std::ifstream in("/proc/cpuinfo");
  if (!in) return std::nullopt;
  std::ostringstream text;
  text << in.rdbuf();
  if (text.str().find("flags") == std::string::npos) return std::nullopt;
  return cpuinfo_has_native_bf16(text.str());
}

void seed_everything(uint64_t seed) { torch::manual_seed(seed); }

}  // namespace fd::core
