#include "fusiondepth/nets/depth_net.h"

#include <torch/torch.h>

#include <cmath>
#include <string>

#include "fusiondepth/nets/layers.h"

namespace fd::nets {

namespace {

// Decoder channels at features 0..4.
constexpr int64_t kDecoderChannels[5] = {16, 32, 64, 128, 256};

// Monodepth2's Conv3x3: a 3x3 convolution of the input reflection-padded by one pixel. The
// module holds the convolution (padding 0); conv3x3() pads with fd::nets::reflection_pad2d, and
// runs the one-channel heads with fd::nets::conv3x3_one_output.
torch::nn::Conv2d reflect_conv3x3(int64_t in, int64_t out) {
  return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 3));
}

torch::Tensor conv3x3(torch::nn::Conv2d& conv, const torch::Tensor& x) {
  const auto padded = reflection_pad2d(x, 1);
  if (conv->options.out_channels() == 1) return conv3x3_one_output(padded, conv->weight, conv->bias);
  return conv->forward(padded);
}

}  // namespace

namespace detail {

// Monodepth2's depth decoder. For i = 4..0: ConvBlock (reflection-padded 3x3 conv + ELU)
// upconv_i_0, nearest x2 upsampling, concatenation of encoder feature i-1 (i > 0), ConvBlock
// upconv_i_1; heads at scales i < num_scales.
class DepthDecoderImpl : public torch::nn::Module {
 public:
  DepthDecoderImpl(const std::vector<int64_t>& encoder_channels, const DepthNetOptions& options)
      : num_scales_(options.num_scales) {
    TORCH_CHECK(encoder_channels.size() == 5, "DepthDecoder: expected 5 encoder channels");
    upconv0_.resize(5, torch::nn::Conv2d(nullptr));
    upconv1_.resize(5, torch::nn::Conv2d(nullptr));
    for (int i = 4; i >= 0; --i) {
      const int64_t in0 = i == 4 ? encoder_channels[4] : kDecoderChannels[i + 1];
      upconv0_[i] = register_module("upconv_" + std::to_string(i) + "_0",
                                    reflect_conv3x3(in0, kDecoderChannels[i]));
      const int64_t in1 = kDecoderChannels[i] + (i > 0 ? encoder_channels[i - 1] : 0);
      upconv1_[i] = register_module("upconv_" + std::to_string(i) + "_1",
                                    reflect_conv3x3(in1, kDecoderChannels[i]));
    }
    for (int s = 0; s < num_scales_; ++s) {
      disp_heads_.push_back(register_module("dispconv_" + std::to_string(s),
                                            reflect_conv3x3(kDecoderChannels[s], 1)));
      if (options.uncertainty) {
        uncertainty_heads_.push_back(register_module("uncertconv_" + std::to_string(s),
                                                     reflect_conv3x3(kDecoderChannels[s], 1)));
      }
    }

    // Initial inverse depth z0 (1/m) and, with init_depth, the disparity bias reaching it.
    torch::NoGradGuard no_grad;
    const double min_disp = 1.0 / options.max_depth;
    const double max_disp = 1.0 / options.min_depth;
    double z0 = min_disp + (max_disp - min_disp) * 0.5;
    if (options.init_depth > 0) {
      z0 = 1.0 / options.init_depth;
      const double p = (z0 - min_disp) / (max_disp - min_disp);  // sigmoid(bias), in (0,1)
      const double bias = std::log(p / (1.0 - p));
      for (auto& head : disp_heads_) {
        head->bias.fill_(bias);
        head->weight.mul_(0.1);
      }
    }
    const double log_var = 2.0 * std::log(0.1 * z0);
    for (auto& head : uncertainty_heads_) head->bias.fill_(log_var);
  }

