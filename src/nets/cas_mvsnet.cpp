#include "fusiondepth/nets/cas_mvsnet.h"

#include <ATen/autocast_mode.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <utility>
#include <vector>

#include "fusiondepth/core/autocast.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/projection.h"
#include "cost_volume_cpu.h"

namespace fd::nets {

namespace F = torch::nn::functional;
using torch::indexing::Slice;

namespace {

// CasMVSNet's base interval: the depth range divided into 192 steps (48 hypotheses * ratio 4).
constexpr double kBaseIntervals = 192.0;
// Source-camera depth below which a warped point counts as behind the camera (sampled as zero).
constexpr double kMinWarpDepth = 1e-6;

// The autocast dispatch keys: excluded where the network's geometry must stay float32 under
// train.autocast (a bfloat16 matmul would move the warped pixels by up to a pixel).
const c10::DispatchKeySet kAutocastKeys({c10::DispatchKey::AutocastCPU, c10::DispatchKey::AutocastCUDA});

void check_sampling(int64_t d, double dmin, double dmax, const std::string& sampling) {
  FD_CHECK_ARG(sampling == "inverse" || sampling == "uniform",
               "depth hypothesis sampling must be 'inverse' or 'uniform', got '", sampling, "'");
  FD_CHECK_ARG(d >= 2, "the number of depth hypotheses must be at least 2, got ", d);
  FD_CHECK_ARG(std::isfinite(dmin) && dmin > 0 && std::isfinite(dmax) && dmax > dmin,
               "depth hypothesis range must satisfy 0 < dmin < dmax, got [", dmin, ", ", dmax, "]");
}

void check_matrices(const torch::Tensor& m, int64_t batch, const char* name) {
  TORCH_CHECK(m.defined() && m.dim() == 3 && m.size(0) == batch && m.size(1) == 4 && m.size(2) == 4,
              name, " must be [B,4,4] with B = ", batch, ", got ",
              m.defined() ? m.sizes() : torch::IntArrayRef{});
}

// Conv (no bias) + BN + ReLU appended to `seq` (2D).
void add_conv_bn_relu(torch::nn::Sequential& seq, int64_t in, int64_t out, int64_t kernel,
                      int64_t stride) {
  seq->push_back(torch::nn::Conv2d(
      torch::nn::Conv2dOptions(in, out, kernel).stride(stride).padding(kernel / 2).bias(false)));
  seq->push_back(torch::nn::BatchNorm2d(out));
  seq->push_back(torch::nn::ReLU());
}

// Inference of a float32 CPU layer, with oneDNN available and not switched off
// (at::globalContext().userEnabledMkldnn(), bench_train_step --mkldnn 0).
bool use_onednn(const torch::Tensor& x, const torch::Tensor& weight) {
  return !torch::GradMode::is_enabled() && x.is_cpu() && x.scalar_type() == torch::kFloat32 &&
         weight.scalar_type() == torch::kFloat32 && at::hasMKLDNN() && at::globalContext().userEnabledMkldnn();
}

// A Conv3d (same parameters, same checkpoints) that runs on oneDNN in inference on CPU at every
// batch size. ATen picks its slow reference kernel (slow_conv3d) for 3x3x3 kernels at batch 1
// when the input is small (its heuristic: N * C * D * H <= 20480, e.g. the first stage's
// [1, 8, 48, 24, 80] volume at 96x320), 2.5x slower here than oneDNN's; with gradients, or
// off CPU, or with oneDNN off (at::globalContext().userEnabledMkldnn()), ATen decides as before.
class Conv3dOneDnnImpl : public torch::nn::Conv3dImpl {
 public:
  using torch::nn::Conv3dImpl::Conv3dImpl;
  torch::Tensor forward(const torch::Tensor& x) {
    if (use_onednn(x, weight) && options.padding_mode().index() == 0 /* kZeros */) {
      const auto& pad = c10::get<torch::ExpandingArray<3>>(options.padding());
      return at::mkldnn_convolution(x.contiguous(), weight, bias.defined() ? c10::optional<torch::Tensor>(bias)
                                                                           : c10::nullopt,
                                    *pad, *options.stride(), *options.dilation(), options.groups());
    }
    return torch::nn::Conv3dImpl::forward(x);
  }
};
TORCH_MODULE(Conv3dOneDnn);

// The 3x3x3 transposed convolution of stride 2 and padding 1 (no bias) as eight oneDNN
// convolutions, one per output parity (sub-pixel decomposition): along each axis, output 2m is
// x[m] w[1] and output 2m + 1 is x[m] w[2] + x[m + 1] w[0], so each parity is a correlation with
// a 1- or 2-tap slice of the kernel over the input padded by one zero at the end. The same
// multiply-adds as the transposed convolution, where ATen runs its reference kernel
// (slow_conv_transpose3d) on CPU. weight: [Cin, Cout, 3, 3, 3]; output cropped to `size`.
torch::Tensor conv_transpose3d_stride2_onednn(const torch::Tensor& x, const torch::Tensor& weight,
                                              const std::vector<int64_t>& size) {
  const auto padded = F::pad(x.contiguous(), F::PadFuncOptions({0, 1, 0, 1, 0, 1}));
  const auto w = weight.transpose(0, 1);  // [Cout, Cin, 3, 3, 3]: a correlation kernel's layout
  const int64_t n_d = x.size(2), n_h = x.size(3), n_w = x.size(4);
  auto out = torch::empty({x.size(0), weight.size(1), 2 * n_d, 2 * n_h, 2 * n_w}, x.options());
  const auto taps_even = torch::tensor({1}, torch::kInt64), taps_odd = torch::tensor({2, 0}, torch::kInt64);
  for (int pd = 0; pd < 2; ++pd) {
    for (int ph = 0; ph < 2; ++ph) {
      for (int pw = 0; pw < 2; ++pw) {
        auto k = w.index_select(2, pd ? taps_odd : taps_even)
                     .index_select(3, ph ? taps_odd : taps_even)
                     .index_select(4, pw ? taps_odd : taps_even)
                     .contiguous();
        auto y = at::mkldnn_convolution(padded, k, c10::nullopt, {0, 0, 0}, {1, 1, 1}, {1, 1, 1}, 1);
        y = y.slice(2, 0, n_d).slice(3, 0, n_h).slice(4, 0, n_w);  // a 1-tap axis gives n + 1
        out.slice(2, pd, c10::nullopt, 2).slice(3, ph, c10::nullopt, 2).slice(4, pw, c10::nullopt, 2).copy_(y);
      }
    }
  }
  return out.slice(2, 0, size[0]).slice(3, 0, size[1]).slice(4, 0, size[2]);
}

// 3x3x3 Conv3d (no bias) + BN + ReLU.
torch::nn::Sequential conv3d_bn_relu(int64_t in, int64_t out, int64_t stride) {
  return torch::nn::Sequential(
      Conv3dOneDnn(torch::nn::Conv3dOptions(in, out, 3).stride(stride).padding(1).bias(false)),
      torch::nn::BatchNorm3d(out), torch::nn::ReLU());
}

// Per-image normalisation to zero mean and unit variance over channels and pixels (CasMVSNet
// normalises its input images so).
torch::Tensor normalize_image(const torch::Tensor& image) {
  auto flat = image.flatten(1);
  auto mean = flat.mean(1, /*keepdim=*/true);
  auto var = (flat - mean).pow(2).mean(1, /*keepdim=*/true);
  return ((flat - mean) / (var.sqrt() + 1e-8)).view_as(image);
}

// The interval of stage k in the sampled quantity (metres or 1/m).
double stage_interval(const CascadeMvsOptions& o, size_t k) {
  const double range = o.sampling == "inverse" ? 1.0 / o.depth_min - 1.0 / o.depth_max
                                                : o.depth_max - o.depth_min;
  return range / kBaseIntervals * o.interval_ratios[k];
}

// P = K_src src_from_ref K_ref^-1 [B,4,4] in float64: maps (d u, d v, d, 1) of a reference pixel
// at depth d to the source's homogeneous pixel (homography_warp and variance_volume's kernel).
torch::Tensor source_projection(const torch::Tensor& K_src, const torch::Tensor& src_from_ref, const torch::Tensor& K_ref) {
  return torch::bmm(torch::bmm(K_src.to(torch::kFloat64), src_from_ref.to(torch::kFloat64)),
                    torch::linalg_inv(K_ref.to(torch::kFloat64)));
}

// CasMVSNet's confidence: 4-bin probability mass around floor(expected index), no gradient.
torch::Tensor photometric_confidence(const torch::Tensor& probability) {
  torch::NoGradGuard no_grad;
  const auto b = probability.size(0), d = probability.size(1);
  const auto h = probability.size(2), w = probability.size(3);
  auto p = probability.detach();
  auto padded = torch::cat({torch::zeros({b, 1, h, w}, p.options()), p,
                            torch::zeros({b, 2, h, w}, p.options())},
                           1);  // [B,D+3,h,w]: padded[k] = p[k-1]
  auto sum4 = padded.slice(1, 0, d) + padded.slice(1, 1, d + 1) + padded.slice(1, 2, d + 2) +
              padded.slice(1, 3, d + 3);  // sum4[k] = p[k-1] + p[k] + p[k+1] + p[k+2]
  auto index = torch::arange(d, p.options()).view({1, d, 1, 1});
  auto expected = (p * index).sum(1, /*keepdim=*/true);
  auto i = expected.floor().clamp(0, static_cast<double>(d - 1)).to(torch::kLong);
  return sum4.gather(1, i);
}

}  // namespace

namespace detail {

// CasMVSNet's feature pyramid (FPN-like): conv0 at full resolution (b channels), conv1 at 1/2
// (2b), conv2 at 1/4 (4b); outputs 4b channels at 1/4, 2b at 1/2 and b at full resolution.
class CasFeatureNetImpl : public torch::nn::Module {
 public:
  explicit CasFeatureNetImpl(int64_t base) {
    const int64_t b1 = base, b2 = 2 * base, b4 = 4 * base;
    torch::nn::Sequential conv0, conv1, conv2;
    add_conv_bn_relu(conv0, 3, b1, 3, 1);
    add_conv_bn_relu(conv0, b1, b1, 3, 1);
    add_conv_bn_relu(conv1, b1, b2, 5, 2);
    add_conv_bn_relu(conv1, b2, b2, 3, 1);
    add_conv_bn_relu(conv1, b2, b2, 3, 1);
    add_conv_bn_relu(conv2, b2, b4, 5, 2);
    add_conv_bn_relu(conv2, b4, b4, 3, 1);
    add_conv_bn_relu(conv2, b4, b4, 3, 1);
    conv0_ = register_module("conv0", conv0);
    conv1_ = register_module("conv1", conv1);
    conv2_ = register_module("conv2", conv2);
    out1_ = register_module("out1",
                            torch::nn::Conv2d(torch::nn::Conv2dOptions(b4, b4, 1).bias(false)));
    inner1_ = register_module("inner1",
                              torch::nn::Conv2d(torch::nn::Conv2dOptions(b2, b4, 1).bias(true)));
    inner2_ = register_module("inner2",
                              torch::nn::Conv2d(torch::nn::Conv2dOptions(b1, b4, 1).bias(true)));
    out2_ = register_module(
        "out2", torch::nn::Conv2d(torch::nn::Conv2dOptions(b4, b2, 3).padding(1).bias(false)));
    out3_ = register_module(
        "out3", torch::nn::Conv2d(torch::nn::Conv2dOptions(b4, b1, 3).padding(1).bias(false)));
  }

