// Options of the networks (the `model` config section).
#pragma once

#include <string>
#include <vector>

namespace fd::nets {

struct PoseOptions {
  // "posenet": poses from the PoseNet (Monodepth2, scale-ambiguous depth);
  // "gt": poses from the dataset (metric depth).
  std::string source = "posenet";

  void Check() const;
};

// The ResNet encoder (not a config section of its own: DepthNetOptions and PoseNetOptions fill it).
struct ResNetOptions {
  // Depth of the ResNet: 18, 34 (basic blocks) or 50 (bottleneck blocks).
  int num_layers = 18;
  // Images stacked along the channels: the input has 3 * num_input_images channels (2 for the
  // PoseNet's encoder, which sees two frames).
  int num_input_images = 1;

  void Check() const;
};

// The DepthNet (`model.depth`): ResNet encoder + Monodepth2 depth decoder (+ uncertainty heads).
struct DepthNetOptions {
  // Encoder depth: 18, 34 or 50.
  int num_layers = 18;
  // Depth range of the sigmoid disparity, metres: disp 1 -> min_depth, disp 0 -> max_depth.
  double min_depth = 0.1;
  double max_depth = 100.0;
  // > 0: initialise the disparity heads so that the initial depth is about init_depth metres (in
  // (min_depth, max_depth)); needed with ground-truth poses. 0: default initialisation (about
  // 2 * min_depth at the start).
  double init_depth = 0.0;
  // Uncertainty heads: log-variance of the inverse depth at every scale.
  bool uncertainty = true;
  // Output scales 0..num_scales-1 (full resolution down to 1/8), 1 to 4.
  int num_scales = 4;
  // Optional encoder weights: a file written by Python's torch.save(resnet.state_dict(), path)
  // (e.g. ImageNet weights) or by save_resnet_weights. Empty: random initialisation.
  std::string weights = "";

  void Check() const;
};

// The PoseNet's network (`model.pose`, beside `source`): a separate ResNet encoder on two frames.
struct PoseNetOptions {
  // Encoder depth: 18, 34 or 50.
  int num_layers = 18;
  // Optional encoder weights (3-channel files are repeated over the 6 input channels / 2).
  std::string weights = "";

  void Check() const;
};

// The Cascade MVSNet (`model.mvs`): three cost-volume stages at 1/4, 1/2 and full resolution
// (coarse to fine), entries of num_depths and interval_ratios are per stage in that order.
struct CascadeMvsOptions {
  // Depth hypotheses per stage, each at least 2 (exactly 3 stages).
  std::vector<int> num_depths = {48, 32, 8};
  // Stage interval = ratio * base interval, base = (depth range) / 192 in the sampled quantity
  // (metres for "uniform", 1/m for "inverse"). Stage 1 always spans [depth_min, depth_max] with
  // num_depths[0] samples, so its ratio is only checked (as in CasMVSNet, where 48 * 4 = 192).
  std::vector<double> interval_ratios = {4, 2, 1};
  // Hypothesis range of stage 1 (metres), 0 < depth_min < depth_max. Every stage stays inside it.
  double depth_min = 2.0;
  double depth_max = 80.0;
  // "inverse": hypotheses uniform in 1/d (suits outdoor scenes); "uniform": uniform in d
  // (CasMVSNet on DTU).
  std::string sampling = "inverse";
  // Feature pyramid base channels b: features with 4b, 2b, b channels at 1/4, 1/2, 1.
  int base_channels = 8;
  // Uncertainty heads f_u: per stage, log-variance from the entropy of the probability volume.
  bool uncertainty = true;

  void Check() const;
};

}  // namespace fd::nets
