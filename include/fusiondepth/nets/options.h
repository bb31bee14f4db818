// Options of the networks (the `model` config section).
#pragma once

#include <string>

namespace fd::nets {

struct PoseOptions {
  // "posenet": poses from the PoseNet (Monodepth2, scale-ambiguous depth);
  // "gt": poses from the dataset (metric depth).
  std::string source = "posenet";

  void Check() const;
};

}  // namespace fd::nets