  // image: [N,3,H,W] (normalised), H, W multiples of 4 -> {1/4, 1/2, full} features.
  std::vector<torch::Tensor> forward(const torch::Tensor& image) {
    auto c0 = conv0_->forward(image);
    auto c1 = conv1_->forward(c0);
    auto c2 = conv2_->forward(c1);
    std::vector<torch::Tensor> out;
    out.push_back(out1_->forward(c2));
    auto intra = upsample_to(c2, c1) + inner1_->forward(c1);
    out.push_back(out2_->forward(intra));
    intra = upsample_to(intra, c0) + inner2_->forward(c0);
    out.push_back(out3_->forward(intra));
    return out;
  }

 private:
  // Nearest x2 upsampling of x to the spatial size of `like`.
  static torch::Tensor upsample_to(const torch::Tensor& x, const torch::Tensor& like) {
    return F::interpolate(x, F::InterpolateFuncOptions()
                                 .size(std::vector<int64_t>{like.size(2), like.size(3)})
                                 .mode(torch::kNearest));
  }

  torch::nn::Sequential conv0_{nullptr}, conv1_{nullptr}, conv2_{nullptr};
  torch::nn::Conv2d out1_{nullptr}, inner1_{nullptr}, inner2_{nullptr};
  torch::nn::Conv2d out2_{nullptr}, out3_{nullptr};
};

// CasMVSNet's CostRegNet: 3D U-Net with channels 8, 16, 32, 64 (three stride-2 levels over D, h,
// w), transposed 3D convs (+ BN + ReLU) back up with additive skips, a final 3x3x3 conv to one
// channel (no BN, no bias: a bias would cancel in the softmax). The transposed convs get the
// skip's size, so D, h and w need not be multiples of 8.
class CasCostRegNetImpl : public torch::nn::Module {
 public:
  explicit CasCostRegNetImpl(int64_t in_channels) {
    conv0_ = register_module("conv0", conv3d_bn_relu(in_channels, 8, 1));
    conv1_ = register_module("conv1", conv3d_bn_relu(8, 16, 2));
    conv2_ = register_module("conv2", conv3d_bn_relu(16, 16, 1));
    conv3_ = register_module("conv3", conv3d_bn_relu(16, 32, 2));
    conv4_ = register_module("conv4", conv3d_bn_relu(32, 32, 1));
    conv5_ = register_module("conv5", conv3d_bn_relu(32, 64, 2));
    conv6_ = register_module("conv6", conv3d_bn_relu(64, 64, 1));
    up7_ = register_module("up7", deconv(64, 32));
    bn7_ = register_module("bn7", torch::nn::BatchNorm3d(32));
    up9_ = register_module("up9", deconv(32, 16));
    bn9_ = register_module("bn9", torch::nn::BatchNorm3d(16));
    up11_ = register_module("up11", deconv(16, 8));
    bn11_ = register_module("bn11", torch::nn::BatchNorm3d(8));
    prob_ = register_module(
        "prob", Conv3dOneDnn(torch::nn::Conv3dOptions(8, 1, 3).padding(1).bias(false)));
  }

