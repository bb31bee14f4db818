#include "fusiondepth/nets/options.h"

#include <cmath>

#include "fusiondepth/core/check.h"

namespace fd::nets {

namespace {

bool valid_resnet_depth(int num_layers) {
  return num_layers == 18 || num_layers == 34 || num_layers == 50;
}

}  // namespace

void PoseOptions::Check() const {
  FD_CHECK_ARG(source == "posenet" || source == "gt",
               "model.pose.source must be 'posenet' or 'gt', got '", source, "'");
}

void ResNetOptions::Check() const {
  FD_CHECK_ARG(valid_resnet_depth(num_layers), "resnet num_layers must be 18, 34 or 50, got ",
               num_layers);
  FD_CHECK_ARG(num_input_images >= 1 && num_input_images <= 16,
               "resnet num_input_images must be in [1, 16], got ", num_input_images);
}

void DepthNetOptions::Check() const {
  FD_CHECK_ARG(valid_resnet_depth(num_layers), "model.depth.num_layers must be 18, 34 or 50, got ",
               num_layers);
  FD_CHECK_ARG(std::isfinite(min_depth) && min_depth > 0,
               "model.depth.min_depth must be a positive number, got ", min_depth);
  FD_CHECK_ARG(std::isfinite(max_depth) && max_depth > min_depth,
               "model.depth.max_depth must be greater than model.depth.min_depth (", min_depth,
               "), got ", max_depth);
  FD_CHECK_ARG(init_depth == 0.0 || (init_depth > min_depth && init_depth < max_depth),
               "model.depth.init_depth must be 0 (off) or inside (min_depth, max_depth) = (",
               min_depth, ", ", max_depth, "), got ", init_depth);
  FD_CHECK_ARG(num_scales >= 1 && num_scales <= 4, "model.depth.num_scales must be in [1, 4], got ",
               num_scales);
}

void PoseNetOptions::Check() const {
  FD_CHECK_ARG(valid_resnet_depth(num_layers), "model.pose.num_layers must be 18, 34 or 50, got ",
               num_layers);
}

void CascadeMvsOptions::Check() const {
  FD_CHECK_ARG(num_depths.size() == 3,
               "model.mvs.num_depths must have 3 entries (stages at 1/4, 1/2 and full resolution), "
               "got ", num_depths.size());
  FD_CHECK_ARG(interval_ratios.size() == num_depths.size(),
               "model.mvs.interval_ratios must have as many entries as model.mvs.num_depths (",
               num_depths.size(), "), got ", interval_ratios.size());
  for (size_t k = 0; k < num_depths.size(); ++k) {
    FD_CHECK_ARG(num_depths[k] >= 2 && num_depths[k] <= 1024,
                 "model.mvs.num_depths entries must be in [2, 1024], got ", num_depths[k],
                 " for stage ", k + 1);
    FD_CHECK_ARG(std::isfinite(interval_ratios[k]) && interval_ratios[k] > 0,
                 "model.mvs.interval_ratios entries must be positive numbers, got ",
                 interval_ratios[k], " for stage ", k + 1);
  }
  FD_CHECK_ARG(std::isfinite(depth_min) && depth_min > 0,
               "model.mvs.depth_min must be a positive number, got ", depth_min);
  FD_CHECK_ARG(std::isfinite(depth_max) && depth_max > depth_min,
               "model.mvs.depth_max must be greater than model.mvs.depth_min (", depth_min,
               "), got ", depth_max);
  FD_CHECK_ARG(sampling == "inverse" || sampling == "uniform",
               "model.mvs.sampling must be 'inverse' or 'uniform', got '", sampling, "'");
  FD_CHECK_ARG(base_channels >= 1 && base_channels <= 256,
               "model.mvs.base_channels must be in [1, 256], got ", base_channels);
}

}  // namespace fd::nets
