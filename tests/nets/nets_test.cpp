#include <caffe2/serialize/inline_container.h>
#include <gtest/gtest.h>
#include <torch/serialize.h>
#include <torch/torch.h>

#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <fstream>
#include <iterator>
#include <map>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/io/npy.h"
#include "fusiondepth/io/state_dict.h"
#include "fusiondepth/io/text.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/options.h"
#include "fusiondepth/nets/pose_net.h"
#include "fusiondepth/nets/resnet.h"
#include "test_utils.h"

namespace fd::nets {
namespace {

using fd::testing::error_of;

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

ResNetOptions resnet_options(int num_layers, int num_input_images = 1) {
  ResNetOptions options;
  options.num_layers = num_layers;
  options.num_input_images = num_input_images;
  return options;
}

int64_t parameter_count(const torch::nn::Module& module) {
  int64_t count = 0;
  for (const auto& p : module.parameters()) count += p.numel();
  return count;
}

std::vector<int64_t> dims(const torch::Tensor& t) { return t.sizes().vec(); }

// 5 features with the encoder's channels at strides 2, 4, 8, 16, 32.
void expect_feature_shapes(ResNetEncoder& encoder, int64_t batch, int64_t height, int64_t width) {
  torch::NoGradGuard no_grad;
  encoder->eval();
  const int64_t in_channels = 3 * encoder->options().num_input_images;
  const auto features = encoder->forward(torch::rand({batch, in_channels, height, width}));
  const auto channels = encoder->channels();
  ASSERT_EQ(features.size(), 5u);
  ASSERT_EQ(channels.size(), 5u);
  for (size_t i = 0; i < 5; ++i) {
    const int64_t stride = int64_t{2} << i;
    EXPECT_EQ(dims(features[i]),
              (std::vector<int64_t>{batch, channels[i], height / stride, width / stride}))
        << "feature " << i;
  }
}

// A ResNet-18 with non-trivial batch-norm statistics.
ResNetEncoder trained_encoder(uint64_t seed, const ResNetOptions& options = ResNetOptions()) {
  torch::manual_seed(seed);
  ResNetEncoder encoder(options);
  torch::NoGradGuard no_grad;
  encoder->train();
  encoder->forward(torch::rand({2, 3 * options.num_input_images, 64, 64}));
  return encoder;
}

std::vector<char> read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<char>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

// ---------------------------------------------------------------------------------------------
// A state_dict file as Python's torch.save(model.state_dict(), path) writes it: a zip archive with
// data.pkl (pickle protocol 2, a collections.OrderedDict with a _metadata attribute set by BUILD,
// tensors through torch._utils._rebuild_tensor_v2 and persistent storage ids) and data/<key>.

struct PythonTensor {
  std::string name;
  torch::Tensor storage;  // 1-D, contiguous
  int64_t offset = 0;
  std::vector<int64_t> sizes;
  std::vector<int64_t> strides;
};

PythonTensor python_tensor(const std::string& name, const torch::Tensor& t) {
  auto c = t.detach().contiguous();
  return {name, c.reshape({-1}), 0, c.sizes().vec(), c.strides().vec()};
}

class PickleWriter {
 public:
  std::string bytes;

  void op(unsigned value) { bytes.push_back(static_cast<char>(static_cast<unsigned char>(value))); }

  void u32(uint32_t value) {
    for (int i = 0; i < 4; ++i) op((value >> (8 * i)) & 0xffu);
  }

  uint32_t memoize() {
    op('r');  // LONG_BINPUT
    u32(next_memo_);
    return next_memo_++;
  }

  void get(uint32_t id) {
    if (id < 256) {
      op('h');  // BINGET
      op(id);
    } else {
      op('j');  // LONG_BINGET
      u32(id);
    }
  }

  // Strings and globals are memoized and reused by reference, as Python's pickler does.
  void str(const std::string& text, bool reuse = false) {
    if (reuse && strings_.count(text)) return get(strings_[text]);
    op('X');  // BINUNICODE
    u32(static_cast<uint32_t>(text.size()));
    bytes += text;
    strings_[text] = memoize();
  }

  void global(const std::string& module, const std::string& name) {
    const auto key = module + "." + name;
    if (globals_.count(key)) return get(globals_[key]);
    op('c');
    bytes += module + "\n" + name + "\n";
    globals_[key] = memoize();
  }

  void integer(int64_t value) {
    if (value >= 0 && value < 256) {
      op('K');
      op(static_cast<unsigned>(value));
    } else if (value >= 0 && value < 65536) {
      op('M');
      op(value & 0xff);
      op((value >> 8) & 0xff);
    } else {
      op('J');
      u32(static_cast<uint32_t>(static_cast<int32_t>(value)));
    }
  }

