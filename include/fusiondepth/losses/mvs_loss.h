// Losses of the multi-view stage: the self-supervised photometric NLL of the paper's eq. 6 and the
// supervised smooth-L1 loss (for pretraining on another domain with ground truth, "p.d.").
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

namespace fd::nets {
struct MvsOutput;
}

namespace fd::losses {

struct MvsLossOptions {
  // "self_supervised" (photometric NLL, eq. 6) or "supervised" (smooth-L1 against GT depth).
  std::string mode = "self_supervised";
  // Per-stage weights, coarse to fine (CasMVSNet: 0.5, 1, 2).
  std::vector<double> stage_weights = {0.5, 1.0, 2.0};
  // SSIM weight of the photometric error.
  double alpha = 0.85;
  // "fused" or "composite": the photometric error's implementation (loss.photometric_kernel).
  std::string photometric_kernel = "fused";
  // Edge-aware smoothness weight on the mean-normalised inverse depth (0 = off).
  double smoothness = 0.0;
  // Use the uncertainty in the NLL (otherwise the plain photometric loss).
  bool uncertainty = true;

  void Check() const;
};

struct MvsLossInputs {
  torch::Tensor ref_image;                  // [B,3,H,W]
  std::vector<torch::Tensor> src_images;    // per source: [B,3,H,W]
  std::vector<torch::Tensor> src_from_ref;  // per source: [B,4,4]
  torch::Tensor K;                          // [B,4,4] at (H, W)
  torch::Tensor gt_depth;                   // [B,1,H,W] (supervised mode), 0 = invalid
};

struct MvsLossResult {
  torch::Tensor total;                 // weighted sum over stages
  std::vector<double> stage_losses;    // per stage (detached)
};

// The NLL of eq. 6 with U = exp(s/2) the predicted standard deviation (s: log-variance):
// mean(pho / U + log U). pho, log_var: [B,1,h,w].
torch::Tensor photometric_nll(const torch::Tensor& pho, const torch::Tensor& log_var);

// Stage k at resolution (h, w) uses the images average-pooled to it and K scaled with them;
// sources are warped with the stage's depth (border padding), the photometric error is reduced
// by the per-pixel minimum over sources, then the NLL with the stage's uncertainty.
MvsLossResult mvs_loss(const nets::MvsOutput& output, const MvsLossInputs& inputs,
                       const MvsLossOptions& options);

}  // namespace fd::losses
