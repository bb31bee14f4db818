#include "fusiondepth/geometry/se3.h"

#include <torch/torch.h>

namespace fd::geometry {

using torch::indexing::Ellipsis;
using torch::indexing::Slice;

namespace {

// [B,3] -> [B,3,3] cross-product matrices.
torch::Tensor skew(const torch::Tensor& v) {
  auto zero = torch::zeros_like(v.select(1, 0));
  auto x = v.select(1, 0), y = v.select(1, 1), z = v.select(1, 2);
  return torch::stack({zero, -z, y, z, zero, -x, -y, x, zero}, 1).view({-1, 3, 3});
}

}  // namespace

torch::Tensor axis_angle_to_matrix(const torch::Tensor& axis_angle) {
  TORCH_CHECK(axis_angle.dim() == 2 && axis_angle.size(1) == 3, "axis-angle must be [B,3], got ",
              axis_angle.sizes());
  // R = I + A K + B K^2 with A = sin(t)/t, B = (1 - cos t)/t^2, series near zero for stability.
  auto theta2 = (axis_angle * axis_angle).sum(1, /*keepdim=*/true);  // [B,1]
  auto small = theta2 < 1e-8;
  auto safe_theta2 = torch::where(small, torch::ones_like(theta2), theta2);
  auto theta = safe_theta2.sqrt();
  auto a = torch::where(small, 1.0 - theta2 / 6.0, torch::sin(theta) / theta);
  auto b = torch::where(small, 0.5 - theta2 / 24.0, (1.0 - torch::cos(theta)) / safe_theta2);
  auto k = skew(axis_angle);
  auto eye = torch::eye(3, axis_angle.options()).expand_as(k);
  return eye + a.unsqueeze(-1) * k + b.unsqueeze(-1) * torch::bmm(k, k);
}

torch::Tensor matrix_to_axis_angle(const torch::Tensor& rotation) {
  TORCH_CHECK(rotation.dim() == 3 && rotation.size(1) == 3 && rotation.size(2) == 3,
              "rotation must be [B,3,3], got ", rotation.sizes());
  // Evaluated per matrix in double precision on the CPU: used for diagnostics and tests, not in
  // training loops.
  const auto& R = rotation;
  auto trace = R.diagonal(0, 1, 2).sum(-1);
  auto cos_theta = ((trace - 1.0) * 0.5).clamp(-1.0, 1.0);
  auto theta = torch::acos(cos_theta);  // [B]
  // Vector part of the skew-symmetric component: (R - R^T)/2 = sin(theta) [axis]_x.
  auto w = torch::stack({R.select(1, 2).select(1, 1) - R.select(1, 1).select(1, 2),
                         R.select(1, 0).select(1, 2) - R.select(1, 2).select(1, 0),
                         R.select(1, 1).select(1, 0) - R.select(1, 0).select(1, 1)},
                        1) * 0.5;  // [B,3]
  const auto n = R.size(0);
  auto R_acc = R.to(torch::kFloat64).cpu();
  auto theta_acc = theta.to(torch::kFloat64).cpu();
  auto w_acc = w.to(torch::kFloat64).cpu();
  auto out = torch::empty({n, 3}, torch::kFloat64);
  for (int64_t i = 0; i < n; ++i) {
    const double t = theta_acc[i].item<double>();
    if (t < 1e-6) {
      out[i] = w_acc[i];  // small angle: R ~ I + [w]_x
    } else if (M_PI - t > 1e-4) {
      out[i] = w_acc[i] * (t / std::sin(t));
    } else {
      // Near pi: axis from the column of (R + I)/2 with the largest diagonal, sign from w.
      // Symmetric part: (R + R^T)/4 + I/2 = (1 + cos t)/2 I + (1 - cos t)/2 a a^T.
      auto S = (R_acc[i] + R_acc[i].t()) * 0.25 + torch::eye(3, torch::kFloat64) * 0.5;
      auto diag = S.diagonal();
      const int64_t j = diag.argmax().item<int64_t>();
      auto axis = S.select(1, j) / std::sqrt(std::max(diag[j].item<double>(), 1e-12));
      if ((axis * w_acc[i]).sum().item<double>() < 0) axis = -axis;
      out[i] = axis / axis.norm() * t;
    }
  }
  return out.to(rotation.options());
}

torch::Tensor pose_from_axis_angle(const torch::Tensor& axis_angle, const torch::Tensor& translation,
                                   bool invert) {
  TORCH_CHECK(translation.dim() == 2 && translation.size(1) == 3, "translation must be [B,3], got ",
              translation.sizes());
  auto R = axis_angle_to_matrix(axis_angle);  // [B,3,3]
  auto t = translation.unsqueeze(-1);         // [B,3,1]
  if (invert) {
    R = R.transpose(1, 2);
    t = -torch::bmm(R, t);
  }
  const auto b = axis_angle.size(0);
  auto bottom = torch::zeros({b, 1, 4}, axis_angle.options());
  bottom.index_put_({Slice(), 0, 3}, 1.0);
  return torch::cat({torch::cat({R, t}, 2), bottom}, 1);
}

torch::Tensor inverse_pose(const torch::Tensor& pose) {
  TORCH_CHECK(pose.size(-1) == 4 && pose.size(-2) == 4, "pose must be [..,4,4], got ", pose.sizes());
  auto R = pose.index({Ellipsis, Slice(0, 3), Slice(0, 3)});
  auto t = pose.index({Ellipsis, Slice(0, 3), Slice(3, 4)});
  auto Rt = R.transpose(-1, -2);
  auto out = torch::zeros_like(pose);
  out.index_put_({Ellipsis, Slice(0, 3), Slice(0, 3)}, Rt);
  out.index_put_({Ellipsis, Slice(0, 3), Slice(3, 4)}, -torch::matmul(Rt, t));
  out.index_put_({Ellipsis, 3, 3}, 1.0);
  return out;
}

torch::Tensor relative_pose(const torch::Tensor& world_from_src,
                            const torch::Tensor& world_from_tgt) {
  return torch::matmul(inverse_pose(world_from_src), world_from_tgt);
}

torch::Tensor translation_pose(const torch::Tensor& translation) {
  TORCH_CHECK(translation.size(-1) == 3, "translation must be [..,3], got ", translation.sizes());
  auto sizes = translation.sizes().vec();
  sizes.pop_back();
  sizes.push_back(4);
  sizes.push_back(4);
  auto out = torch::eye(4, translation.options()).expand(sizes).clone();
  out.index_put_({Ellipsis, Slice(0, 3), 3}, translation);
  return out;
}

}  // namespace fd::geometry