  void int_tuple(const std::vector<int64_t>& values) {
    if (values.empty()) return op(')');
    if (values.size() > 3) op('(');
    for (auto v : values) integer(v);
    op(values.size() > 3 ? 't' : 0x84 + values.size());  // TUPLE or TUPLE1..3
    memoize();
  }

  void empty_ordered_dict() {
    global("collections", "OrderedDict");
    op(')');
    op('R');
    memoize();
  }

 private:
  uint32_t next_memo_ = 0;
  std::map<std::string, uint32_t> strings_;
  std::map<std::string, uint32_t> globals_;
};

std::string python_state_dict_pickle(const std::vector<PythonTensor>& tensors) {
  PickleWriter p;
  p.op(0x80);  // PROTO 2
  p.op(2);
  p.empty_ordered_dict();
  p.op('(');  // MARK
  for (size_t k = 0; k < tensors.size(); ++k) {
    const auto& t = tensors[k];
    p.str(t.name);
    p.global("torch._utils", "_rebuild_tensor_v2");
    p.op('(');
    p.op('(');
    p.str("storage", true);
    p.global("torch", t.storage.scalar_type() == torch::kLong ? "LongStorage" : "FloatStorage");
    p.str(std::to_string(k));
    p.str("cpu", true);
    p.integer(t.storage.numel());
    p.op('t');
    p.memoize();
    p.op('Q');  // BINPERSID
    p.integer(t.offset);
    p.int_tuple(t.sizes);
    p.int_tuple(t.strides);
    p.op(0x89);  // NEWFALSE: requires_grad
    p.empty_ordered_dict();  // backward hooks
    p.op('t');
    p.memoize();
    p.op('R');
    p.memoize();
  }
  p.op('u');  // SETITEMS
  // state: {'_metadata': OrderedDict({'': {'version': 1}})}, applied with BUILD.
  p.op('}');
  p.memoize();
  p.str("_metadata");
  p.empty_ordered_dict();
  p.op('(');
  p.str("");
  p.op('}');
  p.memoize();
  p.str("version");
  p.integer(1);
  p.op('s');
  p.op('u');
  p.op('s');
  p.op('b');  // BUILD
  p.op('.');  // STOP
  return p.bytes;
}

void write_python_state_dict(const std::string& path, const std::vector<PythonTensor>& tensors) {
  const auto pickle = python_state_dict_pickle(tensors);
  caffe2::serialize::PyTorchStreamWriter writer(path);
  writer.writeRecord("data.pkl", pickle.data(), pickle.size());
  for (size_t k = 0; k < tensors.size(); ++k) {
    const auto& s = tensors[k].storage;
    writer.writeRecord("data/" + std::to_string(k), s.data_ptr(),
                       static_cast<size_t>(s.numel()) * s.element_size());
  }
  writer.writeEndOfFile();
}

// ---------------------------------------------------------------------------------------------
// Encoder

TEST(ResNetEncoder, ResNet18FeatureShapesAndSize) {
  torch::manual_seed(0);
  ResNetEncoder encoder(resnet_options(18));
  EXPECT_EQ(encoder->channels(), (std::vector<int64_t>{64, 64, 128, 256, 512}));
  expect_feature_shapes(encoder, 2, 64, 128);
  // torchvision's resnet18 has 11,689,512 parameters, of which fc has 512 * 1000 + 1000.
  EXPECT_EQ(parameter_count(*encoder), 11689512 - 513000);
}

TEST(ResNetEncoder, ResNet34And50FeatureShapesSizesAndNames) {
  torch::manual_seed(0);
  ResNetEncoder r34(resnet_options(34));
  EXPECT_EQ(r34->channels(), (std::vector<int64_t>{64, 64, 128, 256, 512}));
  expect_feature_shapes(r34, 1, 32, 64);
  EXPECT_EQ(parameter_count(*r34), 21797672 - 513000);  // torchvision resnet34 minus fc
  EXPECT_TRUE(r34->named_parameters().contains("layer3.5.conv2.weight"));

  ResNetEncoder r50(resnet_options(50));
  EXPECT_EQ(r50->channels(), (std::vector<int64_t>{64, 256, 512, 1024, 2048}));
  expect_feature_shapes(r50, 1, 32, 64);
  EXPECT_EQ(parameter_count(*r50), 25557032 - 2049000);  // torchvision resnet50 minus fc
  const auto params = r50->named_parameters();
  for (const char* name : {"layer1.0.conv3.weight", "layer1.0.bn3.bias", "layer1.0.downsample.0.weight",
                           "layer2.3.conv1.weight", "layer4.2.bn3.weight"}) {
    EXPECT_TRUE(params.contains(name)) << name;
  }
  // The stride sits on the 3x3 conv (torchvision's ResNet v1.5).
  EXPECT_EQ(dims(params["layer2.0.conv2.weight"]), (std::vector<int64_t>{128, 128, 3, 3}));
  EXPECT_EQ(dims(params["layer2.0.conv3.weight"]), (std::vector<int64_t>{512, 128, 1, 1}));
}

TEST(ResNetEncoder, SixChannelVariant) {
  torch::manual_seed(0);
  ResNetEncoder encoder(resnet_options(18, 2));
  EXPECT_EQ(dims(encoder->named_parameters()["conv1.weight"]), (std::vector<int64_t>{64, 6, 7, 7}));
  expect_feature_shapes(encoder, 2, 64, 64);
  EXPECT_EQ(parameter_count(*encoder), 11689512 - 513000 + 64 * 3 * 7 * 7);
  torch::NoGradGuard no_grad;
  EXPECT_ANY_THROW(encoder->forward(torch::rand({2, 3, 64, 64})));
}

// The stem of a stacked-image encoder runs as one three-channel convolution per image on CPU;
// the features must be those of the one six-channel convolution (and batch norm, ReLU).
TEST(ResNetEncoder, SixChannelStemEqualsOneConvolution) {
  torch::manual_seed(0);
  ResNetEncoder encoder(resnet_options(18, 2));
  encoder->eval();
  auto params = encoder->named_parameters();
  auto buffers = encoder->named_buffers();
  {
    // Non-trivial batch-norm statistics so that the comparison sees them.
    torch::NoGradGuard no_grad;
    buffers["bn1.running_mean"].uniform_(-0.5, 0.5);
    buffers["bn1.running_var"].uniform_(0.5, 2.0);
    params["bn1.weight"].uniform_(0.5, 1.5);
    params["bn1.bias"].uniform_(-0.5, 0.5);
  }
  const auto x = torch::rand({2, 6, 64, 96});
  namespace F = torch::nn::functional;
  auto& weight = params["conv1.weight"];
  const auto conv = F::conv2d(ResNetEncoderImpl::normalize_input(x), weight, F::Conv2dFuncOptions().stride(2).padding(3));
  const auto expected = torch::relu(F::batch_norm(
      conv, buffers["bn1.running_mean"], buffers["bn1.running_var"],
      F::BatchNormFuncOptions().weight(params["bn1.weight"]).bias(params["bn1.bias"]).training(false)));
  const auto features = encoder->forward(x);
  ASSERT_EQ(features[0].sizes(), expected.sizes());
  EXPECT_LT((features[0] - expected).abs().max().item<double>(), 1e-4);
  EXPECT_GT(expected.abs().max().item<double>(), 1.0);  // the comparison is not of zeros
  // The weight's gradient through the two slices equals the one through the whole weight.
  const auto upstream = torch::randn(expected.sizes());
  (expected * upstream).sum().backward();
  const auto expected_grad = weight.grad().clone();
  weight.mutable_grad().reset();
  (features[0] * upstream).sum().backward();
  EXPECT_LT((weight.grad() - expected_grad).abs().max().item<double>(), 1e-3 * expected_grad.abs().max().item<double>());
  EXPECT_GT(expected_grad.abs().max().item<double>(), 0.0);
}

TEST(ResNetEncoder, TorchvisionParameterNames) {
  ResNetEncoder encoder;
  const auto params = encoder->named_parameters();
  const auto buffers = encoder->named_buffers();
  for (const char* name :
       {"conv1.weight", "bn1.weight", "bn1.bias", "layer1.0.conv1.weight", "layer1.0.bn1.weight",
        "layer1.1.conv2.weight", "layer1.1.bn2.bias", "layer2.0.downsample.0.weight",
        "layer2.0.downsample.1.weight", "layer3.0.downsample.1.bias", "layer4.1.conv2.weight"}) {
    EXPECT_TRUE(params.contains(name)) << name;
  }
  for (const char* name : {"bn1.running_mean", "bn1.num_batches_tracked",
                           "layer2.0.downsample.1.running_mean", "layer2.0.downsample.1.running_var",
                           "layer4.1.bn2.running_var"}) {
    EXPECT_TRUE(buffers.contains(name)) << name;
  }
  for (const char* name : {"layer1.0.downsample.0.weight", "layer2.2.conv1.weight", "fc.weight",
                           "conv1.bias", "layer1.0.conv3.weight"}) {
    EXPECT_FALSE(params.contains(name)) << name;
  }
  EXPECT_EQ(params.size(), 60u);   // torchvision's 62 minus fc.weight, fc.bias
  EXPECT_EQ(buffers.size(), 60u);  // 20 batch norms x 3
}

TEST(ResNetEncoder, TorchvisionInitialisation) {
  torch::manual_seed(0);
  ResNetEncoder encoder;
  const auto params = encoder->named_parameters();
  // kaiming_normal, fan_out, relu: std = sqrt(2 / (64 * 7 * 7)).
  const auto w = params["conv1.weight"];
  EXPECT_NEAR(w.std().item<double>(), std::sqrt(2.0 / (64 * 49)), 0.1 * std::sqrt(2.0 / (64 * 49)));
  EXPECT_NEAR(w.mean().item<double>(), 0.0, 2e-3);
  const auto w3 = params["layer3.1.conv1.weight"];  // fan_out = 256 * 9
  EXPECT_NEAR(w3.std().item<double>(), std::sqrt(2.0 / (256 * 9)), 0.05 * std::sqrt(2.0 / (256 * 9)));
  EXPECT_TRUE(torch::equal(params["bn1.weight"], torch::ones({64})));
  EXPECT_TRUE(torch::equal(params["layer3.1.bn2.bias"], torch::zeros({256})));
}

TEST(ResNetEncoder, NormalizesItsInput) {
  const auto x = torch::tensor({0.45f, 0.675f, 0.0f, 1.0f});
  const auto y = ResNetEncoderImpl::normalize_input(x);
  EXPECT_NEAR(y[0].item<float>(), 0.0f, 1e-6);
  EXPECT_NEAR(y[1].item<float>(), 1.0f, 1e-5);
  EXPECT_NEAR(y[2].item<float>(), -2.0f, 1e-5);
  EXPECT_NEAR(y[3].item<float>(), 0.55f / 0.225f, 1e-5);
}

// ---------------------------------------------------------------------------------------------
// DepthNet

TEST(DepthNet, OutputShapesPerScaleAndGradients) {
  torch::manual_seed(0);
  DepthNet net;
  const auto out = net->forward(torch::rand({2, 3, 64, 192}));
  ASSERT_EQ(out.disp.size(), 4u);
  ASSERT_EQ(out.log_var.size(), 4u);
  for (int s = 0; s < 4; ++s) {
    const std::vector<int64_t> expected = {2, 1, 64 >> s, 192 >> s};
    EXPECT_EQ(dims(out.disp[s]), expected) << "scale " << s;
    EXPECT_EQ(dims(out.log_var[s]), expected) << "scale " << s;
    EXPECT_GT(out.disp[s].min().item<float>(), 0.0f);
    EXPECT_LT(out.disp[s].max().item<float>(), 1.0f);
    EXPECT_TRUE(torch::isfinite(out.log_var[s]).all().item<bool>());
  }
  // Both heads reach the encoder.
  (out.disp[0].mean() + out.log_var[3].mean()).backward();
  const auto params = net->named_parameters();
  for (const char* name : {"encoder.conv1.weight", "decoder.dispconv_0.weight", "decoder.uncertconv_3.weight"}) {
    ASSERT_TRUE(params.contains(name)) << name;
    const auto grad = params[name].grad();
    ASSERT_TRUE(grad.defined()) << name;
    EXPECT_GT(grad.abs().sum().item<double>(), 0.0) << name;
  }
}

TEST(DepthNet, OptionalUncertaintyAndFewerScales) {
  torch::manual_seed(0);
  DepthNetOptions options;
  options.uncertainty = false;
  options.num_scales = 2;
  DepthNet net(options);
  torch::NoGradGuard no_grad;
  const auto out = net->forward(torch::rand({2, 3, 64, 192}));
  ASSERT_EQ(out.disp.size(), 2u);
  EXPECT_TRUE(out.log_var.empty());
  EXPECT_EQ(dims(out.disp[1]), (std::vector<int64_t>{2, 1, 32, 96}));
  const auto params = net->named_parameters();
  EXPECT_TRUE(params.contains("decoder.dispconv_1.weight"));
  EXPECT_FALSE(params.contains("decoder.dispconv_2.weight"));  // no unused heads
  EXPECT_FALSE(params.contains("decoder.uncertconv_0.weight"));
  EXPECT_ANY_THROW(net->forward(torch::rand({2, 3, 60, 192})));  // not a multiple of 32
}

TEST(DepthNet, ForwardDisparitySkipsOnlyTheUncertaintyHeads) {
  torch::manual_seed(4);
  DepthNet net{DepthNetOptions{}};
  net->eval();
  auto image = torch::rand({1, 3, 64, 96});
  torch::NoGradGuard no_grad;
  const auto full = net->forward(image);
  const auto disp_only = net->forward_disparity(image);
  ASSERT_EQ(full.log_var.size(), full.disp.size());
  EXPECT_TRUE(disp_only.log_var.empty());
  ASSERT_EQ(disp_only.disp.size(), full.disp.size());
  for (size_t s = 0; s < full.disp.size(); ++s) EXPECT_TRUE(torch::equal(disp_only.disp[s], full.disp[s])) << s;
}

TEST(DepthNet, InitDepthSetsTheInitialDepth) {
  DepthNetOptions options;
  options.init_depth = 10.0;
  torch::manual_seed(3);
  DepthNet net(options);
  torch::manual_seed(4);
  DepthNet plain;
  torch::NoGradGuard no_grad;
  const auto image = torch::rand({2, 3, 64, 192});
  const auto out = net->forward(image);
  for (int s = 0; s < 4; ++s) {
    const double mean_depth =
        disp_to_depth(out.disp[s], options.min_depth, options.max_depth).mean().item<double>();
    EXPECT_NEAR(mean_depth, 10.0, 1.0) << "scale " << s;
    // log-variance of the inverse depth: a standard deviation of about 10 % of 1/10 m.
    EXPECT_NEAR(out.log_var[s].mean().item<double>(), 2.0 * std::log(0.01), 1.0) << "scale " << s;
  }
  // Without init_depth the net starts near 2 * min_depth (Monodepth2's sigmoid 0.5).
  const double plain_depth =
      disp_to_depth(plain->forward(image).disp[0], 0.1, 100.0).mean().item<double>();
  EXPECT_LT(plain_depth, 1.0);
}

TEST(DepthNet, DispToDepth) {
  const auto disp = torch::tensor({0.0f, 1.0f, 0.5f});
  const auto depth = disp_to_depth(disp, 0.1, 100.0);
  EXPECT_NEAR(depth[0].item<float>(), 100.0f, 1e-3);
  EXPECT_NEAR(depth[1].item<float>(), 0.1f, 1e-6);
  const auto inv = disp_to_inv_depth(disp, 0.1, 100.0);
  EXPECT_NEAR(inv[0].item<float>(), 0.01f, 1e-6);
  EXPECT_NEAR(inv[1].item<float>(), 10.0f, 1e-5);
  EXPECT_NEAR(inv[2].item<float>(), 0.01f + 9.99f * 0.5f, 1e-5);
  EXPECT_NEAR(depth[2].item<float>(), 1.0f / (0.01f + 9.99f * 0.5f), 1e-6);
}

// ---------------------------------------------------------------------------------------------
// PoseNet

TEST(PoseNet, OutputsRigidTransforms) {
  torch::manual_seed(0);
  PoseNet net;
  EXPECT_EQ(dims(net->named_parameters()["encoder.conv1.weight"]), (std::vector<int64_t>{64, 6, 7, 7}));
  torch::NoGradGuard no_grad;
  const auto target = torch::rand({2, 3, 64, 128});
  const auto source = torch::rand({2, 3, 64, 128});
  for (int frame_id : {-1, 1}) {
    const auto T = net->forward(target, source, frame_id);
    ASSERT_EQ(dims(T), (std::vector<int64_t>{2, 4, 4}));
    const auto bottom = torch::tensor({0.0f, 0.0f, 0.0f, 1.0f}).expand({2, 4});
    EXPECT_TRUE(torch::equal(T.select(1, 3), bottom)) << "frame " << frame_id;
    const auto R = T.slice(1, 0, 3).slice(2, 0, 3);
    EXPECT_TRUE(torch::allclose(torch::matmul(R, R.transpose(1, 2)), torch::eye(3).expand({2, 3, 3}),
                                1e-5, 1e-5));
    EXPECT_TRUE(torch::allclose(torch::det(R), torch::ones({2}), 1e-5, 1e-5));
    // Near the identity at initialisation (outputs times 0.01).
    EXPECT_LT((T - torch::eye(4)).abs().max().item<float>(), 0.5f);
  }
}

TEST(PoseNet, FrameIdConvention) {
  torch::manual_seed(0);
  PoseNet net;
  torch::NoGradGuard no_grad;
  const auto target = torch::rand({2, 3, 64, 128});
  const auto source = torch::rand({2, 3, 64, 128});
  const auto source_first = net->forward_parameters(source, target);
  const auto target_first = net->forward_parameters(target, source);
  EXPECT_EQ(dims(source_first.axis_angle), (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(dims(source_first.translation), (std::vector<int64_t>{2, 3}));
  // The order of the frames matters, so the checks below tell the conventions apart.
  EXPECT_FALSE(torch::allclose(source_first.axis_angle, target_first.axis_angle));

  // Past frame: cat(source, target), inverted.
  const auto past = net->forward(target, source, -1);
  const auto expected_past = geometry::inverse_pose(
      geometry::pose_from_axis_angle(source_first.axis_angle, source_first.translation));
  EXPECT_TRUE(torch::allclose(past, expected_past, 1e-5, 1e-6));
  // Future frame: cat(target, source), not inverted.
  const auto future = net->forward(target, source, 1);
  const auto expected_future =
      geometry::pose_from_axis_angle(target_first.axis_angle, target_first.translation);
  EXPECT_TRUE(torch::allclose(future, expected_future, 1e-5, 1e-6));
  EXPECT_ANY_THROW(net->forward(target, source, 0));
}

// ---------------------------------------------------------------------------------------------
// Weights files

TEST(ResNetWeights, SaveLoadRoundTrip) {
  const std::string path = fd::testing::temp_dir() + "/resnet18.pt";
  auto a = trained_encoder(1);
  save_resnet_weights(a, path);
  torch::manual_seed(2);
  ResNetEncoder b;
  a->eval();
  b->eval();
  torch::NoGradGuard no_grad;
  const auto x = torch::rand({1, 3, 64, 64});
  EXPECT_FALSE(torch::allclose(a->forward(x).back(), b->forward(x).back()));

  const int64_t copied = load_resnet_weights(b, path);
  EXPECT_EQ(copied, static_cast<int64_t>(a->named_parameters().size() + a->named_buffers().size()));
  const auto fa = a->forward(x);
  const auto fb = b->forward(x);
  for (size_t i = 0; i < fa.size(); ++i) {
    EXPECT_TRUE(torch::allclose(fa[i], fb[i], 1e-6, 1e-7)) << "feature " << i;
  }
  const auto ba = a->named_buffers();
  const auto bb = b->named_buffers();
  EXPECT_TRUE(torch::equal(ba["layer3.0.bn1.running_mean"], bb["layer3.0.bn1.running_mean"]));
  EXPECT_EQ(bb["bn1.num_batches_tracked"].item<int64_t>(), 1);
  // The file is a plain dict of tensors for torch::pickle_load (and Python's torch.load).
  const auto value = torch::pickle_load(read_bytes(path));
  ASSERT_TRUE(value.isGenericDict());
  EXPECT_EQ(value.toGenericDict().size(), 120u);
}

// The ImageNet files users download are Python's torch.save(torchvision.models.resnet18()
// .state_dict(), f) (an OrderedDict in a zip, with the classifier fc.*). Debian's python3-torch
// and python3-torchvision write such a file and every tensor of it as .npy (numbers drawn in
// Python, so nothing here made them); the encoder loads the file and then holds exactly those
// tensors, every one, and the six-channel PoseNet encoder the halved pair of conv1.
TEST(ResNetWeights, ReadsTheFileTorchvisionWrites) {
  const auto dir = fd::testing::temp_dir();
  const std::string script =
      "import sys, torch, torchvision\n"
      "torch.manual_seed(5)\n"
      "m = torchvision.models.resnet18()\n"
      "for n, b in m.named_buffers():\n"
      "    if b.is_floating_point(): b.uniform_(0.5, 1.5)\n"
      "    else: b.fill_(7)\n"
      "torch.save(m.state_dict(), sys.argv[1] + '/resnet18-f37072fd.pth')\n"
      "import numpy\n"
      "for k, v in m.state_dict().items():\n"
      "    numpy.save(sys.argv[1] + '/' + k + '.npy', v.numpy())\n"
      "print(len(m.state_dict()))\n";
  fd::testing::write_text(dir + "/write.py", script);
  const std::string command = "/usr/bin/python3 " + dir + "/write.py " + dir + " > " + dir + "/count.txt";
  ASSERT_EQ(std::system(command.c_str()), 0)
      << "needs Debian's python3-torch and python3-torchvision (scripts/setup.sh installs them)";
  torch::manual_seed(9);
  ResNetEncoder encoder;
  const int64_t copied = load_resnet_weights(encoder, dir + "/resnet18-f37072fd.pth");
  // 122 entries in the file: 120 of the encoder and the classifier's weight and bias.
  EXPECT_EQ(std::stoi(io::read_lines(dir + "/count.txt").at(0)), 122);
  EXPECT_EQ(copied, 120);
  int compared = 0;
  const auto compare = [&](const std::string& name, const torch::Tensor& value) {
    const auto expected = io::read_npy(dir + "/" + name + ".npy");
    EXPECT_TRUE(torch::equal(value.to(expected.scalar_type()), expected)) << name;
    ++compared;
  };
  for (const auto& p : encoder->named_parameters()) compare(p.key(), p.value());
  for (const auto& b : encoder->named_buffers()) compare(b.key(), b.value());
  EXPECT_EQ(compared, 120);
  ResNetEncoder pose(resnet_options(18, 2));
  EXPECT_EQ(load_resnet_weights(pose, dir + "/resnet18-f37072fd.pth"), 120);
  const auto w = io::read_npy(dir + "/conv1.weight.npy");
  EXPECT_TRUE(torch::allclose(pose->named_parameters()["conv1.weight"], torch::cat({w, w}, 1) / 2.0));
}

TEST(ResNetWeights, ThreeChannelWeightsIntoSixChannelEncoder) {
  const std::string path = fd::testing::temp_dir() + "/resnet18.pt";
  auto a = trained_encoder(1);
  save_resnet_weights(a, path);
  torch::manual_seed(3);
  ResNetEncoder c(resnet_options(18, 2));
  EXPECT_EQ(load_resnet_weights(c, path), 120);
  const auto pa = a->named_parameters();
  const auto pc = c->named_parameters();
  const auto w = pa["conv1.weight"];
  EXPECT_TRUE(torch::allclose(pc["conv1.weight"], torch::cat({w, w}, 1) / 2.0));
  EXPECT_TRUE(torch::equal(pc["layer1.0.conv1.weight"], pa["layer1.0.conv1.weight"]));
  EXPECT_TRUE(torch::equal(pc["layer4.1.bn2.bias"], pa["layer4.1.bn2.bias"]));
}

TEST(ResNetWeights, ArchitectureMismatchNamesTheParameter) {
  const auto dir = fd::testing::temp_dir();
  const std::string path50 = dir + "/resnet50.pt";
  const std::string path18 = dir + "/resnet18.pt";
  torch::manual_seed(0);
  ResNetEncoder r50(resnet_options(50));
  save_resnet_weights(r50, path50);
  ResNetEncoder r18;
  save_resnet_weights(r18, path18);

  EXPECT_THROW(load_resnet_weights(r18, path50), core::FileError);
  auto msg = error_of([&] { load_resnet_weights(r18, path50); });
  EXPECT_TRUE(contains(msg, path50)) << msg;
  EXPECT_TRUE(contains(msg, "'layer1.0.conv1.weight'")) << msg;
  EXPECT_TRUE(contains(msg, "shape")) << msg;

  msg = error_of([&] { load_resnet_weights(r50, path18); });
  EXPECT_TRUE(contains(msg, path18)) << msg;
  EXPECT_TRUE(contains(msg, "'layer1.0.conv1.weight'")) << msg;
}

TEST(ResNetWeights, BadFilesNameThePath) {
  const auto dir = fd::testing::temp_dir();
  ResNetEncoder encoder;

  const std::string garbage = dir + "/garbage.pt";
  fd::testing::write_text(garbage, "this is not a checkpoint");
  EXPECT_THROW(load_resnet_weights(encoder, garbage), core::FileError);
  auto msg = error_of([&] { load_resnet_weights(encoder, garbage); });
  EXPECT_TRUE(contains(msg, garbage)) << msg;

  const std::string missing = dir + "/missing.pt";
  msg = error_of([&] { load_resnet_weights(encoder, missing); });
  EXPECT_TRUE(contains(msg, missing)) << msg;

  const std::string not_a_dict = dir + "/int.pt";
  const auto int_bytes = torch::pickle_save(c10::IValue(int64_t{3}));
  fd::testing::write_text(not_a_dict, std::string(int_bytes.begin(), int_bytes.end()));
  EXPECT_THROW(load_resnet_weights(encoder, not_a_dict), core::FileError);
  msg = error_of([&] { load_resnet_weights(encoder, not_a_dict); });
  EXPECT_TRUE(contains(msg, not_a_dict)) << msg;
  EXPECT_TRUE(contains(msg, "dict")) << msg;

  const std::string only_fc = dir + "/fc.pt";
  c10::Dict<std::string, torch::Tensor> dict;
  dict.insert("fc.weight", torch::zeros({1000, 512}));
  const auto fc_bytes = torch::pickle_save(c10::IValue(dict));
  fd::testing::write_text(only_fc, std::string(fc_bytes.begin(), fc_bytes.end()));
  msg = error_of([&] { load_resnet_weights(encoder, only_fc); });
  EXPECT_TRUE(contains(msg, only_fc)) << msg;
  EXPECT_TRUE(contains(msg, "'conv1.weight'")) << msg;
  EXPECT_TRUE(contains(msg, "missing")) << msg;
}

TEST(ResNetWeights, ReadsPythonOrderedDictStateDicts) {
  const std::string path = fd::testing::temp_dir() + "/python_resnet18.pth";
  auto a = trained_encoder(5);
  std::vector<PythonTensor> tensors;
  for (const auto& item : a->named_parameters()) tensors.push_back(python_tensor(item.key(), item.value()));
  for (const auto& item : a->named_buffers()) {
    // Old torchvision files have no num_batches_tracked; keep one (an int64 scalar).
    const bool batches = item.key().find("num_batches_tracked") != std::string::npos;
    if (!batches || item.key() == "bn1.num_batches_tracked") {
      tensors.push_back(python_tensor(item.key(), item.value()));
    }
  }
  torch::manual_seed(7);
  const auto fc_weight = torch::randn({10, 512});
  tensors.push_back(python_tensor("fc.weight", fc_weight));
  // fc.bias as a view at offset 3 into a larger storage.
  const auto fc_storage = torch::arange(13, torch::kFloat);
  tensors.push_back({"fc.bias", fc_storage, 3, {10}, {1}});
  write_python_state_dict(path, tensors);

  // LibTorch 1.13's own reader cannot read it (collections.OrderedDict)...
  EXPECT_ANY_THROW(torch::pickle_load(read_bytes(path)));
  // ... read_state_dict can.
  const auto state = io::read_state_dict(path);
  EXPECT_EQ(state.size(), tensors.size());
  ASSERT_TRUE(state.count("fc.weight") && state.count("fc.bias") && state.count("bn1.num_batches_tracked"));
  EXPECT_TRUE(torch::equal(state.at("fc.weight"), fc_weight));
  EXPECT_TRUE(torch::equal(state.at("fc.bias"), torch::arange(3, 13, torch::kFloat)));
  EXPECT_EQ(state.at("bn1.num_batches_tracked").dim(), 0);
  EXPECT_EQ(state.at("bn1.num_batches_tracked").scalar_type(), torch::kLong);

  torch::manual_seed(6);
  ResNetEncoder b;
  EXPECT_EQ(load_resnet_weights(b, path), 60 + 40 + 1);  // fc ignored, 19 num_batches_tracked absent
  a->eval();
  b->eval();
  torch::NoGradGuard no_grad;
  const auto x = torch::rand({1, 3, 64, 64});
  const auto fa = a->forward(x);
  const auto fb = b->forward(x);
  for (size_t i = 0; i < fa.size(); ++i) {
    EXPECT_TRUE(torch::allclose(fa[i], fb[i], 1e-6, 1e-7)) << "feature " << i;
  }
}

TEST(ResNetWeights, NetworksLoadTheirWeightsOption) {
  const auto dir = fd::testing::temp_dir();
  const std::string path = dir + "/resnet18.pt";
  auto a = trained_encoder(1);
  save_resnet_weights(a, path);
  const auto w = a->named_parameters()["conv1.weight"];

  DepthNetOptions depth_options;
  depth_options.weights = path;
  DepthNet depth(depth_options);
  EXPECT_TRUE(torch::equal(depth->named_parameters()["encoder.conv1.weight"], w));

  PoseNetOptions pose_options;
  pose_options.weights = path;
  PoseNet pose(pose_options);
  EXPECT_TRUE(torch::allclose(pose->named_parameters()["encoder.conv1.weight"], torch::cat({w, w}, 1) / 2.0));

  depth_options.weights = dir + "/missing.pt";
  EXPECT_THROW({ DepthNet missing(depth_options); }, core::FileError);
}

// ---------------------------------------------------------------------------------------------
// Options

TEST(NetsOptions, DefaultsPassAndBadValuesNameTheKey) {
  EXPECT_NO_THROW(DepthNetOptions().Check());
  EXPECT_NO_THROW(PoseNetOptions().Check());
  EXPECT_NO_THROW(ResNetOptions().Check());
  EXPECT_NO_THROW(PoseOptions().Check());

  auto depth_error = [](auto change) {
    DepthNetOptions options;
    change(options);
    EXPECT_THROW(options.Check(), std::invalid_argument);
    return error_of([&] { options.Check(); });
  };
  auto msg = depth_error([](DepthNetOptions& o) { o.num_layers = 20; });
  EXPECT_TRUE(contains(msg, "model.depth.num_layers") && contains(msg, "20")) << msg;
  msg = depth_error([](DepthNetOptions& o) { o.min_depth = 10.0; o.max_depth = 10.0; });
  EXPECT_TRUE(contains(msg, "model.depth.max_depth")) << msg;
  msg = depth_error([](DepthNetOptions& o) { o.min_depth = 20.0; o.max_depth = 10.0; });
  EXPECT_TRUE(contains(msg, "model.depth.max_depth")) << msg;
  msg = depth_error([](DepthNetOptions& o) { o.min_depth = 0.0; });
  EXPECT_TRUE(contains(msg, "model.depth.min_depth")) << msg;
  msg = depth_error([](DepthNetOptions& o) { o.num_scales = 0; });
  EXPECT_TRUE(contains(msg, "model.depth.num_scales")) << msg;
  msg = depth_error([](DepthNetOptions& o) { o.num_scales = 5; });
  EXPECT_TRUE(contains(msg, "model.depth.num_scales") && contains(msg, "5")) << msg;
  msg = depth_error([](DepthNetOptions& o) { o.init_depth = 200.0; });
  EXPECT_TRUE(contains(msg, "model.depth.init_depth")) << msg;
  msg = depth_error([](DepthNetOptions& o) { o.init_depth = -1.0; });
  EXPECT_TRUE(contains(msg, "model.depth.init_depth")) << msg;

  PoseNetOptions pose;
  pose.num_layers = 101;
  msg = error_of([&] { pose.Check(); });
  EXPECT_TRUE(contains(msg, "model.pose.num_layers") && contains(msg, "101")) << msg;

  ResNetOptions resnet;
  resnet.num_input_images = 0;
  EXPECT_THROW(resnet.Check(), std::invalid_argument);

  // The modules check their options before building anything.
  DepthNetOptions bad_depth;
  bad_depth.num_layers = 20;
  EXPECT_THROW({ DepthNet net(bad_depth); }, std::invalid_argument);
  EXPECT_THROW({ PoseNet net(pose); }, std::invalid_argument);
  EXPECT_THROW({ ResNetEncoder net(resnet); }, std::invalid_argument);
}

}  // namespace
}  // namespace fd::nets