  DepthNetOutput forward(const std::vector<torch::Tensor>& features, bool with_uncertainty) {
    TORCH_CHECK(features.size() == 5, "DepthDecoder: expected 5 features, got ", features.size());
    DepthNetOutput out;
    out.disp.resize(num_scales_);
    with_uncertainty = with_uncertainty && !uncertainty_heads_.empty();
    if (with_uncertainty) out.log_var.resize(num_scales_);
    auto x = features[4];
    for (int i = 4; i >= 0; --i) {
      x = conv3x3(upconv0_[i], x);
      torch::elu_(x);
      // Nearest x2 by scale factor, not by output size: the same pixels, and a traced module
      // (export) stays valid at any input size.
      x = torch::upsample_nearest2d(x, c10::nullopt, std::vector<double>{2.0, 2.0});
      if (i > 0) {
        const auto& skip = features[i - 1];
        TORCH_CHECK(skip.size(2) == x.size(2) && skip.size(3) == x.size(3),
                    "DepthDecoder: feature ", i - 1, " has size ", skip.sizes(),
                    ", expected the upsampled ", x.sizes(), " (input sides must be multiples of 32)");
        x = torch::cat({x, skip}, 1);
      }
      x = conv3x3(upconv1_[i], x);
      torch::elu_(x);
      if (i < num_scales_) {
        out.disp[i] = torch::sigmoid(conv3x3(disp_heads_[i], x));
        if (with_uncertainty) out.log_var[i] = conv3x3(uncertainty_heads_[i], x);
      }
    }
    return out;
  }

 private:
  int num_scales_;
  std::vector<torch::nn::Conv2d> upconv0_;
  std::vector<torch::nn::Conv2d> upconv1_;
  std::vector<torch::nn::Conv2d> disp_heads_;
  std::vector<torch::nn::Conv2d> uncertainty_heads_;
};

}  // namespace detail

DepthNetImpl::DepthNetImpl(const DepthNetOptions& options) : options_(options) {
  options_.Check();
  ResNetOptions encoder_options;
  encoder_options.num_layers = options_.num_layers;
  encoder_options.num_input_images = 1;
  encoder_ = register_module("encoder", ResNetEncoder(encoder_options));
  decoder_ = register_module(
      "decoder", std::make_shared<detail::DepthDecoderImpl>(encoder_->channels(), options_));
  if (!options_.weights.empty()) load_resnet_weights(encoder_, options_.weights);
}

DepthNetOutput DepthNetImpl::forward(const torch::Tensor& image) { return run(image, true); }

DepthNetOutput DepthNetImpl::forward_disparity(const torch::Tensor& image) { return run(image, false); }

DepthNetOutput DepthNetImpl::run(const torch::Tensor& image, bool with_uncertainty) {
  TORCH_CHECK(image.dim() == 4 && image.size(1) == 3, "DepthNet: image must be [B,3,H,W], got ",
              image.sizes());
  TORCH_CHECK(image.size(2) % 32 == 0 && image.size(3) % 32 == 0 && image.size(2) >= 64 &&
                  image.size(3) >= 64,
              "DepthNet: image height and width must be multiples of 32, at least 64, got ",
              image.sizes());
  return decoder_->forward(encoder_->forward(image), with_uncertainty);
}

torch::Tensor disp_to_inv_depth(const torch::Tensor& disp, double min_depth, double max_depth) {
  const double min_disp = 1.0 / max_depth;
  const double max_disp = 1.0 / min_depth;
  return min_disp + (max_disp - min_disp) * disp;
}

torch::Tensor disp_to_depth(const torch::Tensor& disp, double min_depth, double max_depth) {
  return disp_to_inv_depth(disp, min_depth, max_depth).reciprocal();
}

DepthEstimate depth_estimate(const DepthNetOutput& output, const DepthNetOptions& options) {
  TORCH_CHECK(!output.disp.empty(), "depth_estimate: the DepthNet output has no scales");
  DepthEstimate e;
  e.depth = disp_to_depth(output.disp[0], options.min_depth, options.max_depth);
  if (!output.log_var.empty()) e.inv_depth_std = torch::exp(0.5 * output.log_var[0]);
  return e;
}

}  // namespace fd::nets
