#include "fusiondepth/nets/resnet.h"

#include <torch/serialize.h>
#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <utility>

#include "fusiondepth/core/check.h"
#include "fusiondepth/io/state_dict.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/nets/layers.h"

namespace fd::nets {

namespace {

// ---------------------------------------------------------------------------------------------
// Blocks (torchvision's BasicBlock and Bottleneck, same submodule names).

torch::nn::Conv2d conv3x3(int64_t in, int64_t out, int64_t stride) {
  return torch::nn::Conv2d(
      torch::nn::Conv2dOptions(in, out, 3).stride(stride).padding(1).bias(false));
}

torch::nn::Conv2d conv1x1(int64_t in, int64_t out, int64_t stride) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 1).stride(stride).bias(false));
}

// downsample: "0" 1x1 conv with the block's stride, "1" batch norm.
torch::nn::Sequential make_downsample(int64_t in, int64_t out, int64_t stride) {
  return torch::nn::Sequential(conv1x1(in, out, stride), torch::nn::BatchNorm2d(out));
}

class BasicBlockImpl : public torch::nn::Module {
 public:
  static constexpr int64_t kExpansion = 1;

  BasicBlockImpl(int64_t inplanes, int64_t planes, int64_t stride) {
    conv1 = register_module("conv1", conv3x3(inplanes, planes, stride));
    bn1 = register_module("bn1", torch::nn::BatchNorm2d(planes));
    conv2 = register_module("conv2", conv3x3(planes, planes, 1));
    bn2 = register_module("bn2", torch::nn::BatchNorm2d(planes));
    if (stride != 1 || inplanes != planes * kExpansion) {
      downsample = register_module("downsample", make_downsample(inplanes, planes * kExpansion, stride));
    }
  }

  torch::Tensor forward(torch::Tensor x) {
    auto identity = downsample.is_empty() ? x : downsample->forward(x);
    auto out = bn1->forward(conv1->forward(x)).relu_();
    out = bn2->forward(conv2->forward(out));
    out += identity;
    return torch::relu_(out);
  }

 private:
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr};
  torch::nn::Sequential downsample{nullptr};
};
TORCH_MODULE(BasicBlock);

// torchvision's Bottleneck (ResNet v1.5): the stride sits on the 3x3 conv2.
class BottleneckImpl : public torch::nn::Module {
 public:
  static constexpr int64_t kExpansion = 4;

  BottleneckImpl(int64_t inplanes, int64_t planes, int64_t stride) {
    conv1 = register_module("conv1", conv1x1(inplanes, planes, 1));
    bn1 = register_module("bn1", torch::nn::BatchNorm2d(planes));
    conv2 = register_module("conv2", conv3x3(planes, planes, stride));
    bn2 = register_module("bn2", torch::nn::BatchNorm2d(planes));
    conv3 = register_module("conv3", conv1x1(planes, planes * kExpansion, 1));
    bn3 = register_module("bn3", torch::nn::BatchNorm2d(planes * kExpansion));
    if (stride != 1 || inplanes != planes * kExpansion) {
      downsample = register_module("downsample", make_downsample(inplanes, planes * kExpansion, stride));
    }
  }

  torch::Tensor forward(torch::Tensor x) {
    auto identity = downsample.is_empty() ? x : downsample->forward(x);
    auto out = bn1->forward(conv1->forward(x)).relu_();
    out = bn2->forward(conv2->forward(out)).relu_();
    out = bn3->forward(conv3->forward(out));
    out += identity;
    return torch::relu_(out);
  }

 private:
  torch::nn::Conv2d conv1{nullptr}, conv2{nullptr}, conv3{nullptr};
  torch::nn::BatchNorm2d bn1{nullptr}, bn2{nullptr}, bn3{nullptr};
  torch::nn::Sequential downsample{nullptr};
};
TORCH_MODULE(Bottleneck);

template <typename Block>
torch::nn::Sequential make_layer(int64_t& inplanes, int64_t planes, int blocks, int64_t stride) {
  torch::nn::Sequential layer;
  layer->push_back(Block(inplanes, planes, stride));
  inplanes = planes * Block::Impl::kExpansion;
  for (int i = 1; i < blocks; ++i) layer->push_back(Block(inplanes, planes, 1));
  return layer;
}

std::vector<int> block_counts(int num_layers) {
  if (num_layers == 18) return {2, 2, 2, 2};
  return {3, 4, 6, 3};  // 34 and 50
}

bool ends_with(const std::string& text, const std::string& suffix) {
  return text.size() >= suffix.size() &&
         text.compare(text.size() - suffix.size(), suffix.size(), suffix) == 0;
}

}  // namespace

// -----------------------------------------------------------------------------------------------

