// TorchScript export: the archive loads with torch::jit::load (no FusionDepth types involved) and
// computes what the native DepthNet computes, at the traced size and at another size.
#include <gtest/gtest.h>
#include <torch/script.h>
#include <torch/torch.h>

#include <string>

#include "fusiondepth/nets/depth_net.h"
#include "fusiondepth/nets/export.h"
#include "test_utils.h"

namespace fd::nets {
namespace {

struct Outputs {
  torch::Tensor depth, inv_std;
};

Outputs native(DepthNet& net, const torch::Tensor& image) {
  torch::NoGradGuard no_grad;
  const auto out = net->forward(image);
  Outputs o;
  o.depth = disp_to_depth(out.disp[0], net->options().min_depth, net->options().max_depth);
  if (!out.log_var.empty()) o.inv_std = torch::exp(0.5 * out.log_var[0]);
  return o;
}

Outputs scripted(torch::jit::Module& m, const torch::Tensor& image) {
  torch::NoGradGuard no_grad;
  const auto tuple = m.forward({image}).toTuple();
  EXPECT_EQ(tuple->elements().size(), 2u);
  return {tuple->elements()[0].toTensor(), tuple->elements()[1].toTensor()};
}

// A DepthNet whose BatchNorm statistics are not the defaults (so buffers must travel too).
DepthNet trained_looking_net(bool uncertainty) {
  DepthNetOptions o;
  o.uncertainty = uncertainty;
  o.min_depth = 0.5;
  o.max_depth = 80.0;
  DepthNet net(o);
  torch::NoGradGuard no_grad;
  for (auto& b : net->named_buffers()) {
    if (b.key().find("running_mean") != std::string::npos) b.value().uniform_(-0.1, 0.1);
    if (b.key().find("running_var") != std::string::npos) b.value().uniform_(0.5, 1.5);
  }
  net->eval();
  return net;
}

TEST(Export, RoundTripMatchesNativeAtTracedAndOtherSizes) {
  torch::manual_seed(3);
  auto net = trained_looking_net(true);
  const auto path = fd::testing::temp_dir() + "/depth_net.pt";
  ExportOptions e;
  e.trace_height = 64;
  e.trace_width = 96;
  export_depth_net(net, path, e);

  auto m = torch::jit::load(path);
  m.eval();
  for (const auto& size : {std::pair<int, int>{64, 96}, std::pair<int, int>{96, 160}}) {
    const auto image = torch::rand({2, 3, size.first, size.second});
    const auto a = native(net, image);
    const auto b = scripted(m, image);
    ASSERT_EQ(b.depth.sizes(), a.depth.sizes()) << size.first << "x" << size.second;
    ASSERT_EQ(b.inv_std.sizes(), a.inv_std.sizes());
    EXPECT_TRUE(torch::allclose(b.depth, a.depth, 1e-4, 1e-5)) << (b.depth - a.depth).abs().max().item<double>();
    EXPECT_TRUE(torch::allclose(b.inv_std, a.inv_std, 1e-4, 1e-6));
    // Depth within the model's range, as disp_to_depth gives.
    EXPECT_GE(b.depth.min().item<double>(), 0.5 - 1e-6);
    EXPECT_LE(b.depth.max().item<double>(), 80.0 + 1e-3);
  }

  // Parameters and buffers are attributes under their native names (not graph constants).
  const auto native_params = net->named_parameters();
  int64_t found = 0;
  for (const auto& p : m.named_parameters(/*recurse=*/true)) {
    const auto* mine = native_params.find(p.name);
    ASSERT_NE(mine, nullptr) << p.name;
    EXPECT_TRUE(torch::equal(*mine, p.value)) << p.name;
    ++found;
  }
  EXPECT_EQ(found, static_cast<int64_t>(native_params.size()));
  int64_t buffers = 0;
  for (const auto& b : m.named_buffers(/*recurse=*/true)) {
    (void)b;
    ++buffers;
  }
  EXPECT_EQ(buffers, static_cast<int64_t>(net->named_buffers().size()));

  // The options travel as an extra file.
  torch::jit::ExtraFilesMap extra{{"fusiondepth.json", ""}};
  torch::jit::load(path, c10::nullopt, extra);
  EXPECT_NE(extra["fusiondepth.json"].find("\"max_depth\":80"), std::string::npos) << extra["fusiondepth.json"];
}

TEST(Export, WithoutUncertaintyHeadTheSecondOutputIsEmpty) {
  torch::manual_seed(4);
  auto net = trained_looking_net(false);
  const auto path = fd::testing::temp_dir() + "/depth_net.pt";
  ExportOptions e;
  e.trace_height = 64;
  e.trace_width = 64;
  export_depth_net(net, path, e);
  auto m = torch::jit::load(path);
  const auto image = torch::rand({1, 3, 64, 64});
  const auto b = scripted(m, image);
  EXPECT_TRUE(torch::allclose(b.depth, native(net, image).depth, 1e-4, 1e-5));
  EXPECT_EQ(b.inv_std.sizes(), (std::vector<int64_t>{1, 0, 64, 64}));
}

TEST(Export, RejectsATraceSizeTheNetworkCannotTake) {
  auto net = trained_looking_net(true);
  ExportOptions e;
  e.trace_height = 100;
  const auto msg = fd::testing::error_of([&] { export_depth_net(net, fd::testing::temp_dir() + "/x.pt", e); });
  EXPECT_NE(msg.find("multiples of 32"), std::string::npos) << msg;
}

}  // namespace
}  // namespace fd::nets
