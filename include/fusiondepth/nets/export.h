// TorchScript export of a DepthNet, for users outside this project: Python's torch.jit.load and
// LibTorch's torch::jit::load open the file without FusionDepth.
//
// The module's forward takes an image [B,3,H,W] float32 RGB in [0,1] (H, W multiples of 32, at
// least 64; any size, not only the one traced) and returns a tuple (depth, inv_depth_std):
//   depth          [B,1,H,W] metres (scale-1 output: disp_to_depth with the model's min/max depth;
//                  up to scale for a PoseNet-trained model, as the native network);
//   inv_depth_std  [B,1,H,W] standard deviation of the inverse depth (1/m), exp(log_var / 2), from
//                  the uncertainty head; [B,0,H,W] (empty) for a model without one.
// Parameters and buffers keep their names (encoder.layer1.0.conv1.weight, ...) as attributes of
// nested submodules, so module.named_parameters() in Python lists them as state_dict keys.
// The file also carries "extra/fusiondepth.json" with the options it was exported with.
#pragma once

#include <string>

#include "fusiondepth/nets/depth_net.h"

namespace fd::nets {

struct ExportOptions {
  int trace_height = 192;  // size of the example input used for tracing (any valid size)
  int trace_width = 640;
};

// Traces net (in eval mode, on the CPU, without gradients) and writes the TorchScript archive to
// path (written to a temporary file and renamed). The net is left in eval mode on the CPU.
void export_depth_net(DepthNet& net, const std::string& path, const ExportOptions& options = {});

}  // namespace fd::nets
