// Row-major 4x4 rigid transforms in double precision (see fusiondepth/geometry/rigid.h).

#include "fusiondepth/geometry/rigid.h"

namespace fd::geometry {

Mat4d mat4_identity() { return {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1}; }

Mat4d mat4_mul(const Mat4d& a, const Mat4d& b) {
  Mat4d c{};
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j) {
      for (int k = 0; k < 4; ++k) c[i * 4 + j] += a[i * 4 + k] * b[k * 4 + j];
    }
  }
  return c;
}

Mat4d inverse_rigid(const Mat4d& m) {
  Mat4d out{};
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) out[i * 4 + j] = m[j * 4 + i];
  }
  for (int i = 0; i < 3; ++i) {
    out[i * 4 + 3] = -(out[i * 4] * m[3] + out[i * 4 + 1] * m[7] + out[i * 4 + 2] * m[11]);
  }
  out[15] = 1;
  return out;
}

}  // namespace fd::geometry
