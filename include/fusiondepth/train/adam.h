// Adam with a fused CPU update: torch::optim::Adam's algorithm, state and checkpoint format (it
// is one), with each parameter's update done in one pass over (param, grad, exp_avg, exp_avg_sq)
// instead of the eight tensor operations of LibTorch's step (mul_, add_, mul_, addcmul_, sqrt,
// div, add_, addcdiv_), which read or write the ~28M floats of the mono step's parameters some
// twenty times. Used by every trainer.
#pragma once

#include <torch/optim/adam.h>

#include <vector>

namespace fd::train {

class FusedAdam : public torch::optim::Adam {
 public:
  explicit FusedAdam(std::vector<torch::Tensor> params, torch::optim::AdamOptions defaults = {})
      : torch::optim::Adam(std::move(params), defaults) {}

  // The fused pass when every parameter with a gradient is a contiguous float32 CPU tensor with a
  // dense contiguous gradient and amsgrad is off; otherwise torch::optim::Adam::step. Per element,
  // with t the parameter's step count after the increment:
  //   g += wd p;  m = b1 m + (1 - b1) g;  v = b2 v + (1 - b2) g^2;
  //   p -= lr / (1 - b1^t) * m / (sqrt(v) / sqrt(1 - b2^t) + eps)
  torch::Tensor step(LossClosure closure = nullptr) override;
};

}  // namespace fd::train
