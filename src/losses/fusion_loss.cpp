#include "fusiondepth/losses/fusion_loss.h"

#include <torch/torch.h>

#include "fusiondepth/core/check.h"

namespace fd::losses {

namespace F = torch::nn::functional;

torch::Tensor fused_depth_nll(const torch::Tensor& target, const torch::Tensor& mask,
                              const std::vector<torch::Tensor>& inv_depth, const std::vector<torch::Tensor>& log_var) {
  FD_CHECK_ARG(target.defined() && target.dim() == 4 && target.size(1) == 1, "fused_depth_nll: target must be [B,1,H,W]");
  FD_CHECK_ARG(mask.defined() && mask.sizes() == target.sizes(), "fused_depth_nll: mask must have the target's shape");
  FD_CHECK_ARG(!inv_depth.empty() && inv_depth.size() == log_var.size(), "fused_depth_nll: ", inv_depth.size(),
               " inverse depths and ", log_var.size(), " log-variances (at least one scale)");
  const auto m = mask.to(target.dtype());
  const double count = m.sum().item<double>();
  auto nll = torch::zeros({}, target.options());
  if (count == 0) return nll;
  const int64_t h = target.size(2), w = target.size(3);
  const auto up = F::InterpolateFuncOptions().size(std::vector<int64_t>{h, w}).mode(torch::kBilinear).align_corners(false);
  const auto t = target.detach();
  for (size_t s = 0; s < inv_depth.size(); ++s) {
    const bool full = inv_depth[s].size(2) == h && inv_depth[s].size(3) == w;
    const auto x = full ? inv_depth[s] : F::interpolate(inv_depth[s], up);
    const auto lv = full ? log_var[s] : F::interpolate(log_var[s], up);
    const auto per_pixel = (t - x).abs() * torch::exp(-0.5 * lv) + 0.5 * lv;
    nll = nll + (per_pixel * m).sum() / count;
  }
  return nll / static_cast<double>(inv_depth.size());
}

}  // namespace fd::losses