  // cost: [B,C,D,h,w] -> [B,1,D,h,w].
  torch::Tensor forward(const torch::Tensor& cost) {
    auto c0 = conv0_->forward(cost);
    auto c2 = conv2_->forward(conv1_->forward(c0));
    auto c4 = conv4_->forward(conv3_->forward(c2));
    auto x = conv6_->forward(conv5_->forward(c4));
    x = c4 + up(x, up7_, bn7_, c4);
    x = c2 + up(x, up9_, bn9_, c2);
    x = c0 + up(x, up11_, bn11_, c0);
    return prob_->forward(x);
  }

 private:
  static torch::nn::ConvTranspose3d deconv(int64_t in, int64_t out) {
    return torch::nn::ConvTranspose3d(
        torch::nn::ConvTranspose3dOptions(in, out, 3).stride(2).padding(1).bias(false));
  }

  static torch::Tensor up(const torch::Tensor& x, torch::nn::ConvTranspose3d& layer,
                          torch::nn::BatchNorm3d& bn, const torch::Tensor& skip) {
    const std::vector<int64_t> size = {skip.size(2), skip.size(3), skip.size(4)};
    auto y = use_onednn(x, layer->weight)
                 ? conv_transpose3d_stride2_onednn(x, layer->weight, size)
                 : layer->forward(x, c10::optional<at::IntArrayRef>(at::IntArrayRef(size)));
    return torch::relu(bn->forward(y));
  }

