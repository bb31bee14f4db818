// Row-major 4x4 rigid transforms in double precision (no tensors): product, inverse, identity.
#pragma once

#include <array>

namespace fd::geometry {

// Row-major 4x4 homogeneous transform `a_from_b` (maps points in frame b to frame a).
using Mat4d = std::array<double, 16>;

// The 4x4 identity.
Mat4d mat4_identity();

// Matrix product a * b.
Mat4d mat4_mul(const Mat4d& a, const Mat4d& b);

// Inverse of a rigid transform [R t; 0 1]: [R^T, -R^T t; 0 1] (the bottom row is ignored).
Mat4d inverse_rigid(const Mat4d& m);

}  // namespace fd::geometry
