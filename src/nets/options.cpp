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

}  // namespace fd::nets
