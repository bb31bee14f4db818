// cv::Mat <-> tensor conversions shared by the image and video readers (private to src/io).
#pragma once

#include <opencv2/core.hpp>
#include <torch/types.h>

namespace fd::io::detail {

// 8-bit BGR image -> float32 [3,H,W] RGB in [0,1]; resized to (height, width) when both > 0
// (area interpolation when shrinking, bilinear otherwise).
torch::Tensor bgr_to_rgb_tensor(cv::Mat bgr, int height, int width);

// float [3,H,W] RGB in [0,1] (clamped) -> 8-bit BGR image.
cv::Mat rgb_tensor_to_bgr(const torch::Tensor& rgb);

}  // namespace fd::io::detail
