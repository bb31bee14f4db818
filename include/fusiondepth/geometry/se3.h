// SE(3) helpers on batched tensors. Poses are [..,4,4] homogeneous matrices named a_from_b (maps
// points in frame b to frame a). All functions are differentiable where it makes sense.
#pragma once

#include <torch/types.h>

namespace fd::geometry {

// Rodrigues: axis-angle [B,3] (radians, axis * angle) -> rotation [B,3,3]. Stable near zero.
torch::Tensor axis_angle_to_matrix(const torch::Tensor& axis_angle);

// Rotation [B,3,3] -> axis-angle [B,3], angle in [0, pi].
torch::Tensor matrix_to_axis_angle(const torch::Tensor& rotation);

// [B,3] axis-angle + [B,3] translation -> [B,4,4] T = [R t; 0 1]; with invert=true returns
// T^-1 (Monodepth2's transformation_from_parameters, used for past source frames).
torch::Tensor pose_from_axis_angle(const torch::Tensor& axis_angle, const torch::Tensor& translation,
                                   bool invert = false);

// Inverse of rigid transforms [..,4,4]: [R^T, -R^T t; 0 1].
torch::Tensor inverse_pose(const torch::Tensor& pose);

// src_from_tgt = inverse(world_from_src) * world_from_tgt. [..,4,4].
torch::Tensor relative_pose(const torch::Tensor& world_from_src, const torch::Tensor& world_from_tgt);

// [..,4,4] translation-only transform from [..,3].
torch::Tensor translation_pose(const torch::Tensor& translation);

}  // namespace fd::geometry
