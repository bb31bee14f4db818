// Photometric losses of Monodepth2: SSIM, the 0.85/0.15 reprojection error, edge-aware
// smoothness, and the full monocular loss L_mono with per-pixel minimum and auto-masking.
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

namespace fd::losses {

// (1 - SSIM) / 2 per pixel and channel, clamped to [0,1]: 3x3 mean filter after reflection
// padding 1, C1 = 0.01^2, C2 = 0.03^2. x, y: [B,C,H,W] -> [B,C,H,W].
torch::Tensor ssim_loss(const torch::Tensor& x, const torch::Tensor& y);

// alpha * mean_c(ssim_loss) + (1 - alpha) * mean_c(|pred - target|): [B,C,H,W] -> [B,1,H,W].
// With fused_kernel on CPU (float32/float64, H and W >= 2) one fused kernel computes it and its
// gradients (with respect to pred and target) without the composition's temporaries; elsewhere,
// or with fused_kernel false (loss.photometric_kernel: composite), it is
// photometric_error_composite. The fused kernel's backward is not itself differentiable (no
// double backward).
torch::Tensor photometric_error(const torch::Tensor& pred, const torch::Tensor& target,
                                double alpha = 0.85, bool fused_kernel = true);

// The same error composed of tensor ops (ssim_loss and the L1 term): any device and dtype.
torch::Tensor photometric_error_composite(const torch::Tensor& pred, const torch::Tensor& target,
                                          double alpha = 0.85);

// Edge-aware smoothness mean(|dx d| exp(-mean_c |dx I|)) + mean(|dy d| exp(-mean_c |dy I|)).
// disp [B,1,H,W], image [B,3,H,W] at the same resolution. Pass mean-normalised disparity.
torch::Tensor smoothness_loss(const torch::Tensor& disp, const torch::Tensor& image);

struct MonoLossOptions {
  // SSIM weight alpha of the photometric error.
  double alpha = 0.85;
  // Smoothness weight lambda; scale s uses lambda / 2^s.
  double smoothness = 1e-3;
  // Auto-masking of pixels where an unwarped source explains the target better (Monodepth2).
  bool automask = true;
  // "fused": the photometric error's fused CPU kernel where it applies; "composite": tensor ops.
  std::string photometric_kernel = "fused";
  // Depth range of the disparity -> depth conversion (metres).
  double min_depth = 0.1;
  double max_depth = 100.0;

  void Check() const;
};

struct MonoLossInputs {
  torch::Tensor target;                    // [B,3,H,W] original (un-jittered) target image
  std::vector<torch::Tensor> sources;      // per source frame: [B,3,H,W] original images
  std::vector<torch::Tensor> src_from_tgt; // per source frame: [B,4,4]
  std::vector<torch::Tensor> disp;         // per scale s: [B,1,H/2^s,W/2^s] sigmoid output
  torch::Tensor K;                         // [B,4,4] at (H, W)
  torch::Tensor inv_K;                     // [B,4,4]
};

struct MonoLossResult {
  torch::Tensor total;                    // scalar: mean over scales of reprojection + smoothness
  std::vector<torch::Tensor> reprojection; // per scale, scalar (detached)
  double automask_fraction = 1.0;          // fraction of pixels kept by auto-masking
  std::vector<torch::Tensor> warped;       // scale 0: per source, [B,3,H,W] (detached)
};

// Monodepth2's L_mono: every scale's disparity is upsampled (bilinear) to full resolution,
// converted to depth, each source is warped into the target (border padding), the photometric
// errors are reduced by the per-pixel minimum over sources, auto-masked against the identity
// errors (computed once per call, plus 1e-5 Gaussian noise to break ties), and the edge-aware
// smoothness of the mean-normalised disparity at the scale's own resolution is added.
MonoLossResult mono_loss(const MonoLossInputs& inputs, const MonoLossOptions& options);

}  // namespace fd::losses
