// Small linear algebra (Vec3, Rigid poses) and deterministic random numbers of the synthetic scene.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <limits>

#include "fusiondepth/geometry/rigid.h"

namespace fd::data::scene {

constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = kPi / 180.0;
constexpr float kInf = std::numeric_limits<float>::infinity();

// ------------------------------------------------------------------------------------------
// Small linear algebra (double precision for poses, float in the per-ray code).

struct Vec3 {
  double x = 0, y = 0, z = 0;
};
inline Vec3 operator+(Vec3 a, Vec3 b) { return {a.x + b.x, a.y + b.y, a.z + b.z}; }
inline Vec3 operator-(Vec3 a, Vec3 b) { return {a.x - b.x, a.y - b.y, a.z - b.z}; }
inline Vec3 operator*(double s, Vec3 a) { return {s * a.x, s * a.y, s * a.z}; }
inline double dot(Vec3 a, Vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }
inline Vec3 cross(Vec3 a, Vec3 b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
inline double norm(Vec3 a) { return std::sqrt(dot(a, a)); }
inline Vec3 normalized(Vec3 a) { return (1.0 / norm(a)) * a; }

// p_a = r * p_b + t (r row-major).
struct Rigid {
  std::array<double, 9> r = {1, 0, 0, 0, 1, 0, 0, 0, 1};
  Vec3 t;

  Vec3 rotate(Vec3 p) const {
    return {r[0] * p.x + r[1] * p.y + r[2] * p.z, r[3] * p.x + r[4] * p.y + r[5] * p.z,
            r[6] * p.x + r[7] * p.y + r[8] * p.z};
  }
  Vec3 apply(Vec3 p) const { return rotate(p) + t; }
  // [R^T, -R^T t], via geometry::inverse_rigid.
  Rigid inverse() const;
  geometry::Mat4d mat4() const {
    return {r[0], r[1], r[2], t.x, r[3], r[4], r[5], t.y, r[6], r[7], r[8], t.z, 0, 0, 0, 1};
  }
};

inline Rigid operator*(const Rigid& a, const Rigid& b) {
  Rigid out;
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) {
      out.r[i * 3 + j] =
          a.r[i * 3] * b.r[j] + a.r[i * 3 + 1] * b.r[3 + j] + a.r[i * 3 + 2] * b.r[6 + j];
    }
  }
  out.t = a.apply(b.t);
  return out;
}

inline Rigid rigid_from_mat4(const geometry::Mat4d& m) {
  Rigid out;
  out.r = {m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]};
  out.t = {m[3], m[7], m[11]};
  return out;
}

inline Rigid Rigid::inverse() const { return rigid_from_mat4(geometry::inverse_rigid(mat4())); }

// Pose whose columns (the frame's axes in the parent frame) are x, y, z, with the given origin.
inline Rigid rigid_from_axes(Vec3 x, Vec3 y, Vec3 z, Vec3 origin) {
  Rigid out;
  out.r = {x.x, y.x, z.x, x.y, y.y, z.y, x.z, y.z, z.z};
  out.t = origin;
  return out;
}

// Rotation about the (downward) y axis: local z -> (sin yaw, 0, cos yaw), x -> (cos, 0, -sin).
inline Rigid yaw_pose(Vec3 origin, double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  return rigid_from_axes({c, 0, -s}, {0, 1, 0}, {s, 0, c}, origin);
}

inline Rigid translation(Vec3 t) {
  Rigid out;
  out.t = t;
  return out;
}

// ------------------------------------------------------------------------------------------
// Deterministic random numbers (splitmix64).

inline uint64_t mix64(uint64_t z) {
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

class Rng {
 public:
  explicit Rng(uint64_t seed) : state_(seed) {}
  uint64_t next_u64() { return mix64(state_ += 0x9e3779b97f4a7c15ull); }
  uint32_t next_u32() { return static_cast<uint32_t>(next_u64() >> 32); }
  // Uniform in [0, 1).
  double uniform() { return static_cast<double>(next_u64() >> 11) * 0x1.0p-53; }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Uniform integer in [lo, hi].
  int uniform_int(int lo, int hi) {
    return lo + static_cast<int>(next_u64() % static_cast<uint64_t>(hi - lo + 1));
  }
  bool chance(double p) { return uniform() < p; }

 private:
  uint64_t state_;
};

}  // namespace fd::data::scene
