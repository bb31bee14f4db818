#include "fusiondepth/fusion/options.h"

#include <algorithm>
#include <cmath>
#include <set>

#include "fusiondepth/core/check.h"

namespace fd::fusion {

void ConsistencyOptions::Check() const {
  FD_CHECK_ARG(max_reprojection_error > 0 && std::isfinite(max_reprojection_error),
               "fusion.consistency.max_reprojection_error must be > 0, got ", max_reprojection_error);
  FD_CHECK_ARG(max_relative_depth_error > 0 && std::isfinite(max_relative_depth_error),
               "fusion.consistency.max_relative_depth_error must be > 0, got ", max_relative_depth_error);
  FD_CHECK_ARG(min_consistent_views >= 1, "fusion.consistency.min_consistent_views must be >= 1, got ",
               min_consistent_views);
  FD_CHECK_ARG(pixel_noise > 0 && std::isfinite(pixel_noise), "fusion.consistency.pixel_noise must be > 0, got ",
               pixel_noise);
  FD_CHECK_ARG(spread_weight >= 0 && std::isfinite(spread_weight),
               "fusion.consistency.spread_weight must be >= 0 (0 = off), got ", spread_weight);
  FD_CHECK_ARG(uncertainty_weight >= 0 && std::isfinite(uncertainty_weight),
               "fusion.consistency.uncertainty_weight must be >= 0 (0 = off), got ", uncertainty_weight);
}

void DepthFilterOptions::Check() const {
  FD_CHECK_ARG(a0 > 0 && b0 > 0, "fusion.filter.a0 and fusion.filter.b0 must be > 0, got ", a0, ", ", b0);
  FD_CHECK_ARG(min_inv_depth > 0, "fusion.filter.min_inv_depth must be > 0, got ", min_inv_depth);
  FD_CHECK_ARG(outlier_range_sigmas > 0, "fusion.filter.outlier_range_sigmas must be > 0, got ",
               outlier_range_sigmas);
  FD_CHECK_ARG(min_sigma > 0, "fusion.filter.min_sigma must be > 0, got ", min_sigma);
  FD_CHECK_ARG(max_depth_ratio == 0 || (max_depth_ratio > 1 && std::isfinite(max_depth_ratio)),
               "fusion.filter.max_depth_ratio must be 0 (off) or > 1, got ", max_depth_ratio);
  FD_CHECK_ARG(disagreement_weight >= 0 && std::isfinite(disagreement_weight),
               "fusion.filter.disagreement_weight must be >= 0, got ", disagreement_weight);
  FD_CHECK_ARG(reported_sigma == "filter" || reported_sigma == "gaussian",
               "fusion.filter.reported_sigma must be filter or gaussian, got '", reported_sigma, "'");
  FD_CHECK_ARG(photometric_margin >= 0 && std::isfinite(photometric_margin),
               "fusion.filter.photometric_margin must be >= 0, got ", photometric_margin);
}

void FusionOptions::Check() const {
  consistency.Check();
  filter.Check();
  FD_CHECK_ARG(!view_sets.empty(), "fusion.view_sets must not be empty");
  for (size_t i = 0; i < view_sets.size(); ++i) {
    const auto& set = view_sets[i];
    FD_CHECK_ARG(!set.empty(), "fusion.view_sets[", i, "] is empty");
    std::set<int> unique(set.begin(), set.end());
    FD_CHECK_ARG(unique.size() == set.size() && unique.count(0) == 0,
                 "fusion.view_sets[", i, "] must hold distinct non-zero frame offsets");
    FD_CHECK_ARG(static_cast<int>(set.size()) >= consistency.min_consistent_views,
                 "fusion.view_sets[", i, "] has fewer views than fusion.consistency.min_consistent_views");
  }
  FD_CHECK_ARG(align_scale == "auto" || align_scale == "true" || align_scale == "false",
               "fusion.align_scale must be auto, true or false, got '", align_scale, "'");
  FD_CHECK_ARG(mvs_batch >= 1, "fusion.mvs_batch must be >= 1, got ", mvs_batch);
  FD_CHECK_ARG(training_prior == "pretrained" || training_prior == "online",
               "fusion.training_prior must be pretrained or online, got '", training_prior, "'");
  FD_CHECK_ARG(nll_weight >= 0 && std::isfinite(nll_weight), "fusion.nll_weight must be >= 0, got ", nll_weight);
  FD_CHECK_ARG(nll_max_depth_ratio == 0 || (nll_max_depth_ratio > 1 && std::isfinite(nll_max_depth_ratio)),
               "fusion.nll_max_depth_ratio must be 0 (off) or > 1, got ", nll_max_depth_ratio);
}

void FusionOptions::CheckHeads(bool depth_uncertainty, bool mvs_uncertainty) const {
  FD_CHECK_ARG(depth_uncertainty, "the fusion needs the DepthNet's uncertainty head (model.depth.uncertainty: true)");
  FD_CHECK_ARG(consistency.uncertainty_weight == 0 || mvs_uncertainty,
               "fusion.consistency.uncertainty_weight needs the MVSNet's uncertainty head "
               "(model.mvs.uncertainty: true)");
}

std::vector<int> FusionOptions::offsets() const {
  std::set<int> all;
  for (const auto& set : view_sets) all.insert(set.begin(), set.end());
  return {all.begin(), all.end()};
}

}  // namespace fd::fusion
