// DepthNet: ResNet encoder + Monodepth2's depth decoder, with optional uncertainty heads
// (Poggi et al. 2020: a second 3x3 conv per scale beside the disparity conv, read as the
// log-variance of the inverse depth).
#pragma once

#include <torch/nn.h>
#include <torch/types.h>

#include <memory>
#include <vector>

#include "fusiondepth/nets/options.h"
#include "fusiondepth/nets/resnet.h"

namespace fd::nets {

struct DepthNetOutput {
  // Per scale s = 0..num_scales-1: [B,1,H/2^s,W/2^s], sigmoid disparity in (0,1) (see
  // disp_to_depth).
  std::vector<torch::Tensor> disp;
  // Same shapes: log-variance s of the inverse depth (disp_to_inv_depth, 1/m); the standard
  // deviation is exp(s/2). Empty without uncertainty heads.
  std::vector<torch::Tensor> log_var;
};

namespace detail {
class DepthDecoderImpl;  // private to depth_net.cpp
}  // namespace detail

// Parameters: "encoder.*" (torchvision names, see resnet.h) and "decoder.*".
// Initialisation: encoder as torchvision; decoder convs LibTorch's default (as Monodepth2).
// With init_depth > 0 the disparity heads' bias is set so that the output depth is init_depth
// and their weights are scaled by 0.1 (so the start is within a few percent of init_depth for any
// input). The uncertainty heads' bias starts at log((0.1 * z0)^2), z0 the initial inverse depth
// (1/init_depth, or the inverse depth at disparity 0.5): a standard deviation of 10 %.
class DepthNetImpl : public torch::nn::Module {
 public:
  explicit DepthNetImpl(const DepthNetOptions& options = DepthNetOptions());

  // image: [B,3,H,W] in [0,1], H and W multiples of 32, at least 64 (reflection padding at 1/32).
  DepthNetOutput forward(const torch::Tensor& image);
  // The same without the uncertainty heads (log_var empty): what L_mono trains, without their
  // convolutions.
  DepthNetOutput forward_disparity(const torch::Tensor& image);

  const DepthNetOptions& options() const { return options_; }
  ResNetEncoder& encoder() { return encoder_; }

 private:
  DepthNetOutput run(const torch::Tensor& image, bool with_uncertainty);

  DepthNetOptions options_;
  ResNetEncoder encoder_{nullptr};
  std::shared_ptr<detail::DepthDecoderImpl> decoder_;
};

TORCH_MODULE(DepthNet);

// Scaled disparity = inverse depth (1/m): 1/max_depth + (1/min_depth - 1/max_depth) * disp.
torch::Tensor disp_to_inv_depth(const torch::Tensor& disp, double min_depth, double max_depth);

// Depth in metres: 1 / disp_to_inv_depth(disp); disp 0 -> max_depth, disp 1 -> min_depth.
torch::Tensor disp_to_depth(const torch::Tensor& disp, double min_depth, double max_depth);

// The full-resolution (scale 0) outputs in physical units: depth [B,1,H,W] (metres, with the
// options' depth range) and the standard deviation of the inverse depth [B,1,H,W] (1/m,
// exp(log_var / 2); undefined without uncertainty heads).
struct DepthEstimate {
  torch::Tensor depth;
  torch::Tensor inv_depth_std;
};
DepthEstimate depth_estimate(const DepthNetOutput& output, const DepthNetOptions& options);

}  // namespace fd::nets
