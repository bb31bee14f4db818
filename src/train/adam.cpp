#include "fusiondepth/train/adam.h"

#include <ATen/Parallel.h>
#include <c10/util/string_utils.h>
#include <torch/types.h>
#include <torch/utils.h>

#include <algorithm>
#include <cmath>
#include <memory>

namespace fd::train {

namespace {

// Elements per task: large enough that the scheduling is noise, small enough that the ~60
// parameter tensors of a ResNet's first layers (a few thousand elements) stay on one thread.
constexpr int64_t kAdamGrain = 32768;

struct AdamCoefficients {
  float b1, c1, b2, c2, wd, sqrt_bias2, eps, step_size;
};

// One range of one parameter. Built with -fno-math-errno (CMakeLists.txt) so that the compiler
// vectorises the square root; inlined into one copy per instruction set below.
inline __attribute__((always_inline)) void adam_update(float* __restrict p, const float* __restrict g_in,
                                                       float* __restrict m_io, float* __restrict v_io,
                                                       int64_t n, const AdamCoefficients& k) {
  for (int64_t i = 0; i < n; ++i) {
    const float g = g_in[i] + k.wd * p[i];
    const float m = m_io[i] * k.b1 + k.c1 * g;
    const float v = v_io[i] * k.b2 + k.c2 * g * g;
    m_io[i] = m;
    v_io[i] = v;
    p[i] -= k.step_size * (m / (std::sqrt(v) / k.sqrt_bias2 + k.eps));
  }
}

using AdamKernel = void (*)(float*, const float*, float*, float*, int64_t, const AdamCoefficients&);

void adam_update_default(float* p, const float* g, float* m, float* v, int64_t n, const AdamCoefficients& k) {
  adam_update(p, g, m, v, n, k);
}

#if defined(__x86_64__) && defined(__GNUC__)
__attribute__((target("avx2"))) void adam_update_avx2(float* p, const float* g, float* m, float* v, int64_t n,
                                                      const AdamCoefficients& k) {
  adam_update(p, g, m, v, n, k);
}
__attribute__((target("avx512f"))) void adam_update_avx512(float* p, const float* g, float* m, float* v,
                                                           int64_t n, const AdamCoefficients& k) {
  adam_update(p, g, m, v, n, k);
}
#endif

// The widest copy this CPU runs (the same arithmetic in each: no FMA contraction in ISO C++).
AdamKernel adam_kernel() {
#if defined(__x86_64__) && defined(__GNUC__)
  static const AdamKernel kernel = [] {
    __builtin_cpu_init();
    if (__builtin_cpu_supports("avx512f")) return &adam_update_avx512;
    if (__builtin_cpu_supports("avx2")) return &adam_update_avx2;
    return &adam_update_default;
  }();
  return kernel;
#else
  return &adam_update_default;
#endif
}

bool fusable(const torch::Tensor& p) {
  const auto& g = p.grad();
  return p.device().is_cpu() && p.scalar_type() == torch::kFloat32 && p.is_contiguous() &&
         g.device().is_cpu() && g.scalar_type() == torch::kFloat32 && g.layout() == torch::kStrided &&
         g.is_contiguous() && g.sizes() == p.sizes();
}

}  // namespace

torch::Tensor FusedAdam::step(LossClosure closure) {
  bool fused = true;
  for (const auto& group : param_groups_) {
    if (static_cast<const torch::optim::AdamOptions&>(group.options()).amsgrad()) fused = false;
    for (const auto& p : group.params()) {
      if (p.grad().defined() && !fusable(p)) fused = false;
    }
  }
  if (!fused) return torch::optim::Adam::step(std::move(closure));

  torch::NoGradGuard no_grad;
  torch::Tensor loss = {};
  if (closure != nullptr) {
    at::AutoGradMode enable_grad(true);
    loss = closure();
  }
  for (auto& group : param_groups_) {
    const auto& options = static_cast<const torch::optim::AdamOptions&>(group.options());
    const double beta1 = std::get<0>(options.betas()), beta2 = std::get<1>(options.betas());
    for (auto& p : group.params()) {
      if (!p.grad().defined()) continue;
      // The state as torch::optim::Adam keeps it (so save/load and the base step read it).
      const auto key = c10::guts::to_string(p.unsafeGetTensorImpl());
      auto it = state_.find(key);
      if (it == state_.end()) {
        auto fresh = std::make_unique<torch::optim::AdamParamState>();
        fresh->step(0);
        fresh->exp_avg(torch::zeros_like(p, torch::MemoryFormat::Preserve));
        fresh->exp_avg_sq(torch::zeros_like(p, torch::MemoryFormat::Preserve));
        it = state_.emplace(key, std::move(fresh)).first;
      }
      auto& state = static_cast<torch::optim::AdamParamState&>(*it->second);
      state.step(state.step() + 1);
      const double bias1 = 1 - std::pow(beta1, static_cast<double>(state.step()));
      const double bias2 = 1 - std::pow(beta2, static_cast<double>(state.step()));
      AdamCoefficients k;
      k.b1 = static_cast<float>(beta1);
      k.c1 = static_cast<float>(1 - beta1);
      k.b2 = static_cast<float>(beta2);
      k.c2 = static_cast<float>(1 - beta2);
      k.wd = static_cast<float>(options.weight_decay());
      k.sqrt_bias2 = static_cast<float>(std::sqrt(bias2));
      k.eps = static_cast<float>(options.eps());
      k.step_size = static_cast<float>(options.lr() / bias1);
      auto& m_t = state.exp_avg();
      auto& v_t = state.exp_avg_sq();
      TORCH_CHECK(m_t.is_contiguous() && v_t.is_contiguous() && m_t.scalar_type() == torch::kFloat32 &&
                      v_t.scalar_type() == torch::kFloat32 && m_t.numel() == p.numel() &&
                      v_t.numel() == p.numel(),
                  "FusedAdam: optimiser state does not match its parameter ", p.sizes());
      float* pw = p.data_ptr<float>();
      const float* gw = p.grad().data_ptr<float>();
      float* mw = m_t.data_ptr<float>();
      float* vw = v_t.data_ptr<float>();
      const AdamKernel kernel = adam_kernel();
      at::parallel_for(0, p.numel(), kAdamGrain, [&](int64_t begin, int64_t end) {
        kernel(pw + begin, gw + begin, mw + begin, vw + begin, end - begin, k);
      });
    }
  }
  return loss;
}

}  // namespace fd::train
