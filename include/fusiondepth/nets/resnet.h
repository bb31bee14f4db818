// ResNet-18/34/50 encoder (the Monodepth2 encoder), written with the C++ frontend. Submodule names
// follow torchvision's resnet exactly (conv1, bn1, layer1..layer4 of blocks "0", "1", ..., each
// with conv1, bn1, conv2, bn2[, conv3, bn3][, downsample."0" conv, downsample."1" bn]), so a
// torchvision state_dict maps onto it by name; torchvision's `fc` is not part of the encoder.
#pragma once

#include <torch/nn.h>
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

#include "fusiondepth/nets/options.h"

namespace fd::nets {

class ResNetEncoderImpl : public torch::nn::Module {
 public:
  explicit ResNetEncoderImpl(const ResNetOptions& options = ResNetOptions());

  // x: [B,3N,H,W] in [0,1] (N = num_input_images), normalised here with normalize_input.
  // Returns 5 features: relu(bn1(conv1)) at 1/2, layer1 (after the max pool) at 1/4, layer2 at
  // 1/8, layer3 at 1/16, layer4 at 1/32; channels as channels(). H and W should be multiples of
  // 32 (the decoders rely on exact factors of 2).
  std::vector<torch::Tensor> forward(const torch::Tensor& x);

  // Channels of the 5 features: [64,64,128,256,512], or [64,256,512,1024,2048] for ResNet-50.
  std::vector<int64_t> channels() const;

  const ResNetOptions& options() const { return options_; }

  // Monodepth2's input normalisation: (x - 0.45) / 0.225, one constant for all channels.
  static torch::Tensor normalize_input(const torch::Tensor& x);

 private:
  torch::Tensor stem_conv(const torch::Tensor& x);

  ResNetOptions options_;
  torch::nn::Conv2d conv1{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr};
  torch::nn::Sequential layer1{nullptr};
  torch::nn::Sequential layer2{nullptr};
  torch::nn::Sequential layer3{nullptr};
  torch::nn::Sequential layer4{nullptr};
};

TORCH_MODULE(ResNetEncoder);

// Copies every tensor of the file (io::read_state_dict) whose name is a parameter or buffer of the encoder; names the
// encoder lacks (torchvision's fc.*) are ignored. With num_input_images N > 1, a 3-channel
// conv1.weight [64,3,7,7] is repeated N times along dim 1 and divided by N (as Monodepth2 does).
// A missing parameter or buffer (except num_batches_tracked, absent from old torchvision files)
// or a shape mismatch is a FileError naming the path and the parameter. Returns the number of
// tensors copied.
int64_t load_resnet_weights(ResNetEncoder& encoder, const std::string& path);

// Writes the encoder's parameters and buffers (state_dict names) with torch::pickle_save, a zip
// file that load_resnet_weights and Python's torch.load read. Written atomically.
void save_resnet_weights(const ResNetEncoder& encoder, const std::string& path);

}  // namespace fd::nets
