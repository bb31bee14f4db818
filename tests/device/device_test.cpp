// Device-parameterised tests: each runs once per available device (cpu always, cuda:0 where this
// LibTorch has CUDA and a GPU is visible) and compares what the device computes with a CPU
// reference. On the CPU instance the DepthNet reference runs ATen's layers instead of our CPU
// kernels (nets::detail::set_cpu_layer_kernels_enabled(false)) and the fusion reference the double
// tensor version, so those compare two implementations there; the PoseNet differs only in its max
// pooling, and the Cascade MVSNet, L_mono and train_mono parts run the same code on both sides
// (self-comparisons on CPU). The CUDA instance is what checks the CUDA path (`ctest -R OnDevice`
// on a GPU machine). TF32 is off for the comparisons (and restored after each test).
#include <gtest/gtest.h>
#include <ATen/Context.h>
#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <string>
#include <vector>

#include "fusiondepth/fusion/consistency.h"
#include "fusiondepth/fusion/depth_filter.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/losses/photometric.h"
#include "fusiondepth/nets/cas_mvsnet.h"
#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/layers.h"
#include "fusiondepth/nets/pose_net.h"
#include "fusiondepth/train/mono_trainer.h"
#include "test_utils.h"
#include "train/tiny_mono.h"

namespace fd {
namespace {

std::vector<std::string> test_devices() {
  std::vector<std::string> d{"cpu"};
  if (torch::cuda::is_available()) d.push_back("cuda");
  return d;
}

// ||a - b|| / ||b|| (both moved to the CPU, float64).
double relative_error(const torch::Tensor& a, const torch::Tensor& b) {
  const auto x = a.detach().to(torch::kCPU, torch::kFloat64), y = b.detach().to(torch::kCPU, torch::kFloat64);
  return ((x - y).norm() / y.norm().clamp_min(1e-30)).item<double>();
}

// The fraction of elements with |a - b| > tol max|b|.
double fraction_off(const torch::Tensor& a, const torch::Tensor& b, double tol) {
  const auto x = a.detach().to(torch::kCPU, torch::kFloat64), y = b.detach().to(torch::kCPU, torch::kFloat64);
  return ((x - y).abs() > tol * y.abs().max()).to(torch::kFloat64).mean().item<double>();
}

// The CPU reference: ATen's layers (not our CPU kernels) while it lives.
class AtenLayers {
 public:
  AtenLayers() { nets::detail::set_cpu_layer_kernels_enabled(false); }
  ~AtenLayers() { nets::detail::set_cpu_layer_kernels_enabled(true); }
};

class OnDevice : public ::testing::TestWithParam<std::string> {
 protected:
  void SetUp() override {
    device_ = torch::Device(GetParam() == "cuda" ? torch::Device(torch::kCUDA, 0) : torch::Device(torch::kCPU));
    tf32_cudnn_ = at::globalContext().allowTF32CuDNN();
    tf32_cublas_ = at::globalContext().allowTF32CuBLAS();
    at::globalContext().setAllowTF32CuDNN(false);
    at::globalContext().setAllowTF32CuBLAS(false);
  }
  void TearDown() override {  // as the other tests of the process expect
    at::globalContext().setAllowTF32CuDNN(tf32_cudnn_);
    at::globalContext().setAllowTF32CuBLAS(tf32_cublas_);
  }
  torch::Device device_{torch::kCPU};
  bool tf32_cudnn_ = true, tf32_cublas_ = false;
};

// The same weights on the device and on the CPU give the same DepthNet outputs (every scale, both
// heads), the same parameter gradients of a loss on them, and the same PoseNet and Cascade MVSNet
// outputs.
TEST_P(OnDevice, NetworksAndTheirGradientsMatchTheCpu) {
  torch::manual_seed(3);
  nets::DepthNet cpu_net;
  torch::manual_seed(3);
  nets::DepthNet dev_net;  // the same initial weights
  const auto image = torch::rand({2, 3, 64, 192});
  nets::DepthNetOutput ref;
  {
    AtenLayers aten;
    ref = cpu_net->forward(image);
    (ref.disp[0].mean() + 0.1 * ref.log_var[2].mean()).backward();
  }
  {
    const auto a = cpu_net->parameters(), b = dev_net->parameters();
    ASSERT_EQ(a.size(), b.size());
    for (size_t i = 0; i < a.size(); ++i) ASSERT_TRUE(a[i].equal(b[i])) << "parameter " << i;
  }
  dev_net->to(device_);
  dev_net->zero_grad();
  const auto out = dev_net->forward(image.to(device_));
  ASSERT_EQ(out.disp.size(), ref.disp.size());
  for (size_t s = 0; s < ref.disp.size(); ++s) {
    EXPECT_EQ(out.disp[s].device(), device_);
    EXPECT_LT(relative_error(out.disp[s], ref.disp[s]), 1e-5) << "disp, scale " << s;
    EXPECT_LT(relative_error(out.log_var[s], ref.log_var[s]), 1e-4) << "log_var, scale " << s;
  }
  (out.disp[0].mean() + 0.1 * out.log_var[2].mean()).backward();
  const auto cpu_params = cpu_net->named_parameters();
  int compared = 0;
  for (const auto& p : dev_net->named_parameters()) {
    const auto& g_ref = cpu_params[p.key()].grad();
    if (!g_ref.defined() || g_ref.abs().max().item<double>() == 0) continue;
    ASSERT_TRUE(p.value().grad().defined()) << p.key();
    EXPECT_LT(relative_error(p.value().grad(), g_ref), 1e-3) << p.key();
    ++compared;
  }
  EXPECT_GT(compared, 50);

  torch::NoGradGuard no_grad;
  nets::PoseNet pose;
  pose->eval();
  const auto a = torch::rand({2, 3, 64, 192}), b = torch::rand({2, 3, 64, 192});
  // The 6-DoF parameters, not the 4x4 matrices (whose norm is the identity's: a 1e-4 relative
  // error there is ~30 % of these ~1e-3 translations).
  nets::PoseParameters pose_ref;
  {
    AtenLayers aten;
    pose_ref = pose->forward_parameters(b, a);
  }
  pose->to(device_);
  const auto pose_out = pose->forward_parameters(b.to(device_), a.to(device_));
  EXPECT_LT(relative_error(pose_out.axis_angle, pose_ref.axis_angle), 1e-4);
  EXPECT_LT(relative_error(pose_out.translation, pose_ref.translation), 1e-4);

  nets::CascadeMvsOptions mo;
  mo.num_depths = {8, 4, 2};
  mo.depth_min = 2.0;
  mo.depth_max = 80.0;
  nets::CascadeMvsNet mvs(mo);
  mvs->eval();
  const auto K = geometry::make_intrinsics(40.0, 40.0, 31.5, 15.5).unsqueeze(0);
  const auto ref_img = torch::rand({1, 3, 32, 64}), src_img = torch::rand({1, 3, 32, 64});
  const auto src_from_ref = geometry::translation_pose(torch::tensor({{0.3f, 0.0f, 0.05f}}));
  const auto m_ref = mvs->forward(ref_img, {src_img}, K, {src_from_ref});
  mvs->to(device_);
  const auto m_out = mvs->forward(ref_img.to(device_), {src_img.to(device_)}, K.to(device_), {src_from_ref.to(device_)});
  ASSERT_EQ(m_out.stages.size(), m_ref.stages.size());
  for (size_t k = 0; k < m_ref.stages.size(); ++k) {
    EXPECT_LT(relative_error(m_out.stages[k].depth, m_ref.stages[k].depth), 1e-4) << "stage " << k;
    EXPECT_LT(relative_error(m_out.stages[k].probability, m_ref.stages[k].probability), 1e-3) << "stage " << k;
  }
}

// Monodepth2's loss (warps, SSIM + L1, per-pixel minimum, auto-masking, smoothness) and its
// gradient in the disparities.
TEST_P(OnDevice, MonoLossAndItsGradientMatchTheCpu) {
  torch::manual_seed(4);
  const int64_t h = 32, w = 96;
  losses::MonoLossInputs in;
  in.target = torch::rand({2, 3, h, w});
  in.sources = {torch::rand({2, 3, h, w}), torch::rand({2, 3, h, w})};
  const auto small = torch::tensor({{0.01, -0.02, 0.005}, {0.0, 0.01, -0.01}}, torch::kFloat64);
  in.src_from_tgt = {geometry::pose_from_axis_angle(small, torch::tensor({{0.1, 0.0, 0.5}, {0.0, 0.05, -0.4}},
                                                                          torch::kFloat64))
                         .to(torch::kFloat32),
                     geometry::pose_from_axis_angle(-small, torch::tensor({{-0.1, 0.0, -0.5}, {0.05, 0.0, 0.4}},
                                                                           torch::kFloat64))
                         .to(torch::kFloat32)};
  in.K = geometry::make_intrinsics(50.0, 50.0, 47.5, 15.5).unsqueeze(0).expand({2, 4, 4}).contiguous();
  in.inv_K = torch::inverse(in.K);
  std::vector<torch::Tensor> disp_cpu;
  for (int s = 0; s < 4; ++s) disp_cpu.push_back((0.05 + 0.5 * torch::rand({2, 1, h >> s, w >> s})).requires_grad_());
  losses::MonoLossOptions lo;
  in.disp = disp_cpu;
  // The auto-masking's tie noise is drawn from the CPU generator on every device: the same seed
  // before each call gives both the same noise.
  torch::manual_seed(40);
  const auto ref = losses::mono_loss(in, lo);
  ref.total.backward();

  losses::MonoLossInputs dev;
  dev.target = in.target.to(device_);
  for (const auto& s : in.sources) dev.sources.push_back(s.to(device_));
  for (const auto& p : in.src_from_tgt) dev.src_from_tgt.push_back(p.to(device_));
  dev.K = in.K.to(device_);
  dev.inv_K = in.inv_K.to(device_);
  std::vector<torch::Tensor> disp_dev;
  for (const auto& d : disp_cpu) disp_dev.push_back(d.detach().to(device_).requires_grad_());
  dev.disp = disp_dev;
  torch::manual_seed(40);
  const auto out = losses::mono_loss(dev, lo);
  EXPECT_EQ(out.total.device(), device_);
  EXPECT_NEAR(out.total.item<double>(), ref.total.item<double>(), 1e-5 * std::abs(ref.total.item<double>()));
  out.total.backward();
  EXPECT_NEAR(out.automask_fraction, ref.automask_fraction, 1e-3);
  // A pixel whose per-pixel minimum (or auto-mask) falls the other way on the device moves its
  // whole gradient: allow a few such pixels, not a different gradient.
  for (int s = 0; s < 4; ++s) {
    EXPECT_LT(fraction_off(disp_dev[s].grad(), disp_cpu[s].grad(), 1e-3), 2e-2) << "scale " << s;
    EXPECT_LT(relative_error(disp_dev[s].grad(), disp_cpu[s].grad()), 5e-2) << "scale " << s;
  }
}

// The consistency check and the filter update on the device give the CPU kernels' pixels and
// values (on the CPU instance: the kernels against the double tensor version).
TEST_P(OnDevice, ConsistencyCheckAndFilterMatchTheCpuKernels) {
  torch::manual_seed(5);
  const int64_t h = 40, w = 120;
  const auto K = geometry::make_intrinsics(60.0, 60.0, 59.5, 19.5).unsqueeze(0);
  const auto inv_K = torch::inverse(K);
  const auto v = torch::arange(h, torch::kFloat32).view({1, 1, h, 1}).expand({1, 1, h, w});
  auto scene = [&](double forward) {
    auto ground = 1.6 * 60.0 / (v - 19.5).clamp_min(0.3);
    return torch::minimum(ground, torch::full_like(ground, 25.0 - forward));
  };
  const auto d_t = scene(0);
  const std::vector<torch::Tensor> ds{scene(-1) * (1 + 0.002 * torch::randn({1, 1, h, w})),
                                      scene(1) * (1 + 0.002 * torch::randn({1, 1, h, w}))};
  const std::vector<torch::Tensor> T{geometry::translation_pose(torch::tensor({{0.1f, 0.0f, -1.0f}})),
                                     geometry::translation_pose(torch::tensor({{-0.1f, 0.0f, 1.0f}}))};
  fusion::ConsistencyOptions co;
  co.max_relative_depth_error = 0.01;
  const auto kernel = fusion::check_consistency(d_t, ds, K, inv_K, T, co);
  fusion::Observation out;
  if (device_.is_cpu()) {
    std::vector<torch::Tensor> ds64, T64;
    for (size_t i = 0; i < ds.size(); ++i) {
      ds64.push_back(ds[i].to(torch::kFloat64));
      T64.push_back(T[i].to(torch::kFloat64));
    }
    out = fusion::detail::check_consistency_tensor(d_t.to(torch::kFloat64), ds64, K.to(torch::kFloat64),
                                                   inv_K.to(torch::kFloat64), T64, co);
  } else {
    std::vector<torch::Tensor> dsd, Td;
    for (size_t i = 0; i < ds.size(); ++i) {
      dsd.push_back(ds[i].to(device_));
      Td.push_back(T[i].to(device_));
    }
    out = fusion::check_consistency(d_t.to(device_), dsd, K.to(device_), inv_K.to(device_), Td, co);
    EXPECT_EQ(out.inv_depth.scalar_type(), torch::kFloat32);
  }
  const auto valid = kernel.valid;
  EXPECT_GT(valid.sum().item<int64_t>(), h * w / 10);
  EXPECT_TRUE(out.valid.to(torch::kCPU).equal(valid));
  EXPECT_TRUE(out.num_consistent.to(torch::kCPU).equal(kernel.num_consistent));
  const auto x = out.inv_depth.to(torch::kCPU, torch::kFloat32), t2 = out.tau2.to(torch::kCPU, torch::kFloat32);
  EXPECT_LT(((x - kernel.inv_depth).abs() / kernel.inv_depth).masked_select(valid).max().item<double>(), 3e-7);
  EXPECT_LT(((t2 - kernel.tau2).abs() / kernel.tau2).masked_select(valid).max().item<double>(), 1e-5);

  // Four filter updates with these observations (jittered), from the same prior.
  const auto depth = 1 + 30 * torch::rand({1, 1, h, w});
  auto s_cpu = fusion::init_depth_filter(depth, 0.2 / depth * torch::rand_like(depth), fusion::DepthFilterOptions());
  fusion::DepthFilterState s_dev{s_cpu.mu.to(device_), s_cpu.sigma2.to(device_), s_cpu.a.to(device_),
                                 s_cpu.b.to(device_), s_cpu.z_min.to(device_), s_cpu.z_max.to(device_)};
  if (device_.is_cpu()) s_dev.z_min = s_dev.z_min.to(torch::kFloat64);  // leaves the kernel's inputs
  for (int i = 0; i < 4; ++i) {
    const auto obs = s_cpu.mu * (1 + 0.3 * torch::randn_like(depth));
    const auto tau2 = (0.05 * s_cpu.mu).pow(2) * torch::rand_like(depth);
    const auto ok_mask = torch::rand_like(depth) > 0.2;
    const auto a = fusion::update_depth_filter_masked(s_cpu, obs, tau2, ok_mask);
    const auto b = fusion::update_depth_filter_masked(s_dev, obs.to(device_), tau2.to(device_), ok_mask.to(device_));
    EXPECT_TRUE(a.equal(b.to(torch::kCPU))) << "update " << i;
    EXPECT_EQ(s_dev.mu.scalar_type(), torch::kFloat32);
    EXPECT_TRUE(torch::allclose(s_dev.mu.to(torch::kCPU), s_cpu.mu, 3e-7, 0)) << "update " << i;
    EXPECT_TRUE(torch::allclose(s_dev.sigma2.to(torch::kCPU), s_cpu.sigma2, 3e-7, 0)) << "update " << i;
    EXPECT_TRUE(torch::allclose(s_dev.a.to(torch::kCPU), s_cpu.a, 3e-7, 0)) << "update " << i;
    EXPECT_TRUE(torch::allclose(s_dev.b.to(torch::kCPU), s_cpu.b, 3e-7, 0)) << "update " << i;
  }
}

// train_mono on the device: steps run with finite losses, the checkpoint resumes there, and it
// loads on the CPU (a machine without the device) to the same network.
TEST_P(OnDevice, TrainMonoResumesAndItsCheckpointLoadsOnTheCpu) {
  const auto dir = testing::temp_dir(GetParam());
  auto o = testing::tiny_options(testing::tiny_dataset(dir + "/data"), dir + "/run");
  o.pose.source = "posenet";
  o.train.num_steps = 2;
  o.train.device = device_.is_cuda() ? "cuda" : "cpu";
  o.train.checkpoint_every = 0;
  const auto first = train::train_mono(o);
  EXPECT_EQ(first.steps, 2);
  EXPECT_EQ(first.skipped_steps, 0);
  EXPECT_TRUE(std::isfinite(first.final_loss));
  o.train.num_steps = 3;
  o.train.resume = true;
  const auto resumed = train::train_mono(o);
  EXPECT_EQ(resumed.steps, 3);
  EXPECT_TRUE(std::isfinite(resumed.final_loss));

  const auto last = dir + "/run/last.pt";
  auto on_device = train::load_depth_net(o.depth, last, device_);
  auto on_cpu = train::load_depth_net(o.depth, last, torch::kCPU);
  for (const auto& p : on_cpu->parameters()) ASSERT_TRUE(p.device().is_cpu());
  torch::NoGradGuard no_grad;
  const auto image = torch::rand({1, 3, 64, 192});
  const auto a = on_device->forward(image.to(device_)).disp[0];
  const auto b = on_cpu->forward(image).disp[0];
  EXPECT_EQ(a.device(), device_);
  EXPECT_LT(relative_error(a, b), 1e-5);
}

INSTANTIATE_TEST_SUITE_P(Devices, OnDevice, ::testing::ValuesIn(test_devices()),
                         [](const ::testing::TestParamInfo<std::string>& info) { return info.param; });

}  // namespace
}  // namespace fd
