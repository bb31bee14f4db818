// Errors per pixel group of the synthetic label maps (label_2): where monocular and multi-view
// depth complement each other.
#pragma once

#include <torch/types.h>

#include <map>
#include <string>

#include "fusiondepth/eval/metrics.h"

namespace fd::eval {

// Errors over pixel groups of the synthetic label maps (label_2): "static_textured" (road,
// sidewalk, textured facades, parked cars, poles), "low_texture" (plain walls, trucks) and
// "moving" (moving cars). Per group: the mean over frames that contain the group.
using GroupErrors = std::map<std::string, DepthErrors>;

// Per-class groups of a label map [H,W] uint8: name -> bool mask [H,W].
std::map<std::string, torch::Tensor> label_groups(const torch::Tensor& labels);

// Accumulates DepthErrors per group for one frame (groups with no valid pixel are skipped).
class GroupAccumulator {
 public:
  void add(const torch::Tensor& pred, const torch::Tensor& gt, const torch::Tensor& labels,
           const DepthErrorOptions& options);
  GroupErrors mean() const;

 private:
  std::map<std::string, ErrorAccumulator> acc_;
};

// {"static_textured":{metrics},...}: each entry's "median_scaling" and "scaling" as errors_json's
// (the frame's own ratio when median).
io::Json groups_json(const GroupErrors& groups, bool median_scaling = false, const char* scaling = nullptr);

}  // namespace fd::eval
