// The networks of test-time fusion and one fused pass over a batch: the DepthNet's depth and
// inverse-depth uncertainty, the MVSNet runs of the view sets (fusion.view_sets), the multi-view
// consistency check and the Bayesian filter. Shared by the fused evaluation, streaming inference
// and fd::DepthEstimator.
#pragma once

#include <torch/torch.h>

#include <chrono>
#include <utility>
#include <vector>

#include "fusiondepth/data/sample.h"
#include "fusiondepth/eval/fusion_eval.h"
#include "fusiondepth/fusion/fusion.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/depth_net.h"

namespace fd::eval {

using FuserClock = std::chrono::steady_clock;

// Seconds since t0, including the work queued on `device` (CUDA kernels run asynchronously: waits
// for them; callers that have already read the results back pass none).
double seconds_since(FuserClock::time_point t0, const torch::Device& device = torch::kCPU);

// Throws std::invalid_argument naming the key when `options` cannot drive a fused pass: the
// uncertainty head, the view sets' offsets among data.frame_ids, both checkpoints.
void check_fused_options(const FusedEvalOptions& options);

class Fuser {
 public:
  // Loads the DepthNet (options.depth_checkpoint) and, with_mvs, the MVSNet
  // (options.mvs_checkpoint) onto options.device, in eval mode. Without the MVSNet only mono()
  // can be called.
  explicit Fuser(const FusedEvalOptions& options, bool with_mvs = true);

  struct Pass {
    torch::Tensor mono_depth, mono_std;  // [B,1,H,W]
    torch::Tensor mvs_depth;             // [B,1,H,W]: reference t, first view set
    std::vector<fusion::Observation> observations;  // per view set, as the filter took them
    fusion::FusionResult fused;
  };

  // The DepthNet alone: depth (m) and inverse-depth std (undefined without the uncertainty head)
  // of images [B,3,H,W] on device().
  std::pair<torch::Tensor, torch::Tensor> mono(const torch::Tensor& image);

  // The fused pass over a batch whose frame_ids hold the view sets' offsets (on device()).
  Pass run(const data::Batch& batch);

  bool has_mvs() const { return !mvs_.is_empty(); }
  const FusedEvalOptions& options() const { return options_; }
  const torch::Device& device() const { return device_; }
  // Time spent so far in the DepthNet, the MVSNet and the check + filter (seconds).
  double seconds_mono() const { return seconds_mono_; }
  double seconds_mvs() const { return seconds_mvs_; }
  double seconds_fusion() const { return seconds_fusion_; }

 private:
  FusedEvalOptions options_;
  torch::Device device_;
  nets::DepthNet depth_{nullptr};
  nets::CascadeMvsNet mvs_{nullptr};
  std::vector<fusion::MvsRun> runs_;
  size_t mvs_reference_ = 0;
  double seconds_mono_ = 0, seconds_mvs_ = 0, seconds_fusion_ = 0;
};

}  // namespace fd::eval
