#include "fusiondepth/losses/mvs_loss.h"

#include <torch/torch.h>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/projection.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/cas_mvsnet.h"

namespace fd::losses {

namespace F = torch::nn::functional;

void MvsLossOptions::Check() const {
  FD_CHECK_ARG(mode == "self_supervised" || mode == "supervised",
               "loss.mvs_mode must be self_supervised or supervised, got '", mode, "'");
  FD_CHECK_ARG(!stage_weights.empty(), "loss.mvs_stage_weights must not be empty");
  for (double w : stage_weights) FD_CHECK_ARG(w >= 0, "loss.mvs_stage_weights must be >= 0, got ", w);
  FD_CHECK_ARG(alpha >= 0 && alpha <= 1, "loss.alpha must be in [0,1], got ", alpha);
  FD_CHECK_ARG(smoothness >= 0, "loss.mvs_smoothness must be >= 0, got ", smoothness);
  FD_CHECK_ARG(photometric_kernel == "fused" || photometric_kernel == "composite",
               "loss.photometric_kernel must be fused or composite, got '", photometric_kernel, "'");
}

torch::Tensor photometric_nll(const torch::Tensor& pho, const torch::Tensor& log_var) {
  TORCH_CHECK(pho.sizes() == log_var.sizes(), "photometric_nll: pho ", pho.sizes(), " and log_var ",
              log_var.sizes(), " differ");
  return (pho * torch::exp(-0.5 * log_var) + 0.5 * log_var).mean();
}

namespace {

torch::Tensor downsample(const torch::Tensor& image, int64_t h, int64_t w) {
  if (image.size(2) == h && image.size(3) == w) return image;
  const int64_t factor = image.size(2) / h;
  TORCH_CHECK(factor * h == image.size(2) && factor * w == image.size(3), "stage resolution ", h, "x", w,
              " is not an integer fraction of ", image.sizes());
  return F::avg_pool2d(image, F::AvgPool2dFuncOptions(factor).stride(factor));
}

}  // namespace

MvsLossResult mvs_loss(const nets::MvsOutput& output, const MvsLossInputs& in, const MvsLossOptions& o) {
  o.Check();
  FD_CHECK_ARG(o.stage_weights.size() == output.stages.size(), "loss.mvs_stage_weights has ",
               o.stage_weights.size(), " weights for ", output.stages.size(), " stages");
  const bool supervised = o.mode == "supervised";
  FD_CHECK_ARG(!supervised || in.gt_depth.defined(), "supervised MVS loss needs ground-truth depth");
  FD_CHECK_ARG(supervised || (!in.src_images.empty() && in.src_images.size() == in.src_from_ref.size()),
               "self-supervised MVS loss needs source images and one pose per source");
  const int64_t H = in.ref_image.size(2), W = in.ref_image.size(3);
  MvsLossResult result;
  torch::Tensor total = torch::zeros({}, in.ref_image.options());
  for (size_t k = 0; k < output.stages.size(); ++k) {
    const auto& stage = output.stages[k];
    const int64_t h = stage.depth.size(2), w = stage.depth.size(3);
    torch::Tensor loss;
    if (supervised) {
      auto gt = F::interpolate(in.gt_depth, F::InterpolateFuncOptions()
                                                .size(std::vector<int64_t>{h, w})
                                                .mode(torch::kNearest));
      auto mask = gt > 0;
      loss = mask.any().item<bool>()
                 ? F::smooth_l1_loss(stage.depth.masked_select(mask), gt.masked_select(mask))
                 : stage.depth.sum() * 0.0;
    } else {
      auto K = geometry::scale_intrinsics(in.K, static_cast<int>(W), static_cast<int>(H), static_cast<int>(w),
                                          static_cast<int>(h));
      auto inv_K = torch::linalg_inv(K.to(torch::kFloat64)).to(K.dtype());
      auto ref = downsample(in.ref_image, h, w);
      std::vector<torch::Tensor> errors;
      for (size_t s = 0; s < in.src_images.size(); ++s) {
        auto src = downsample(in.src_images[s], h, w);
        auto warp = geometry::warp_to_target(src, stage.depth, inv_K, K, in.src_from_ref[s], "border");
        errors.push_back(photometric_error(warp.image, ref, o.alpha, o.photometric_kernel == "fused"));
      }
      auto pho = std::get<0>(torch::cat(errors, 1).min(1, /*keepdim=*/true));
      loss = o.uncertainty && stage.log_var.defined() ? photometric_nll(pho, stage.log_var) : pho.mean();
      if (o.smoothness > 0) {
        auto inv = 1.0 / stage.depth.clamp_min(1e-3);
        loss = loss + o.smoothness * smoothness_loss(inv / (inv.mean({2, 3}, true) + 1e-7), ref);
      }
    }
    result.stage_losses.push_back(loss.item<double>());
    total = total + o.stage_weights[k] * loss;
  }
  result.total = total;
  return result;
}

}  // namespace fd::losses