  torch::nn::Sequential conv0_{nullptr}, conv1_{nullptr}, conv2_{nullptr}, conv3_{nullptr};
  torch::nn::Sequential conv4_{nullptr}, conv5_{nullptr}, conv6_{nullptr};
  torch::nn::ConvTranspose3d up7_{nullptr}, up9_{nullptr}, up11_{nullptr};
  torch::nn::BatchNorm3d bn7_{nullptr}, bn9_{nullptr}, bn11_{nullptr};
  Conv3dOneDnn prob_{nullptr};
};

// f_u: entropy [B,1,h,w] (nats) -> log-variance [B,1,h,w]; 3x3 convs 1->8, 8->8 (ReLU), 8->1.
class CasUncertaintyHeadImpl : public torch::nn::Module {
 public:
  CasUncertaintyHeadImpl() {
    conv1_ = register_module("conv1", conv3x3(1, 8));
    conv2_ = register_module("conv2", conv3x3(8, 8));
    conv3_ = register_module("conv3", conv3x3(8, 1));
    torch::NoGradGuard no_grad;
    conv3_->weight.mul_(0.1);
    conv3_->bias.fill_(std::log(0.1 * 0.1));
  }

  torch::Tensor forward(const torch::Tensor& entropy) {
    auto x = torch::relu(conv1_->forward(entropy));
    x = torch::relu(conv2_->forward(x));
    return conv3_->forward(x);
  }

