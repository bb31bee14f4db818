#include "fusiondepth/geometry/camera.h"

#include <torch/torch.h>

#include "fusiondepth/core/check.h"

namespace fd::geometry {

torch::Tensor make_intrinsics(double fx, double fy, double cx, double cy) {
  FD_CHECK_ARG(fx > 0 && fy > 0, "focal lengths must be positive, got fx=", fx, " fy=", fy);
  auto K = torch::eye(4, torch::kFloat32);
  K[0][0] = fx;
  K[1][1] = fy;
  K[0][2] = cx;
  K[1][2] = cy;
  return K;
}

torch::Tensor scale_intrinsics(const torch::Tensor& K, int from_width, int from_height,
                               int to_width, int to_height) {
  TORCH_CHECK(K.size(-1) == 4 && K.size(-2) == 4, "K must be [..,4,4], got ", K.sizes());
  FD_CHECK_ARG(from_width > 0 && from_height > 0 && to_width > 0 && to_height > 0,
               "image sizes must be positive, got ", from_width, "x", from_height, " -> ",
               to_width, "x", to_height);
  const double sx = static_cast<double>(to_width) / from_width;
  const double sy = static_cast<double>(to_height) / from_height;
  auto out = K.clone();
  using torch::indexing::Slice;
  using torch::indexing::Ellipsis;
  out.index_put_({Ellipsis, 0, 0}, K.index({Ellipsis, 0, 0}) * sx);
  out.index_put_({Ellipsis, 1, 1}, K.index({Ellipsis, 1, 1}) * sy);
  out.index_put_({Ellipsis, 0, 2}, (K.index({Ellipsis, 0, 2}) + 0.5) * sx - 0.5);
  out.index_put_({Ellipsis, 1, 2}, (K.index({Ellipsis, 1, 2}) + 0.5) * sy - 0.5);
  return out;
}

torch::Tensor monodepth2_kitti_intrinsics(int width, int height) {
  FD_CHECK_ARG(width > 0 && height > 0, "image size must be positive, got ", width, "x", height);
  return make_intrinsics(0.58 * width, 1.92 * height, 0.5 * width, 0.5 * height);
}

torch::Tensor flip_intrinsics(const torch::Tensor& K, int width) {
  TORCH_CHECK(K.size(-1) == 4 && K.size(-2) == 4, "K must be [..,4,4], got ", K.sizes());
  auto out = K.clone();
  using torch::indexing::Ellipsis;
  out.index_put_({Ellipsis, 0, 2}, (width - 1) - K.index({Ellipsis, 0, 2}));
  return out;
}

}  // namespace fd::geometry
