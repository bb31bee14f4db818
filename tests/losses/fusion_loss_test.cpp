#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>
#include <stdexcept>

#include "fusiondepth/losses/fusion_loss.h"

namespace fd::losses {
namespace {

// Eq. 11's term by hand: at the refined pixels, scale 0 has 1/D_t = 0.12 against 1/D^r = 0.1 with
// sigma = 0.01 (|0.02| / 0.01 + log 0.01 = 2 - 4.60517), scale 1 (half resolution) 1/D_t = 0.1
// with sigma = 1 (0 + 0); unrefined pixels count for nothing.
TEST(FusedDepthNll, EquationElevenOnAHandComputedCase) {
  const auto target = torch::full({1, 1, 4, 6}, 0.1);
  auto mask = torch::zeros({1, 1, 4, 6}, torch::kBool);
  mask.index_put_({0, 0, torch::indexing::Slice(0, 2)}, true);  // the top half
  auto x0 = torch::full({1, 1, 4, 6}, 0.12);
  x0.index_put_({0, 0, torch::indexing::Slice(2, 4)}, 5.0);  // far off, but not refined
  x0.requires_grad_(true);
  const auto lv0 = torch::full({1, 1, 4, 6}, 2 * std::log(0.01));
  const auto x1 = torch::full({1, 1, 2, 3}, 0.1);
  const auto lv1 = torch::zeros({1, 1, 2, 3});
  const double term0 = 0.02 / 0.01 + std::log(0.01);
  auto nll = fused_depth_nll(target, mask, {x0}, {lv0});
  EXPECT_NEAR(nll.item<double>(), term0, 1e-5);
  nll = fused_depth_nll(target, mask, {x0, x1}, {lv0, lv1});
  EXPECT_NEAR(nll.item<double>(), (term0 + 0.0) / 2, 1e-5);
  // d/dx of |t - x| / sigma over 12 refined pixels and 2 scales: 1 / (sigma * 12 * 2) where x > t.
  nll.backward();
  EXPECT_NEAR(x0.grad()[0][0][0][0].item<double>(), 1.0 / (0.01 * 12 * 2), 1e-3);
  EXPECT_EQ(x0.grad()[0][0][3][0].item<double>(), 0.0);
  // The log sigma term pulls sigma up to the error: at sigma = |r| the derivative in log_var is 0.
  auto lv = torch::full({1, 1, 4, 6}, 2 * std::log(0.02)).requires_grad_(true);
  fused_depth_nll(target, mask, {x0.detach()}, {lv}).backward();
  EXPECT_NEAR(lv.grad()[0][0][0][0].item<double>(), 0.0, 1e-6);
  // No refined pixel: zero. Mismatched scales: a clear error.
  EXPECT_EQ(fused_depth_nll(target, torch::zeros_like(mask), {x0}, {lv0}).item<double>(), 0.0);
  EXPECT_THROW(fused_depth_nll(target, mask, {x0, x1}, {lv0}), std::invalid_argument);
}

}  // namespace
}  // namespace fd::losses
