#include "fusiondepth/nets/pose_net.h"

#include <c10/core/impl/LocalDispatchKeySet.h>

#include <torch/torch.h>

#include "fusiondepth/geometry/se3.h"

namespace fd::nets {

PoseNetImpl::PoseNetImpl(const PoseNetOptions& options) : options_(options) {
  options_.Check();
  ResNetOptions encoder_options;
  encoder_options.num_layers = options_.num_layers;
  encoder_options.num_input_images = 2;
  encoder_ = register_module("encoder", ResNetEncoder(encoder_options));
  const int64_t in = encoder_->channels().back();
  squeeze_ = register_module("squeeze", torch::nn::Conv2d(torch::nn::Conv2dOptions(in, 256, 1)));
  pose0_ = register_module("pose_0",
                           torch::nn::Conv2d(torch::nn::Conv2dOptions(256, 256, 3).padding(1)));
  pose1_ = register_module("pose_1",
                           torch::nn::Conv2d(torch::nn::Conv2dOptions(256, 256, 3).padding(1)));
  pose2_ = register_module("pose_2", torch::nn::Conv2d(torch::nn::Conv2dOptions(256, 6, 1)));
  if (!options_.weights.empty()) load_resnet_weights(encoder_, options_.weights);
}

PoseParameters PoseNetImpl::forward_parameters(const torch::Tensor& first,
                                               const torch::Tensor& second) {
  TORCH_CHECK(first.dim() == 4 && first.size(1) == 3 && first.sizes() == second.sizes(),
              "PoseNet: both frames must be [B,3,H,W] of the same size, got ", first.sizes(),
              " and ", second.sizes());
  const auto features = encoder_->forward(torch::cat({first, second}, 1));
  auto x = torch::relu(squeeze_->forward(features.back()));
  x = torch::relu(pose0_->forward(x));
  x = torch::relu(pose1_->forward(x));
  // float32 from here on, also when the network ran under autocast (bf16/fp16).
  x = 0.01 * pose2_->forward(x).to(torch::kFloat32).mean({2, 3});  // [B,6]
  return {x.slice(1, 0, 3).contiguous(), x.slice(1, 3, 6).contiguous()};
}

torch::Tensor PoseNetImpl::forward(const torch::Tensor& target, const torch::Tensor& source,
                                   int frame_id) {
  TORCH_CHECK(frame_id != 0, "PoseNet: frame_id must be non-zero (the source frame's offset)");
  const bool invert = frame_id < 0;
  const auto p = invert ? forward_parameters(source, target) : forward_parameters(target, source);
  // The rotation in float32 even under autocast (mm/bmm would otherwise run in bf16/fp16).
  c10::impl::ExcludeDispatchKeyGuard no_autocast(
      c10::DispatchKeySet({c10::DispatchKey::AutocastCPU, c10::DispatchKey::AutocastCUDA}));
  return geometry::pose_from_axis_angle(p.axis_angle, p.translation, invert);
}

}  // namespace fd::nets
