// The MVSNet's variance cost volume in one pass on CPU (inference): private to the nets layer.
#pragma once

#include <torch/types.h>

#include <vector>

namespace fd::nets::detail {

// variance_volume's fused CPU kernel: ref and sources [B,C,h,w] float32 (same size), P the S
// source projections [B,3,4] float32 (K src_from_ref K^-1), hypotheses [B,D,h,w] -> [B,C,D,h,w].
// No autograd.
torch::Tensor variance_volume_cpu(const torch::Tensor& ref, const std::vector<torch::Tensor>& sources,
                                  const std::vector<torch::Tensor>& P, const torch::Tensor& hypotheses,
                                  double min_depth);

}  // namespace fd::nets::detail
