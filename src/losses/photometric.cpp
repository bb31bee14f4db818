#include "fusiondepth/losses/photometric.h"

#include <torch/torch.h>

#include <cmath>
#include <cstdlib>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/nets/depth_net.h"
#include "photometric_cpu.h"

namespace fd::losses {

namespace F = torch::nn::functional;
using torch::indexing::Slice;

void MonoLossOptions::Check() const {
  FD_CHECK_ARG(alpha >= 0 && alpha <= 1, "loss.alpha must be in [0,1], got ", alpha);
  FD_CHECK_ARG(smoothness >= 0, "loss.smoothness must be >= 0, got ", smoothness);
  FD_CHECK_ARG(photometric_kernel == "fused" || photometric_kernel == "composite",
               "loss.photometric_kernel must be fused or composite, got '", photometric_kernel, "'");
  FD_CHECK_ARG(min_depth > 0 && max_depth > min_depth, "depth range must satisfy 0 < min < max, got [",
               min_depth, ", ", max_depth, "]");
}

torch::Tensor ssim_loss(const torch::Tensor& x, const torch::Tensor& y) {
  TORCH_CHECK(x.dim() == 4 && x.sizes() == y.sizes(), "ssim_loss expects two [B,C,H,W] of one size, got ",
              x.sizes(), " and ", y.sizes());
  constexpr double kC1 = 0.01 * 0.01, kC2 = 0.03 * 0.03;
  auto pad = F::PadFuncOptions({1, 1, 1, 1}).mode(torch::kReflect);
  auto xp = F::pad(x, pad), yp = F::pad(y, pad);
  auto pool = [](const torch::Tensor& t) { return F::avg_pool2d(t, F::AvgPool2dFuncOptions(3).stride(1)); };
  auto mu_x = pool(xp), mu_y = pool(yp);
  auto sigma_x = pool(xp * xp) - mu_x * mu_x;
  auto sigma_y = pool(yp * yp) - mu_y * mu_y;
  auto sigma_xy = pool(xp * yp) - mu_x * mu_y;
  auto n = (2 * mu_x * mu_y + kC1) * (2 * sigma_xy + kC2);
  auto d = (mu_x * mu_x + mu_y * mu_y + kC1) * (sigma_x + sigma_y + kC2);
  return ((1 - n / d) / 2).clamp(0, 1);
}

torch::Tensor photometric_error_composite(const torch::Tensor& pred, const torch::Tensor& target,
                                          double alpha) {
  auto l1 = (pred - target).abs().mean(1, /*keepdim=*/true);
  if (alpha == 0) return l1;
  auto ssim = ssim_loss(pred, target).mean(1, /*keepdim=*/true);
  return alpha * ssim + (1 - alpha) * l1;
}

torch::Tensor photometric_error(const torch::Tensor& pred, const torch::Tensor& target, double alpha,
                               bool fused_kernel) {
  if (alpha != 0 && fused_kernel && detail::photometric_cpu_supports(pred, target)) {
    return detail::photometric_error_cpu(pred, target, alpha);
  }
  return photometric_error_composite(pred, target, alpha);
}

torch::Tensor smoothness_loss(const torch::Tensor& disp, const torch::Tensor& image) {
  TORCH_CHECK(disp.dim() == 4 && image.dim() == 4 && disp.size(2) == image.size(2) &&
                  disp.size(3) == image.size(3),
              "smoothness_loss expects disp and image at one resolution, got ", disp.sizes(), " and ",
              image.sizes());
  auto dx = [](const torch::Tensor& t) {
    return (t.index({Slice(), Slice(), Slice(), Slice(0, -1)}) - t.index({Slice(), Slice(), Slice(), Slice(1)})).abs();
  };
  auto dy = [](const torch::Tensor& t) {
    return (t.index({Slice(), Slice(), Slice(0, -1)}) - t.index({Slice(), Slice(), Slice(1)})).abs();
  };
  auto gx = dx(disp) * torch::exp(-dx(image).mean(1, true));
  auto gy = dy(disp) * torch::exp(-dy(image).mean(1, true));
  return gx.mean() + gy.mean();
}

MonoLossResult mono_loss(const MonoLossInputs& in, const MonoLossOptions& options) {
  options.Check();
  FD_CHECK_ARG(!in.sources.empty() && in.sources.size() == in.src_from_tgt.size(),
               "mono_loss needs at least one source frame and one pose per source");
  FD_CHECK_ARG(!in.disp.empty(), "mono_loss needs at least one disparity scale");
  const auto h = in.target.size(2), w = in.target.size(3);
  const bool fused = options.photometric_kernel == "fused";
  MonoLossResult result;
  // Identity reprojection: independent of the scale and the network output.
  torch::Tensor identity;
  if (options.automask) {
    std::vector<torch::Tensor> ids;
    for (const auto& s : in.sources) ids.push_back(photometric_error(s, in.target, options.alpha, fused));
    identity = torch::cat(ids, 1);
    // The noise comes from the CPU generator (checkpointed for exact resume) on every device. To a
    // GPU it goes from page-locked memory without a wait: a blocking copy from pageable memory
    // would drain the GPU's queue in the middle of every loss.
    auto noise = torch::randn(identity.sizes(), torch::kFloat32);
    if (identity.is_cuda()) noise = noise.pin_memory();
    identity = identity + noise.to(identity.options(), /*non_blocking=*/true) * 1e-5;
  }
  // The depth-independent part of each source's warp, once for all scales.
  std::vector<geometry::WarpRays> rays;
  for (size_t k = 0; k < in.sources.size(); ++k) {
    rays.push_back(geometry::warp_rays(in.inv_K, in.K, in.src_from_tgt[k], h, w, in.sources[k].size(2),
                                       in.sources[k].size(3)));
  }
  torch::Tensor total = torch::zeros({}, in.target.options());
  for (size_t s = 0; s < in.disp.size(); ++s) {
    auto disp = in.disp[s];
    auto disp_full = disp.size(2) == h && disp.size(3) == w
                         ? disp
                         : F::interpolate(disp, F::InterpolateFuncOptions()
                                                    .size(std::vector<int64_t>{h, w})
                                                    .mode(torch::kBilinear)
                                                    .align_corners(false));
    auto depth = nets::disp_to_depth(disp_full, options.min_depth, options.max_depth);
    std::vector<torch::Tensor> errors;
    for (size_t k = 0; k < in.sources.size(); ++k) {
      auto warped = geometry::warp_with_rays(in.sources[k], depth, rays[k]);
      errors.push_back(photometric_error(warped, in.target, options.alpha, fused));
      if (s == 0) result.warped.push_back(warped.detach());
    }
    auto reprojection = torch::cat(errors, 1);
    torch::Tensor to_optimise;
    if (options.automask) {
      auto combined = torch::cat({identity, reprojection}, 1);
      auto [value, index] = combined.min(1);
      to_optimise = value;
      if (s == 0) {
        result.automask_fraction =
            (index >= identity.size(1)).to(torch::kFloat32).mean().item<double>();
      }
    } else {
      to_optimise = std::get<0>(reprojection.min(1));
    }
    auto loss = to_optimise.mean();
    result.reprojection.push_back(loss.detach());
    if (options.smoothness > 0) {
      const int64_t factor = int64_t{1} << s;
      auto image = factor == 1 ? in.target
                               : F::avg_pool2d(in.target, F::AvgPool2dFuncOptions(factor).stride(factor));
      TORCH_CHECK(image.size(2) == disp.size(2) && image.size(3) == disp.size(3), "scale ", s,
                  " disparity ", disp.sizes(), " does not match the image at 1/", factor);
      auto norm = disp / (disp.mean({2, 3}, /*keepdim=*/true) + 1e-7);
      loss = loss + options.smoothness / static_cast<double>(factor) * smoothness_loss(norm, image);
    }
    total = total + loss;
  }
  result.total = total / static_cast<double>(in.disp.size());
  return result;
}

}  // namespace fd::losses
