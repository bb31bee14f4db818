// Properties of the Bayesian depth filter (paper eqs. 7-10) on random pixels with known truth.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "fusiondepth/fusion/depth_filter.h"

namespace fd::fusion {
namespace {

struct Draw {
  double prior_error = 0, posterior_error = 0;  // mean |mu - truth| (1/m)
  double coverage_1 = 0, coverage_2 = 0;        // fraction of |mu - truth| within 1 and 2 sigma
};

// n pixels with true inverse depth uniform in [0.02, 0.5] 1/m (2-50 m); the prior is drawn from
// its stated std sigma0 = `prior_rel` x truth, each of `updates` observations from its stated
// tau = `tau_rel` x sigma0, except that a fraction `outliers` of them is uniform on the filter's
// outlier range [z_min, z_max] (the mixture the filter models, eq. 7).
Draw draw(int64_t n, int updates, double prior_rel, double tau_rel, double outliers, const DepthFilterOptions& o) {
  const auto truth = 0.02 + 0.48 * torch::rand({1, 1, 1, n}, torch::kFloat64);
  const auto sigma0 = prior_rel * truth;
  const auto mu0 = (truth + sigma0 * torch::randn_like(truth)).clamp_min(1e-3);
  auto s = init_depth_filter(1.0 / mu0, sigma0, o);
  const auto tau = tau_rel * sigma0;
  const auto valid = torch::ones_like(truth, torch::kBool);
  for (int u = 0; u < updates; ++u) {
    const auto inlier = truth + tau * torch::randn_like(truth);
    const auto outlier = s.z_min + (s.z_max - s.z_min) * torch::rand_like(truth);
    const auto x = torch::where(torch::rand_like(truth) < outliers, outlier, inlier);
    update_depth_filter(s, x, tau * tau, valid);
  }
  Draw d;
  const auto err = (s.mu - truth).abs();
  const auto sigma = s.sigma2.sqrt();
  d.prior_error = (mu0 - truth).abs().mean().item<double>();
  d.posterior_error = err.mean().item<double>();
  d.coverage_1 = (err <= sigma).to(torch::kFloat64).mean().item<double>();
  d.coverage_2 = (err <= 2 * sigma).to(torch::kFloat64).mean().item<double>();
  return d;
}

// Observations drawn from the model the filter assumes (eq. 7 with the Beta(10, 10) prior's mean
// inlier ratio of 1/2): the posterior beats the prior, and its stated sigma covers the error at
// the nominal Gaussian rates (68.3 % within 1 sigma, 95.4 % within 2).
TEST(DepthFilterProperty, OnItsOwnModelThePosteriorBeatsThePriorAtTheNominalCoverage) {
  torch::manual_seed(21);
  for (double k : {1.0, 3.0}) {  // the paper's outlier range (eq. 10) and a wider one
    SCOPED_TRACE("outlier_range_sigmas " + std::to_string(k));
    DepthFilterOptions o;
    o.outlier_range_sigmas = k;
    const auto d = draw(20000, 4, 0.1, 0.5, 0.5, o);
    EXPECT_LT(d.posterior_error, 0.85 * d.prior_error) << d.posterior_error << " vs " << d.prior_error;
    EXPECT_NEAR(d.coverage_1, 0.683, 0.06);
    EXPECT_NEAR(d.coverage_2, 0.954, 0.04);
  }
}

// Fewer outliers than the prior expects (none, one in five), as where the consistency check has
// already rejected most: the posterior beats the prior by more, and its sigma over-covers (it
// keeps the weight of the outlier hypothesis that the Beta prior still gives): after four
// updates about 80-91 % within 1 sigma and 98-99.6 % within 2 (both outlier ranges).
TEST(DepthFilterProperty, WithFewerOutliersThePosteriorBeatsThePriorAndItsSigmaIsConservative) {
  torch::manual_seed(22);
  for (double k : {1.0, 3.0}) {
    for (double outliers : {0.0, 0.2}) {
      SCOPED_TRACE("outlier_range_sigmas " + std::to_string(k) + ", outliers " + std::to_string(outliers));
      DepthFilterOptions o;
      o.outlier_range_sigmas = k;
      const auto d = draw(20000, 4, 0.1, 0.5, outliers, o);
      EXPECT_LT(d.posterior_error, 0.7 * d.prior_error) << d.posterior_error << " vs " << d.prior_error;
      EXPECT_GT(d.coverage_1, 0.683) << "2 sigma: " << d.coverage_2;
      EXPECT_GT(d.coverage_2, 0.954);
    }
  }
}

}  // namespace
}  // namespace fd::fusion