ResNetEncoderImpl::ResNetEncoderImpl(const ResNetOptions& options) : options_(options) {
  options_.Check();
  conv1 = register_module(
      "conv1", torch::nn::Conv2d(torch::nn::Conv2dOptions(3 * options_.num_input_images, 64, 7)
                                     .stride(2)
                                     .padding(3)
                                     .bias(false)));
  bn1 = register_module("bn1", torch::nn::BatchNorm2d(64));
  const auto counts = block_counts(options_.num_layers);
  int64_t inplanes = 64;
  auto make = [&](int64_t planes, int blocks, int64_t stride) {
    return options_.num_layers == 50 ? make_layer<Bottleneck>(inplanes, planes, blocks, stride)
                                     : make_layer<BasicBlock>(inplanes, planes, blocks, stride);
  };
  layer1 = register_module("layer1", make(64, counts[0], 1));
  layer2 = register_module("layer2", make(128, counts[1], 2));
  layer3 = register_module("layer3", make(256, counts[2], 2));
  layer4 = register_module("layer4", make(512, counts[3], 2));

  // torchvision's initialisation.
  for (const auto& module : modules(/*include_self=*/false)) {
    if (auto* conv = module->as<torch::nn::Conv2dImpl>()) {
      torch::nn::init::kaiming_normal_(conv->weight, 0.0, torch::kFanOut, torch::kReLU);
    } else if (auto* bn = module->as<torch::nn::BatchNorm2dImpl>()) {
      torch::nn::init::ones_(bn->weight);
      torch::nn::init::zeros_(bn->bias);
    }
  }
}

torch::Tensor ResNetEncoderImpl::normalize_input(const torch::Tensor& x) { return (x - 0.45) / 0.225; }

std::vector<int64_t> ResNetEncoderImpl::channels() const {
  const int64_t e = options_.num_layers == 50 ? 4 : 1;
  return {64, 64 * e, 128 * e, 256 * e, 512 * e};
}

// The stem convolution. On CPU, a stack of n > 1 images is convolved as n three-channel
// convolutions with the matching slices of the weight, summed (the same sum over the input
// channels, regrouped): oneDNN's kernel for three input channels is much faster than its
// general one (bench_ops, the PoseNet's stem forward + backward: 28.8 ms as one six-channel
// convolution, 20.2 ms as two at 96x320 batch 4).
torch::Tensor ResNetEncoderImpl::stem_conv(const torch::Tensor& x) {
  const int64_t n = options_.num_input_images;
  if (n == 1 || !x.device().is_cpu()) return conv1->forward(x);
  namespace F = torch::nn::functional;
  const auto opts = F::Conv2dFuncOptions().stride(conv1->options.stride()).padding(conv1->options.padding());
  torch::Tensor sum;
  for (int64_t i = 0; i < n; ++i) {
    auto part = F::conv2d(x.narrow(1, 3 * i, 3), conv1->weight.narrow(1, 3 * i, 3), opts);
    sum = i == 0 ? part : sum + part;
  }
  return sum;
}

std::vector<torch::Tensor> ResNetEncoderImpl::forward(const torch::Tensor& x) {
  TORCH_CHECK(x.dim() == 4 && x.size(1) == 3 * options_.num_input_images, "ResNetEncoder: input must be [B,",
              3 * options_.num_input_images, ",H,W], got ", x.sizes());
  std::vector<torch::Tensor> features;
  features.reserve(5);
  features.push_back(bn1->forward(stem_conv(normalize_input(x))).relu_());
  features.push_back(layer1->forward(max_pool2d(features.back(), 3, 2, 1)));
  features.push_back(layer2->forward(features.back()));
  features.push_back(layer3->forward(features.back()));
  features.push_back(layer4->forward(features.back()));
  return features;
}

// -----------------------------------------------------------------------------------------------


int64_t load_resnet_weights(ResNetEncoder& encoder, const std::string& path) {
  const auto state = io::read_state_dict(path);
  const auto& options = encoder->options();
  const int64_t n = options.num_input_images;
  // Check everything first, so that a failed load leaves the encoder untouched.
  std::vector<std::pair<torch::Tensor, torch::Tensor>> copies;  // (target, source)
  auto match = [&](const std::string& name, const torch::Tensor& target, bool required) {
    auto it = state.find(name);
    if (it == state.end()) {
      FD_CHECK_FILE(!required, path, ": parameter '", name, "' of the ResNet-", options.num_layers,
                    " encoder is missing from the file");
      return;
    }
    auto source = it->second;
    if (name == "conv1.weight" && n > 1 && source.dim() == 4 && target.dim() == 4 &&
        source.size(1) * n == target.size(1) && source.size(0) == target.size(0) &&
        source.size(2) == target.size(2) && source.size(3) == target.size(3)) {
      source = source.repeat({1, n, 1, 1}) / static_cast<double>(n);
    }
    FD_CHECK_FILE(source.sizes() == target.sizes(), path, ": parameter '", name, "' has shape ",
                  source.sizes(), " in the file but ", target.sizes(), " in the ResNet-",
                  options.num_layers, " encoder");
    copies.emplace_back(target, source);
  };
  for (const auto& item : encoder->named_parameters()) match(item.key(), item.value(), true);
  for (const auto& item : encoder->named_buffers()) {
    match(item.key(), item.value(), !ends_with(item.key(), "num_batches_tracked"));
  }
  torch::NoGradGuard no_grad;
  for (auto& [target, source] : copies) target.copy_(source);
  return static_cast<int64_t>(copies.size());
}

void save_resnet_weights(const ResNetEncoder& encoder, const std::string& path) {
  c10::Dict<std::string, torch::Tensor> dict;
  for (const auto& item : encoder->named_parameters()) dict.insert(item.key(), item.value().detach());
  for (const auto& item : encoder->named_buffers()) dict.insert(item.key(), item.value().detach());
  const std::vector<char> bytes = torch::pickle_save(c10::IValue(dict));
  io::write_file_atomic(path, std::string(bytes.begin(), bytes.end()));
}

}  // namespace fd::nets
