#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <string>
#include <vector>

#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/layers.h"
#include "fusiondepth/nets/pose_net.h"

namespace fd::nets {
namespace {

std::string node_name(const torch::Tensor& y) { return y.grad_fn() ? y.grad_fn()->name() : std::string(); }

// Values and gradients of f(x) and g(x) for the same upstream gradient, which are compared bitwise.
struct Pass {
  torch::Tensor y, grad;
  std::string node;
};
template <typename F>
Pass run(const torch::Tensor& x0, const torch::Tensor& upstream, const F& f) {
  auto x = x0.clone().requires_grad_(true);
  auto y = f(x);
  Pass p{y.detach(), torch::Tensor(), node_name(y)};
  y.backward(upstream);
  p.grad = x.grad();
  return p;
}

TEST(MaxPool, EqualsLibTorchsInValueAndGradientBitwiseTiesIncluded) {
  torch::manual_seed(3);
  for (const auto dtype : {torch::kFloat32, torch::kFloat64}) {
    // Odd and even sizes; ReLU zeros give windows of ties, where the first maximum must win.
    for (const std::vector<int64_t> shape : {std::vector<int64_t>{2, 5, 13, 21}, {3, 64, 24, 40}, {1, 3, 2, 2}}) {
      const auto x = torch::randn(shape, torch::dtype(dtype)).relu();
      const auto y_ref = torch::max_pool2d(x, 3, 2, 1);
      const auto upstream = torch::randn(y_ref.sizes(), torch::dtype(dtype));
      const auto ours = run(x, upstream, [](const torch::Tensor& t) { return max_pool2d(t, 3, 2, 1); });
      const auto ref = run(x, upstream, [](const torch::Tensor& t) { return torch::max_pool2d(t, 3, 2, 1); });
      EXPECT_NE(ours.node.find("MaxPoolFunction"), std::string::npos) << ours.node;
      EXPECT_TRUE(ours.y.is_contiguous());
      EXPECT_TRUE(torch::equal(ours.y, ref.y)) << shape;
      EXPECT_TRUE(torch::equal(ours.grad, ref.grad)) << shape;
      // Without gradient the channels-last forward alone.
      torch::NoGradGuard no_grad;
      EXPECT_TRUE(torch::equal(max_pool2d(x, 3, 2, 1), y_ref));
    }
  }
  // Another window, stride and padding.
  const auto x = torch::randn({2, 4, 9, 11});
  const auto upstream = torch::randn_like(torch::max_pool2d(x, 2, 2, 0));
  const auto ours = run(x, upstream, [](const torch::Tensor& t) { return max_pool2d(t, 2, 2, 0); });
  const auto ref = run(x, upstream, [](const torch::Tensor& t) { return torch::max_pool2d(t, 2, 2, 0); });
  EXPECT_TRUE(torch::equal(ours.y, ref.y));
  EXPECT_TRUE(torch::equal(ours.grad, ref.grad));
}

TEST(MaxPool, NonContiguousInputTakesLibTorchsPath) {
  const auto x = torch::randn({2, 3, 10, 12});
  const auto upstream = torch::randn_like(torch::max_pool2d(x.transpose(2, 3), 3, 2, 1));
  const auto ours = run(x, upstream, [](const torch::Tensor& t) { return max_pool2d(t.transpose(2, 3), 3, 2, 1); });
  const auto ref =
      run(x, upstream, [](const torch::Tensor& t) { return torch::max_pool2d(t.transpose(2, 3), 3, 2, 1); });
  EXPECT_EQ(ours.node.find("MaxPoolFunction"), std::string::npos) << ours.node;
  EXPECT_TRUE(torch::equal(ours.y, ref.y));
  EXPECT_TRUE(torch::equal(ours.grad, ref.grad));
}

TEST(ReflectionPad, EqualsLibTorchsInValueAndGradientBitwise) {
  torch::manual_seed(5);
  for (const auto dtype : {torch::kFloat32, torch::kFloat64}) {
    for (const int64_t pad : {0, 1, 2}) {
      // Sizes down to pad + 1, where the reflected rows and columns overlap the most.
      for (const std::vector<int64_t> shape :
           {std::vector<int64_t>{2, 3, 7, 11}, {1, 17, 3, 5}, {4, 256, 3, 10}, {1, 1, pad + 1, pad + 1}}) {
        const auto x = torch::randn(shape).to(dtype);
        const auto y_ref = torch::reflection_pad2d(x, {pad, pad, pad, pad});
        const auto upstream = torch::randn(y_ref.sizes()).to(dtype);
        const auto ours = run(x, upstream, [pad](const torch::Tensor& t) { return reflection_pad2d(t, pad); });
        const auto ref = run(x, upstream, [pad](const torch::Tensor& t) {
          return torch::reflection_pad2d(t, {pad, pad, pad, pad});
        });
        EXPECT_NE(ours.node.find("ReflectionPadFunction"), std::string::npos) << ours.node;
        EXPECT_TRUE(torch::equal(ours.y, ref.y)) << shape << " pad " << pad << " " << dtype;
        EXPECT_TRUE(torch::equal(ours.grad, ref.grad)) << shape << " pad " << pad << " " << dtype;
        torch::NoGradGuard no_grad;
        EXPECT_TRUE(torch::equal(reflection_pad2d(x, pad), y_ref));
      }
    }
  }
}

// LibTorch 1.13 has no bfloat16 reflection padding (autocast runs it in float32); the kernel pads
// bfloat16 as well. Small integers keep the gradient's sums exact in bfloat16.
TEST(ReflectionPad, BFloat16EqualsFloat32) {
  const auto x = torch::randint(-8, 8, {2, 3, 5, 7}, torch::kFloat32);
  const auto upstream = torch::randint(-8, 8, {2, 3, 7, 9}, torch::kFloat32);
  const auto ours = run(x.to(torch::kBFloat16), upstream.to(torch::kBFloat16),
                        [](const torch::Tensor& t) { return reflection_pad2d(t, 1); });
  const auto ref = run(x, upstream, [](const torch::Tensor& t) { return torch::reflection_pad2d(t, {1, 1, 1, 1}); });
  EXPECT_EQ(ours.y.scalar_type(), torch::kBFloat16);
  EXPECT_TRUE(torch::equal(ours.y.to(torch::kFloat32), ref.y));
  EXPECT_TRUE(torch::equal(ours.grad.to(torch::kFloat32), ref.grad));
  // Gradients that bfloat16 sums would round twice: summed in float32 and rounded once.
  const auto fine = torch::randn({1, 1, 4, 4});
  const auto up = torch::randn({1, 1, 6, 6});
  const auto b16 = run(fine.to(torch::kBFloat16), up.to(torch::kBFloat16),
                       [](const torch::Tensor& t) { return reflection_pad2d(t, 1); });
  const auto f32 = run(fine, up.to(torch::kBFloat16).to(torch::kFloat32),
                       [](const torch::Tensor& t) { return torch::reflection_pad2d(t, {1, 1, 1, 1}); });
  EXPECT_TRUE(torch::equal(b16.grad, f32.grad.to(torch::kBFloat16)));
}

TEST(ReflectionPad, RejectsBadPaddingAndDoubleBackward) {
  const auto x = torch::randn({1, 2, 3, 4});
  EXPECT_THROW(reflection_pad2d(x, 3), c10::Error);  // pad must be below H = 3
  EXPECT_THROW(reflection_pad2d(x, -1), c10::Error);
  EXPECT_THROW(reflection_pad2d(torch::randn({2, 3, 4}), 1), c10::Error);
  // A non-contiguous input is padded by LibTorch's operator, with the same result.
  const auto t = torch::randn({1, 2, 5, 4}).transpose(2, 3);
  EXPECT_TRUE(torch::equal(reflection_pad2d(t, 1), torch::reflection_pad2d(t, {1, 1, 1, 1})));
  // The kernel's backward is not differentiable: create_graph says so instead of a wrong result.
  auto v = x.clone().requires_grad_(true);
  auto y = reflection_pad2d(v, 1).pow(2).sum();
  try {
    torch::autograd::grad({y}, {v}, {}, /*retain_graph=*/true, /*create_graph=*/true);
    ADD_FAILURE() << "double backward through the CPU kernel did not throw";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("not differentiable"), std::string::npos) << e.what();
  }
}

TEST(HeadConv, EqualsTheConvolutionInValueAndEveryGradient) {
  torch::manual_seed(7);
  for (const auto dtype : {torch::kFloat64, torch::kFloat32}) {
    const double tol = dtype == torch::kFloat64 ? 1e-12 : 2e-5;
    // Widths below, at and past the 16-lane blocks; one channel to the decoder's 128.
    for (const std::vector<int64_t> shape : {std::vector<int64_t>{2, 16, 9, 35}, {1, 1, 3, 3}, {3, 33, 5, 18},
                                             {1, 128, 14, 42}}) {
      for (const bool with_bias : {true, false}) {
        const auto opts = torch::dtype(dtype);
        auto x = torch::randn(shape, opts).requires_grad_(true);
        auto w = (0.3 * torch::randn({1, shape[1], 3, 3}, opts)).requires_grad_(true);
        auto b = with_bias ? torch::randn({1}, opts).requires_grad_(true) : torch::Tensor();
        const auto y = conv3x3_one_output(x, w, b);
        EXPECT_NE(node_name(y).find("HeadConvFunction"), std::string::npos) << node_name(y);
        const auto y_ref = torch::conv2d(x, w, b);
        ASSERT_EQ(y.sizes(), y_ref.sizes());
        const auto g = torch::randn(y.sizes(), opts);
        std::vector<torch::Tensor> inputs = {x, w};
        if (with_bias) inputs.push_back(b);
        const auto ours = torch::autograd::grad({y}, inputs, {g});
        const auto ref = torch::autograd::grad({y_ref}, inputs, {g});
        const auto scale = [](const torch::Tensor& t) { return std::max(1.0, t.abs().max().item<double>()); };
        EXPECT_LE((y - y_ref).abs().max().item<double>(), tol * scale(y_ref)) << shape;
        for (size_t k = 0; k < ours.size(); ++k) {
          EXPECT_LE((ours[k] - ref[k]).abs().max().item<double>(), tol * scale(ref[k])) << shape << " input " << k;
        }
        torch::NoGradGuard no_grad;
        EXPECT_LE((conv3x3_one_output(x, w, b) - y_ref).abs().max().item<double>(), tol * scale(y_ref));
      }
    }
  }
}

TEST(HeadConv, OneGradientAloneBadShapesAndDoubleBackward) {
  auto x = torch::randn({1, 4, 6, 7}).requires_grad_(true);
  auto w = torch::randn({1, 4, 3, 3}).requires_grad_(true);
  // The weight's gradient alone (the input's is not asked for), without bias.
  const auto gw = torch::autograd::grad({conv3x3_one_output(x, w, torch::Tensor()).sum()}, {w})[0];
  EXPECT_TRUE(torch::allclose(gw, torch::autograd::grad({torch::conv2d(x, w).sum()}, {w})[0], 1e-5, 1e-5));
  // The input's alone.
  const auto gx = torch::autograd::grad({conv3x3_one_output(x, w, torch::Tensor()).sum()}, {x})[0];
  EXPECT_TRUE(torch::allclose(gx, torch::autograd::grad({torch::conv2d(x, w).sum()}, {x})[0], 1e-5, 1e-5));
  EXPECT_THROW(conv3x3_one_output(x, w, torch::zeros({1, 1})), c10::Error);  // a [1] bias, as conv2d's
  try {
    torch::autograd::grad({conv3x3_one_output(x, w, torch::Tensor()).pow(2).sum()}, {x}, {}, true, true);
    ADD_FAILURE() << "double backward through the head kernel did not throw";
  } catch (const c10::Error& e) {
    EXPECT_NE(std::string(e.what()).find("not differentiable"), std::string::npos) << e.what();
  }
  EXPECT_THROW(conv3x3_one_output(x, torch::randn({2, 4, 3, 3}), torch::Tensor()), c10::Error);
  EXPECT_THROW(conv3x3_one_output(x, torch::randn({1, 3, 3, 3}), torch::Tensor()), c10::Error);
  EXPECT_THROW(conv3x3_one_output(torch::randn({1, 4, 2, 7}), torch::randn({1, 4, 3, 3}), torch::Tensor()), c10::Error);
  // Off the kernel (switched off here) the convolution itself.
  detail::set_cpu_layer_kernels_enabled(false);
  const auto z = conv3x3_one_output(x, w, torch::Tensor());
  detail::set_cpu_layer_kernels_enabled(true);
  EXPECT_EQ(node_name(z).find("HeadConvFunction"), std::string::npos) << node_name(z);
  EXPECT_TRUE(torch::equal(z, torch::conv2d(x, w)));
}

// The networks with the kernels on and off: the same outputs and parameter gradients (up to the
// heads' order of summation), in training mode.
TEST(CpuLayers, DepthNetAndPoseNetWithAndWithoutTheKernelsAgree) {
  torch::manual_seed(11);
  DepthNet depth{DepthNetOptions{}};
  PoseNet pose{PoseNetOptions{}};
  const auto a = torch::rand({2, 3, 64, 96}), b = torch::rand({2, 3, 64, 96});
  std::vector<torch::Tensor> params = depth->parameters();
  for (auto& p : pose->parameters()) params.push_back(p);
  const auto run_nets = [&](bool kernels) {
    detail::set_cpu_layer_kernels_enabled(kernels);
    torch::manual_seed(12);
    const auto out = depth->forward(a);
    auto loss = pose->forward(a, b, 1).pow(2).sum();
    for (size_t s = 0; s < out.disp.size(); ++s) {
      loss = loss + (out.disp[s] * torch::rand_like(out.disp[s])).sum() + (out.log_var[s] * 1e-3).sum();
    }
    detail::set_cpu_layer_kernels_enabled(true);
    auto grads = torch::autograd::grad({loss}, params);
    grads.push_back(out.disp[0].detach());
    return grads;
  };
  const auto on = run_nets(true), off = run_nets(false);
  ASSERT_EQ(on.size(), off.size());
  for (size_t k = 0; k < on.size(); ++k) {
    const double scale = std::max(1e-6, off[k].abs().max().item<double>());
    EXPECT_LE((on[k] - off[k]).abs().max().item<double>(), 1e-4 * scale) << "tensor " << k;
  }
}

}  // namespace
}  // namespace fd::nets
