// PoseNet (Monodepth2's "separate_resnet"): a ResNet encoder of its own on two frames stacked
// along the channels (6 input channels) + the pose decoder: 1x1 conv 512->256 + ReLU, 3x3
// 256->256 + ReLU twice, 1x1 256->6, spatial mean, times 0.01, split into axis-angle and
// translation.
#pragma once

#include <torch/nn.h>
#include <torch/types.h>

#include "fusiondepth/nets/options.h"
#include "fusiondepth/nets/resnet.h"

namespace fd::nets {

struct PoseParameters {
  torch::Tensor axis_angle;   // [B,3], radians (axis * angle)
  torch::Tensor translation;  // [B,3], the depth's (scale-ambiguous) units
};

// Parameters: "encoder.*" (torchvision names, num_input_images = 2), "squeeze", "pose_0",
// "pose_1", "pose_2". Initialisation: encoder as torchvision, decoder LibTorch's default (as
// Monodepth2, nothing special): with the 0.01 output factor the initial pose is already close to
// the identity (rotations and translations of order 1e-2).
class PoseNetImpl : public torch::nn::Module {
 public:
  explicit PoseNetImpl(const PoseNetOptions& options = PoseNetOptions());

  // src_from_tgt [B,4,4] (maps target-frame points into the source frame), following
  // Monodepth2: for frame_id < 0 the network sees cat(source, target) and its transform is
  // inverted; for frame_id > 0 it sees cat(target, source), not inverted. target, source:
  // [B,3,H,W] in [0,1], H and W multiples of 32. frame_id must not be 0.
  torch::Tensor forward(const torch::Tensor& target, const torch::Tensor& source, int frame_id);

  // The network on cat(first, second) along the channels (temporal order: earlier frame first).
  PoseParameters forward_parameters(const torch::Tensor& first, const torch::Tensor& second);

  const PoseNetOptions& options() const { return options_; }
  ResNetEncoder& encoder() { return encoder_; }

 private:
  PoseNetOptions options_;
  ResNetEncoder encoder_{nullptr};
  torch::nn::Conv2d squeeze_{nullptr};
  torch::nn::Conv2d pose0_{nullptr};
  torch::nn::Conv2d pose1_{nullptr};
  torch::nn::Conv2d pose2_{nullptr};
};

TORCH_MODULE(PoseNet);

}  // namespace fd::nets
