#include "fusiondepth/train/adam.h"

#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/types.h>
#include <torch/utils.h>

#include <algorithm>
#include <cmath>
#include <memory>
#include <sstream>
#include <string>
#include <type_traits>

namespace fd::train {

namespace {

// Elements per task: large enough that a few-thousand-element tensor (most of a ResNet's) stays
// on one thread and the scheduling is noise against the update.
constexpr int64_t kAdamGrain = 32768;

// One range of one parameter. This file is built with -fno-math-errno (so that the square root
// vectorises) and -ffp-contract=off (so that the copies below, one per instruction set, do the
// same float operations in the same order: no fused multiply-add in one and not the other).
template <bool kDecay>
inline __attribute__((always_inline)) void adam_range(float* __restrict p, const float* __restrict g_in,
                                                      float* __restrict m_io, float* __restrict v_io, int64_t n,
                                                      const detail::AdamCoefficients& k) {
  for (int64_t i = 0; i < n; ++i) {
    const float g = kDecay ? g_in[i] + k.wd * p[i] : g_in[i];
    const float m = m_io[i] * k.b1 + k.c1 * g;
    const float v = v_io[i] * k.b2 + k.c2 * g * g;
    m_io[i] = m;
    v_io[i] = v;
    p[i] -= k.step_size * (m / (std::sqrt(v) / k.sqrt_bias2 + k.eps));
  }
}

#define FD_ADAM_COPY(name, attribute)                                                               \
  attribute void name(float* p, const float* g, float* m, float* v, int64_t n,                     \
                      const detail::AdamCoefficients& k) {                                         \
    if (k.wd != 0.f) {                                                                              \
      adam_range<true>(p, g, m, v, n, k);                                                           \
    } else {                                                                                        \
      adam_range<false>(p, g, m, v, n, k);                                                          \
    }                                                                                               \
  }

FD_ADAM_COPY(adam_baseline, )
#if defined(__x86_64__) && defined(__GNUC__)
#define FD_ADAM_X86 1
FD_ADAM_COPY(adam_avx2, __attribute__((target("avx2"))))
FD_ADAM_COPY(adam_avx512, __attribute__((target("avx512f"))))
#endif
#undef FD_ADAM_COPY

using AdamKernel = void (*)(float*, const float*, float*, float*, int64_t, const detail::AdamCoefficients&);

bool cpu_supports(const std::string& isa) {
#ifdef FD_ADAM_X86
  __builtin_cpu_init();
  if (isa == "avx512f") return __builtin_cpu_supports("avx512f");
  if (isa == "avx2") return __builtin_cpu_supports("avx2");
#endif
  return isa == "baseline";
}

AdamKernel kernel_for(const std::string& isa) {
#ifdef FD_ADAM_X86
  if (isa == "avx512f") return &adam_avx512;
  if (isa == "avx2") return &adam_avx2;
#endif
  TORCH_CHECK(isa == "baseline", "FusedAdam: no kernel for '", isa, "'");
  return &adam_baseline;
}

// The widest copy this CPU runs.
AdamKernel adam_kernel() {
  static const AdamKernel kernel = kernel_for(detail::fused_adam_kernels().front());
  return kernel;
}

bool is_dense_float_cpu(const torch::Tensor& t) {
  return t.defined() && t.device().is_cpu() && t.scalar_type() == torch::kFloat32 &&
         t.layout() == torch::kStrided && t.is_contiguous();
}

// torch::optim's state-map key for a parameter's TensorImpl (the only branch of the map's key
// type is instantiated).
template <typename Key>
Key optimizer_state_key(c10::TensorImpl* impl) {
  if constexpr (std::is_same_v<Key, std::string>) {
    // LibTorch 1.x: c10::guts::to_string(impl) (gone in 2.x), which streams the pointer.
    std::ostringstream key;
    key << impl;
    return key.str();
  } else {
    return impl;  // LibTorch 2.x: the address itself
  }
}

}  // namespace

namespace detail {

std::vector<std::string> fused_adam_kernels() {
  std::vector<std::string> out;
  for (const char* isa : {"avx512f", "avx2"}) {
    if (cpu_supports(isa)) out.push_back(isa);
  }
  out.push_back("baseline");
  return out;
}

void fused_adam_update(const std::string& isa, float* p, const float* g, float* m, float* v, int64_t n,
                       const AdamCoefficients& k) {
  TORCH_CHECK(cpu_supports(isa), "FusedAdam: this CPU does not run '", isa, "'");
  kernel_for(isa)(p, g, m, v, n, k);
}

}  // namespace detail

decltype(FusedAdam::state_)::key_type FusedAdam::state_key(const torch::Tensor& p) {
  return optimizer_state_key<decltype(state_)::key_type>(p.unsafeGetTensorImpl());
}

bool FusedAdam::fusable() const {
  for (const auto& group : param_groups_) {
    if (static_cast<const torch::optim::AdamOptions&>(group.options()).amsgrad()) return false;
    for (const auto& p : group.params()) {
      if (!p.grad().defined()) continue;
      if (!is_dense_float_cpu(p) || !is_dense_float_cpu(p.grad()) || p.grad().sizes() != p.sizes()) return false;
      const auto it = state_.find(state_key(p));
      if (it != state_.end()) {
        const auto& state = static_cast<const torch::optim::AdamParamState&>(*it->second);
        if (!is_dense_float_cpu(state.exp_avg()) || !is_dense_float_cpu(state.exp_avg_sq()) ||
            state.exp_avg().sizes() != p.sizes() || state.exp_avg_sq().sizes() != p.sizes()) {
          return false;
        }
      }
    }
  }
  return true;
}

torch::Tensor FusedAdam::step(LossClosure closure) {
  RECORD_FUNCTION("fd::train::FusedAdam::step", std::vector<c10::IValue>());
  last_step_fused_ = fusable();
  if (!last_step_fused_) return torch::optim::Adam::step(std::move(closure));

  torch::NoGradGuard no_grad;
  torch::Tensor loss = {};
  if (closure != nullptr) {
    at::AutoGradMode enable_grad(true);
    loss = closure();
  }
  const AdamKernel kernel = adam_kernel();
  for (auto& group : param_groups_) {
    const auto& options = static_cast<const torch::optim::AdamOptions&>(group.options());
    const double beta1 = std::get<0>(options.betas()), beta2 = std::get<1>(options.betas());
    for (auto& p : group.params()) {
      if (!p.grad().defined()) continue;
      // The state as torch::optim::Adam keeps it (so save/load and the base step read it).
      const auto key = state_key(p);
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
      detail::AdamCoefficients k;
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
      float* pw = p.data_ptr<float>();
      const float* gw = p.grad().data_ptr<float>();
      float* mw = m_t.data_ptr<float>();
      float* vw = v_t.data_ptr<float>();
      at::parallel_for(0, p.numel(), kAdamGrain, [&](int64_t begin, int64_t end) {
        kernel(pw + begin, gw + begin, mw + begin, vw + begin, end - begin, k);
      });
      // Written through raw pointers: count the in-place updates as LibTorch's in-place
      // operations do, so that a graph still holding these tensors reports the change.
      for (auto* t : {&p, &m_t, &v_t}) t->unsafeGetTensorImpl()->bump_version();
    }
  }
  return loss;
}

}  // namespace fd::train
