#include "fusiondepth/nets/options.h"

#include "fusiondepth/core/check.h"

namespace fd::nets {

void PoseOptions::Check() const {
  FD_CHECK_ARG(source == "posenet" || source == "gt",
               "model.pose.source must be 'posenet' or 'gt', got '", source, "'");
}

}  // namespace fd::nets