 private:
  static torch::nn::Conv2d conv3x3(int64_t in, int64_t out) {
    return torch::nn::Conv2d(torch::nn::Conv2dOptions(in, out, 3).padding(1));
  }

  torch::nn::Conv2d conv1_{nullptr}, conv2_{nullptr}, conv3_{nullptr};
};

}  // namespace detail

CascadeMvsNetImpl::CascadeMvsNetImpl(const CascadeMvsOptions& options) : options_(options) {
  options_.Check();
  const int64_t base = options_.base_channels;
  feature_ = register_module("feature", std::make_shared<detail::CasFeatureNetImpl>(base));
  const int64_t channels[3] = {4 * base, 2 * base, base};
  for (size_t k = 0; k < options_.num_depths.size(); ++k) {
    cost_reg_.push_back(register_module("cost_reg_" + std::to_string(k),
                                        std::make_shared<detail::CasCostRegNetImpl>(channels[k])));
    if (options_.uncertainty) {
      uncertainty_.push_back(register_module("uncertainty_" + std::to_string(k),
                                             std::make_shared<detail::CasUncertaintyHeadImpl>()));
    }
  }
}

MvsOutput CascadeMvsNetImpl::forward(const torch::Tensor& ref_image,
                                     const std::vector<torch::Tensor>& src_images,
                                     const torch::Tensor& K,
                                     const std::vector<torch::Tensor>& src_from_ref) {
  TORCH_CHECK(ref_image.defined() && ref_image.dim() == 4 && ref_image.size(1) == 3,
              "CascadeMvsNet: ref_image must be [B,3,H,W], got ",
              ref_image.defined() ? ref_image.sizes() : torch::IntArrayRef{});
  const int64_t B = ref_image.size(0), H = ref_image.size(2), W = ref_image.size(3);
  TORCH_CHECK(H >= 4 && W >= 4 && H % 4 == 0 && W % 4 == 0,
              "CascadeMvsNet: image height and width must be positive multiples of 4, got ", H, "x",
              W);
  TORCH_CHECK(!src_images.empty(), "CascadeMvsNet: needs at least one source image");
  TORCH_CHECK(src_from_ref.size() == src_images.size(), "CascadeMvsNet: ", src_images.size(),
              " source images but ", src_from_ref.size(), " poses");
  for (size_t s = 0; s < src_images.size(); ++s) {
    TORCH_CHECK(src_images[s].defined() && src_images[s].sizes() == ref_image.sizes(),
                "CascadeMvsNet: source image ", s, " must have the reference's shape ",
                ref_image.sizes(), ", got ",
                src_images[s].defined() ? src_images[s].sizes() : torch::IntArrayRef{});
    check_matrices(src_from_ref[s], B, "CascadeMvsNet: src_from_ref");
  }
  check_matrices(K, B, "CascadeMvsNet: K");

  // Features of all views at once: [(S+1)B, C, h, w] per level, reference first.
  std::vector<torch::Tensor> views = {ref_image};
  views.insert(views.end(), src_images.begin(), src_images.end());
  return forward_features(features(torch::cat(views, 0)), H, W, K, src_from_ref);
}

std::vector<torch::Tensor> CascadeMvsNetImpl::features(const torch::Tensor& images) {
  TORCH_CHECK(images.defined() && images.dim() == 4 && images.size(1) == 3,
              "CascadeMvsNet: images must be [N,3,H,W], got ", images.defined() ? images.sizes() : torch::IntArrayRef{});
  // Under autocast (train.autocast: bf16) only the convolutions run in reduced precision: the
  // feature pyramid and the cost regularisation's 3D convolutions (LibTorch 1.13's autocast runs
  // its transposed ones in float32). Their outputs go back to float32, so the hypotheses and the
  // variance (a difference of two sums: element-wise operations, which autocast leaves alone) are
  // float32; the warps exclude autocast themselves (homography_warp) and the softmax, regression,
  // entropy, f_u and confidence below.
  auto features = feature_->forward(normalize_image(images));
  if (core::any_autocast_enabled()) {
    for (auto& f : features) f = f.to(torch::kFloat32);
  }
  return features;
}

MvsOutput CascadeMvsNetImpl::forward_features(const std::vector<torch::Tensor>& features, int64_t H, int64_t W,
                                              const torch::Tensor& K,
                                              const std::vector<torch::Tensor>& src_from_ref) {
  const int64_t num_views = static_cast<int64_t>(src_from_ref.size()) + 1;
  TORCH_CHECK(features.size() >= options_.num_depths.size(), "CascadeMvsNet: ", features.size(),
              " feature levels for ", options_.num_depths.size(), " stages");
  TORCH_CHECK(features[0].size(0) % num_views == 0, "CascadeMvsNet: ", features[0].size(0),
              " feature rows are not ", num_views, " views of a batch");
  const int64_t B = features[0].size(0) / num_views;
  const bool autocast = core::any_autocast_enabled();

  MvsOutput out;
  torch::Tensor prev_depth;
  for (size_t k = 0; k < options_.num_depths.size(); ++k) {
    const auto& feat = features[k];
    const int64_t h = feat.size(2), w = feat.size(3);
    const int64_t d = options_.num_depths[k];
    auto K_k = geometry::scale_intrinsics(K, static_cast<int>(W), static_cast<int>(H),
                                          static_cast<int>(w), static_cast<int>(h))
                   .to(feat.dtype());
    MvsStageOutput stage;
    if (k == 0) {
      stage.hypotheses = depth_hypotheses_initial(B, d, h, w, options_.depth_min,
                                                  options_.depth_max, options_.sampling,
                                                  feat.options());
    } else {
      auto prev = F::interpolate(prev_depth.detach(),
                                 F::InterpolateFuncOptions()
                                     .size(std::vector<int64_t>{h, w})
                                     .mode(torch::kBilinear)
                                     .align_corners(false));
      stage.hypotheses = depth_hypotheses_around(prev, d, stage_interval(options_, k),
                                                 options_.depth_min, options_.depth_max,
                                                 options_.sampling);
    }

    std::vector<torch::Tensor> sources;
    for (int64_t s = 1; s < num_views; ++s) sources.push_back(feat.slice(0, s * B, (s + 1) * B));
    auto variance = variance_volume(feat.slice(0, 0, B), sources, K_k, src_from_ref, stage.hypotheses,
                                    fused_cost_volume_);

    auto cost = cost_reg_[k]->forward(variance).squeeze(1);  // [B,D,h,w]
    c10::impl::ExcludeDispatchKeyGuard no_autocast(kAutocastKeys);
    if (autocast) cost = cost.to(torch::kFloat32);
    stage.probability = torch::softmax(cost, 1);
    stage.depth = regress_depth(stage.probability, stage.hypotheses);
    stage.entropy = probability_entropy(stage.probability);
    if (options_.uncertainty) stage.log_var = uncertainty_[k]->forward(stage.entropy);
    stage.confidence = photometric_confidence(stage.probability);
    prev_depth = stage.depth;
    out.stages.push_back(std::move(stage));
  }
  return out;
}

torch::Tensor depth_hypotheses_initial(int64_t b, int64_t d, int64_t h, int64_t w, double dmin,
                                       double dmax, const std::string& sampling,
                                       const torch::TensorOptions& options) {
  check_sampling(d, dmin, dmax, sampling);
  FD_CHECK_ARG(b >= 1 && h >= 1 && w >= 1, "depth hypotheses need a positive size, got B=", b,
               " h=", h, " w=", w);
  const auto dtype =
      options.has_dtype() ? c10::typeMetaToScalarType(options.dtype()) : torch::kFloat32;
  auto opts = options.dtype(torch::kFloat64);
  torch::Tensor values;
  if (sampling == "inverse") {
    values = torch::linspace(1.0 / dmin, 1.0 / dmax, d, opts).reciprocal();
  } else {
    values = torch::linspace(dmin, dmax, d, opts);
  }
  values = values.clamp(dmin, dmax).to(dtype);
  return values.view({1, d, 1, 1}).expand({b, d, h, w}).contiguous();
}

torch::Tensor depth_hypotheses_around(const torch::Tensor& prev_depth, int64_t d, double interval,
                                      double dmin, double dmax, const std::string& sampling) {
  TORCH_CHECK(prev_depth.defined() && prev_depth.dim() == 4 && prev_depth.size(1) == 1,
              "depth_hypotheses_around: prev_depth must be [B,1,h,w], got ",
              prev_depth.defined() ? prev_depth.sizes() : torch::IntArrayRef{});
  check_sampling(d, dmin, dmax, sampling);
  FD_CHECK_ARG(std::isfinite(interval) && interval > 0,
               "depth hypothesis interval must be a positive number, got ", interval);
  const bool inverse = sampling == "inverse";
  // The sampled quantity q (depth or inverse depth) and its range [lo, hi].
  const double lo = inverse ? 1.0 / dmax : dmin;
  const double hi = inverse ? 1.0 / dmin : dmax;
  const double step = std::min(interval, (hi - lo) / static_cast<double>(d - 1));
  const double span = step * static_cast<double>(d - 1);
  auto prev = prev_depth.detach().clamp(dmin, dmax);
  auto centre = inverse ? prev.reciprocal() : prev;
  // Smallest q of the window, shifted into [lo, hi - span].
  auto start = (centre - 0.5 * span).clamp(lo, std::max(lo, hi - span));
  auto offsets = torch::arange(d, prev.options()).view({1, d, 1, 1}) * step;  // [1,D,1,1]
  torch::Tensor depth;
  if (inverse) {
    depth = ((start + span) - offsets).reciprocal();  // decreasing 1/d: increasing depth
  } else {
    depth = start + offsets;
  }
  return depth.clamp(dmin, dmax).contiguous();
}

torch::Tensor homography_warp(const torch::Tensor& src_feature, const torch::Tensor& K_src,
                              const torch::Tensor& K_ref, const torch::Tensor& src_from_ref,
                              const torch::Tensor& hypotheses) {
  TORCH_CHECK(src_feature.defined() && src_feature.dim() == 4,
              "homography_warp: src_feature must be [B,C,h,w], got ",
              src_feature.defined() ? src_feature.sizes() : torch::IntArrayRef{});
  const int64_t b = src_feature.size(0), c = src_feature.size(1);
  const int64_t hs = src_feature.size(2), ws = src_feature.size(3);
  TORCH_CHECK(hypotheses.defined() && hypotheses.dim() == 4 && hypotheses.size(0) == b,
              "homography_warp: hypotheses must be [B,D,h,w] with B = ", b, ", got ",
              hypotheses.defined() ? hypotheses.sizes() : torch::IntArrayRef{});
  check_matrices(K_src, b, "homography_warp: K_src");
  check_matrices(K_ref, b, "homography_warp: K_ref");
  check_matrices(src_from_ref, b, "homography_warp: src_from_ref");
  const int64_t d = hypotheses.size(1), h = hypotheses.size(2), w = hypotheses.size(3);
  const auto dtype = src_feature.scalar_type();
  c10::impl::ExcludeDispatchKeyGuard no_autocast(kAutocastKeys);  // the geometry in the input's dtype

  auto P = source_projection(K_src, src_from_ref, K_ref).to(dtype);
  auto rot = P.index({Slice(), Slice(0, 3), Slice(0, 3)});    // [B,3,3]
  auto trans = P.index({Slice(), Slice(0, 3), Slice(3, 4)});  // [B,3,1]
  auto pix = geometry::pixel_grid(h, w, src_feature.options());  // [3,N]
  auto rays = torch::matmul(rot, pix);                           // [B,3,N]
  auto points = rays.unsqueeze(2) * hypotheses.to(dtype).reshape({b, 1, d, h * w}) +
                trans.unsqueeze(-1);  // [B,3,D,N]
  auto z = points.select(1, 2);       // [B,D,N]
  auto in_front = z > kMinWarpDepth;
  auto z_safe = torch::where(in_front, z, torch::ones_like(z));
  auto xy = points.slice(1, 0, 2) / z_safe.unsqueeze(1);  // [B,2,D,N]
  auto grid = geometry::normalize_pixels(xy.permute({0, 2, 3, 1}), hs, ws,
                                         /*align_corners=*/false);  // [B,D,N,2]
  // Far outside [-1,1] is zero either way; the clamp keeps grid_sample's indices small, and
  // points behind the source camera go outside too.
  grid = grid.clamp(-2.0, 2.0);
  grid = torch::where(in_front.unsqueeze(-1), grid, torch::full_like(grid, -2.0));
  auto sampled = F::grid_sample(src_feature, grid.reshape({b, d * h, w, 2}),
                                F::GridSampleFuncOptions()
                                    .mode(torch::kBilinear)
                                    .padding_mode(torch::kZeros)
                                    .align_corners(false));  // [B,C,D*h,w]
  return sampled.view({b, c, d, h, w});
}

torch::Tensor variance_volume(const torch::Tensor& ref, const std::vector<torch::Tensor>& sources,
                              const torch::Tensor& K, const std::vector<torch::Tensor>& src_from_ref,
                              const torch::Tensor& hypotheses, bool fused) {
  TORCH_CHECK(ref.defined() && ref.dim() == 4, "variance_volume: ref must be [B,C,h,w], got ",
              ref.defined() ? ref.sizes() : torch::IntArrayRef{});
  TORCH_CHECK(!sources.empty() && sources.size() == src_from_ref.size(), "variance_volume: ", sources.size(),
              " sources and ", src_from_ref.size(), " poses (at least one of each)");
  const int64_t b = ref.size(0);
  for (const auto& s : sources) {
    TORCH_CHECK(s.defined() && s.sizes() == ref.sizes(), "variance_volume: source features must have the reference's shape ",
                ref.sizes(), ", got ", s.defined() ? s.sizes() : torch::IntArrayRef{});
  }
  TORCH_CHECK(hypotheses.defined() && hypotheses.dim() == 4 && hypotheses.size(0) == b &&
                  hypotheses.size(2) == ref.size(2) && hypotheses.size(3) == ref.size(3),
              "variance_volume: hypotheses must be [B,D,h,w] at the features' size, got ",
              hypotheses.defined() ? hypotheses.sizes() : torch::IntArrayRef{});
  check_matrices(K, b, "variance_volume: K");
  for (const auto& p : src_from_ref) check_matrices(p, b, "variance_volume: src_from_ref");
  const bool cpu_kernel = fused && !torch::GradMode::is_enabled() && ref.is_cpu() &&
                          ref.scalar_type() == torch::kFloat32 && hypotheses.scalar_type() == torch::kFloat32;
  if (cpu_kernel) {
    std::vector<torch::Tensor> P;
    for (const auto& T : src_from_ref) {
      P.push_back(source_projection(K, T, K).index({Slice(), Slice(0, 3), Slice()}).to(torch::kFloat32).contiguous());
    }
    return detail::variance_volume_cpu(ref.contiguous(), sources, P, hypotheses, kMinWarpDepth);
  }
  // E[f^2] - E[f]^2 with the reference broadcast over D.
  auto ref_feat = ref.unsqueeze(2);  // [B,C,1,h,w]
  auto sum = ref_feat;
  auto sum_sq = ref_feat.pow(2);
  for (size_t s = 0; s < sources.size(); ++s) {
    auto warped = homography_warp(sources[s], K, K, src_from_ref[s], hypotheses);  // [B,C,D,h,w]
    sum = sum + warped;
    sum_sq = sum_sq + warped.pow(2);
  }
  const double inv_n = 1.0 / static_cast<double>(sources.size() + 1);
  return sum_sq * inv_n - (sum * inv_n).pow(2);
}

torch::Tensor regress_depth(const torch::Tensor& probability, const torch::Tensor& hypotheses) {
  TORCH_CHECK(probability.defined() && probability.dim() == 4,
              "regress_depth: probability must be [B,D,h,w], got ",
              probability.defined() ? probability.sizes() : torch::IntArrayRef{});
  TORCH_CHECK(hypotheses.defined() && hypotheses.sizes() == probability.sizes(),
              "regress_depth: hypotheses must have the probability's shape ", probability.sizes(),
              ", got ", hypotheses.defined() ? hypotheses.sizes() : torch::IntArrayRef{});
  return (probability * hypotheses).sum(1, /*keepdim=*/true);
}

torch::Tensor probability_entropy(const torch::Tensor& probability) {
  TORCH_CHECK(probability.defined() && probability.dim() == 4,
              "probability_entropy: probability must be [B,D,h,w], got ",
              probability.defined() ? probability.sizes() : torch::IntArrayRef{});
  // p log max(p, tiny): 0 at p = 0 with a finite gradient (log(tiny)) there.
  return -(probability * probability.clamp_min(1e-12).log()).sum(1, /*keepdim=*/true);
}

}  // namespace fd::nets
