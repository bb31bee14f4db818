// Adam with a fused CPU update: torch::optim::Adam's algorithm, state and checkpoint format (it
// is one), with each parameter's update done in one pass over (param, grad, exp_avg, exp_avg_sq)
// instead of the eight tensor operations of LibTorch's step (mul_, add_, mul_, addcmul_, sqrt,
// div, add_, addcdiv_), which read or write the ~28M floats of the mono step's parameters some
// twenty times. Used by every trainer.
#pragma once

#include <torch/optim/adam.h>

#include <string>
#include <vector>

namespace fd::train {

namespace detail {
struct AdamCoefficients {
  float b1, c1, b2, c2, wd, sqrt_bias2, eps, step_size;  // c = 1 - b; step_size = lr / (1 - b1^t)
};
// The kernel copies this CPU runs, widest first ("avx512f", "avx2", then "baseline"); step() uses
// the first. All do the same float operations in the same order (tested bitwise equal).
std::vector<std::string> fused_adam_kernels();
void fused_adam_update(const std::string& isa, float* p, const float* g, float* m, float* v, int64_t n,
                       const AdamCoefficients& k);
}  // namespace detail

class FusedAdam : public torch::optim::Adam {
 public:
  explicit FusedAdam(std::vector<torch::Tensor> params, torch::optim::AdamOptions defaults = {})
      : torch::optim::Adam(std::move(params), defaults) {}

  // The fused pass when every parameter with a gradient, its gradient and its state are
  // contiguous float32 CPU tensors and amsgrad is off; otherwise torch::optim::Adam::step. Per element,
  // with t the parameter's step count after the increment:
  //   g += wd p;  m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2;
  //   p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
  torch::Tensor step(LossClosure closure = nullptr) override;

  // Whether the last step() took the fused pass.
  bool last_step_fused() const { return last_step_fused_; }

 private:
  bool fusable() const;
  // The key of p's entry in torch::optim's state map, as the base class computes it: the
  // TensorImpl's address as a string in LibTorch 1.x, the address itself in 2.x.
  static decltype(state_)::key_type state_key(const torch::Tensor& p);
  bool last_step_fused_ = false;
};

}  // namespace fd::train
