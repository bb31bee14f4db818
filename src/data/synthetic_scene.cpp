// Scene generation and ray casting of the synthetic datasets (see fusiondepth/data/synthetic.h).
//
// Everything is defined in a "scene" frame (y down; for the driving preset the street frame, in
// which the street centreline runs along +z). The KITTI world frame is `world_from_scene` times
// it (driving: chosen so that world_from_cam0(0) is the identity).
//
// Rendering: per view the primitives (yaw-oriented boxes, spheres) near the camera are
// transformed into the view frame, culled (behind the camera, beyond the far limit, off screen)
// and binned into 16x16-pixel tiles (cameras) or 1-degree azimuth sectors (velodyne); each bin's
// list is sorted by a lower bound of the hit distance so that a ray stops testing as soon as the
// remaining primitives cannot be nearer than its current hit. The ground is an analytic plane.
//
// Textures are functions of surface coordinates in the scene frame (ground) or in the object's
// own frame (boxes, spheres), so every view sees the same surface. Their octaves fade out when
// their wavelength approaches the pixel footprint (anti-aliasing that keeps views consistent).
// Lighting is Lambertian (one directional light plus ambient) on the surface normal, hence
// view-independent.

#include <algorithm>
#include <array>
#include <cctype>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "fusiondepth/core/check.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::data {
namespace {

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
  Rigid inverse() const {
    Rigid out;
    out.r = {r[0], r[3], r[6], r[1], r[4], r[7], r[2], r[5], r[8]};
    out.t = -1.0 * out.rotate(t);
    return out;
  }
  Mat4d mat4() const {
    return {r[0], r[1], r[2], t.x, r[3], r[4], r[5], t.y, r[6], r[7], r[8], t.z, 0, 0, 0, 1};
  }
};

Rigid operator*(const Rigid& a, const Rigid& b) {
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

Rigid rigid_from_mat4(const Mat4d& m) {
  Rigid out;
  out.r = {m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]};
  out.t = {m[3], m[7], m[11]};
  return out;
}

// Pose whose columns (the frame's axes in the parent frame) are x, y, z, with the given origin.
Rigid rigid_from_axes(Vec3 x, Vec3 y, Vec3 z, Vec3 origin) {
  Rigid out;
  out.r = {x.x, y.x, z.x, x.y, y.y, z.y, x.z, y.z, z.z};
  out.t = origin;
  return out;
}

// Rotation about the (downward) y axis: local z -> (sin yaw, 0, cos yaw), x -> (cos, 0, -sin).
Rigid yaw_pose(Vec3 origin, double yaw) {
  const double c = std::cos(yaw), s = std::sin(yaw);
  return rigid_from_axes({c, 0, -s}, {0, 1, 0}, {s, 0, c}, origin);
}

Rigid translation(Vec3 t) {
  Rigid out;
  out.t = t;
  return out;
}

// ------------------------------------------------------------------------------------------
// Deterministic random numbers (splitmix64) and hash-based value noise.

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

// floor(x) for |x| < 2^24 (truncation of a positive number; cheaper than floor on baseline x86-64).
inline int fast_floor(double x) {
  constexpr int kOffset = 1 << 24;
  return static_cast<int>(x + kOffset) - kOffset;
}
inline float clamp01(float x) { return x < 0.f ? 0.f : (x > 1.f ? 1.f : x); }

inline uint32_t hash2(int32_t x, int32_t y, uint32_t seed) {
  uint32_t h = seed ^ (static_cast<uint32_t>(x) * 0x27d4eb2du);
  h ^= h >> 15;
  h *= 0x85ebca6bu;
  h ^= static_cast<uint32_t>(y) * 0x165667b1u;
  h ^= h >> 13;
  h *= 0xc2b2ae35u;
  h ^= h >> 16;
  return h;
}
// Uniform in [0, 1) at a lattice point.
inline float lattice2(int32_t x, int32_t y, uint32_t seed) {
  return static_cast<float>(hash2(x, y, seed) >> 8) * (1.0f / 16777216.0f);
}

// Lattice values of the 2D value noise: a fixed 256 x 256 table of uniform [0, 1) values (the
// same on every run), indexed with a per-seed offset. Much faster than hashing every corner.
constexpr int kNoiseBits = 8;
constexpr int kNoiseSize = 1 << kNoiseBits;
constexpr int kNoiseMask = kNoiseSize - 1;

const float* noise_table() {
  static const std::vector<float> table = [] {
    std::vector<float> values(static_cast<size_t>(kNoiseSize) * kNoiseSize);
    for (int y = 0; y < kNoiseSize; ++y) {
      for (int x = 0; x < kNoiseSize; ++x) values[y * kNoiseSize + x] = lattice2(x, y, 0x2545f491u);
    }
    return values;
  }();
  return table.data();
}

// Smoothly interpolated lattice noise in [0, 1]; x, y in lattice units. Periodic with 256
// lattice cells; the seed shifts the pattern. (Forced inline: it is the innermost hot loop.)
#if defined(__GNUC__)
#define FD_ALWAYS_INLINE inline __attribute__((always_inline))
#else
#define FD_ALWAYS_INLINE inline
#endif
FD_ALWAYS_INLINE float value_noise2(const float* table, double x, double y, uint32_t seed) {
  const int ix = fast_floor(x), iy = fast_floor(y);
  float tx = static_cast<float>(x - ix), ty = static_cast<float>(y - iy);
  tx = tx * tx * (3.f - 2.f * tx);
  ty = ty * ty * (3.f - 2.f * ty);
  const int x0 = (ix + static_cast<int>(seed)) & kNoiseMask, x1 = (x0 + 1) & kNoiseMask;
  const int y0 = (iy + static_cast<int>(seed >> kNoiseBits)) & kNoiseMask,
            y1 = (y0 + 1) & kNoiseMask;
  const float* row0 = table + (y0 << kNoiseBits);
  const float* row1 = table + (y1 << kNoiseBits);
  const float a = row0[x0], b = row0[x1], c = row1[x0], d = row1[x1];
  return a + (b - a) * tx + (c - a) * ty + (a - b - c + d) * tx * ty;
}

// 3D value noise from the 2D table: each z slice uses a shifted copy of the table.
FD_ALWAYS_INLINE float value_noise3(const float* table, double x, double y, double z,
                                    uint32_t seed) {
  const int ix = fast_floor(x), iy = fast_floor(y), iz = fast_floor(z);
  float tx = static_cast<float>(x - ix), ty = static_cast<float>(y - iy),
        tz = static_cast<float>(z - iz);
  tx = tx * tx * (3.f - 2.f * tx);
  ty = ty * ty * (3.f - 2.f * ty);
  tz = tz * tz * (3.f - 2.f * tz);
  float layer[2];
  for (int k = 0; k < 2; ++k) {
    const int sz = iz + k;
    const int x0 = (ix + static_cast<int>(seed) + 37 * sz) & kNoiseMask, x1 = (x0 + 1) & kNoiseMask;
    const int y0 = (iy + static_cast<int>(seed >> kNoiseBits) + 91 * sz) & kNoiseMask,
              y1 = (y0 + 1) & kNoiseMask;
    const float* row0 = table + (y0 << kNoiseBits);
    const float* row1 = table + (y1 << kNoiseBits);
    const float a = row0[x0], b = row0[x1], c = row1[x0], d = row1[x1];
    layer[k] = a + (b - a) * tx + (c - a) * ty + (a - b - c + d) * tx * ty;
  }
  return layer[0] + (layer[1] - layer[0]) * tz;
}

// Weight of a pattern of the given wavelength (metres) when sampled with filter footprint fp
// (metres): 1 when wavelength >= 4 fp, 0 when <= 2 fp.
inline float lod_weight(float wavelength, float fp) {
  return clamp01(wavelength / (2.f * fp) - 1.f);
}

constexpr float kOctaveGain = 0.6f;
constexpr double kLacunarity = 2.5;  // wavelength ratio of successive octaves

// Fractal sum of value noise, zero mean, within [-1, 1] (typical std ~0.25). `wavelength` is
// that of the first octave (metres); each octave divides it by kLacunarity. Octaves too fine for
// the footprint fade out (their mean, 0, remains).
float fbm2(double x, double y, double wavelength, int octaves, float fp, uint32_t seed) {
  static const float* const table = noise_table();
  float sum = 0.f, amp = 1.f, total = 0.f;
  double inv = 1.0 / wavelength;
  // lod_weight(lambda, fp) = lambda / (2 fp) - 1, clamped.
  float w_scale = static_cast<float>(wavelength) * (0.5f / fp);
  for (int o = 0; o < octaves; ++o) {
    total += amp;
    const float w = std::min(1.f, w_scale - 1.f);
    if (w > 0.f) {
      sum += amp * w *
             (value_noise2(table, x * inv + 0.37 * o, y * inv - 0.61 * o, seed + 0x9e3779b9u * o) -
              0.5f);
    }
    inv *= kLacunarity;
    w_scale *= 1.f / static_cast<float>(kLacunarity);
    amp *= kOctaveGain;
  }
  return 2.f * sum / total;
}

float fbm3(Vec3 p, double wavelength, int octaves, float fp, uint32_t seed) {
  static const float* const table = noise_table();
  float sum = 0.f, amp = 1.f, total = 0.f;
  double inv = 1.0 / wavelength;
  float lambda = static_cast<float>(wavelength);
  for (int o = 0; o < octaves; ++o) {
    total += amp;
    const float w = lod_weight(lambda, fp);
    if (w > 0.f) {
      sum += amp * w *
             (value_noise3(table, p.x * inv + 0.37 * o, p.y * inv, p.z * inv - 0.61 * o,
                           seed + 0x632be5abu * o) -
              0.5f);
    }
    inv *= kLacunarity;
    lambda *= 1.f / static_cast<float>(kLacunarity);
    amp *= kOctaveGain;
  }
  return 2.f * sum / total;
}

// Fraction of the box filter [x - fp/2, x + fp/2] that lies inside [lo, hi].
inline float box_coverage(float x, float lo, float hi, float fp) {
  const float a = std::max(x - 0.5f * fp, lo), b = std::min(x + 0.5f * fp, hi);
  return b > a ? std::min(1.f, (b - a) / fp) : 0.f;
}

// Square wave (+1 on [0, half), -1 on [half, 2 half), period 2 half) filtered with a box of
// width fp: the exact filtered value, via its integral (a triangle wave).
inline float filtered_square(double x, double half, float fp) {
  auto integral = [half](double t) {
    const double period = 2.0 * half;
    const double m = t - period * std::floor(t / period);
    return m < half ? m : period - m;
  };
  if (fp >= 2.0 * half) return 0.f;
  const double f = fp;
  return static_cast<float>((integral(x + 0.5 * f) - integral(x - 0.5 * f)) / f);
}

struct Rgb {
  float r = 0, g = 0, b = 0;
};
inline Rgb operator+(Rgb a, Rgb b) { return {a.r + b.r, a.g + b.g, a.b + b.b}; }
inline Rgb operator*(float s, Rgb a) { return {s * a.r, s * a.g, s * a.b}; }
inline Rgb mix(Rgb a, Rgb b, float t) {
  return {a.r + (b.r - a.r) * t, a.g + (b.g - a.g) * t, a.b + (b.b - a.b) * t};
}
inline Rgb grey(float v) { return {v, v, v}; }

// ------------------------------------------------------------------------------------------
// Scene description.

enum class Style : uint8_t {
  kFacade,     // walls with windows; p = {floor height, window spacing, window w, window h}
  kPlainWall,  // nearly uniform wall; p[0] = fine grain amplitude (SceneConfig::low_texture_grain)
  kCarBody,    // p = {moving (1) or parked (0)}
  kCarCabin,
  kTruck,      // uniform colour; p[0] as kPlainWall
  kPole,
  kChecker,  // indoor; p[0] = cell size (m)
  kStripes,  // indoor; p[0] = stripe width (m)
  kMarble,   // indoor; p[0] = first noise wavelength (m)
  kBackdrop  // indoor walls
};

struct Appearance {
  Style style = Style::kPlainWall;
  SyntheticLabel label = SyntheticLabel::kSky;
  Rgb a, b;                     // main and secondary colour (albedo)
  std::array<float, 4> p = {};  // style parameters
  uint32_t seed = 0;
  float reflectance = 0.5f;  // velodyne intensity, [0,1]
};

// Yaw-oriented box. Face index: 0 +x, 1 -x, 2 +y, 3 -y (top, y is down), 4 +z, 5 -z.
struct Box {
  Rigid scene_from_box;
  Vec3 half;  // half extents (m)
  Appearance app;
  std::array<float, 6> shade = {};  // Lambertian factor per face
  double key = 0;                   // along-street coordinate of the centre (sorting key)
  double reach = 0;                 // |half|
};

struct Sphere {
  Vec3 centre;  // scene frame
  double radius = 0;
  Appearance app;
};

// An independently moving car (driving preset).
struct Mover {
  bool oncoming = false;
  double rel0 = 0;     // along-street offset from the ego at frame 0 (m)
  double speed = 0;    // oncoming: m/frame towards -z; ahead: m/frame faster than the ego
  double lateral = 0;  // lane centre (m, + = right)
  double length = 4.3, width = 1.8, cabin_height = 0.5;
  Appearance body, cabin;
};

// Street layout (driving), lateral distances from the centreline in metres.
constexpr double kLane = 1.75;         // ego lane centre (+), oncoming lane centre (-)
constexpr double kEdgeLineIn = 3.325;  // edge line [in, out]
constexpr double kEdgeLineOut = 3.475;
constexpr double kKerb = 5.2;          // road | kerb
constexpr double kKerbOut = 5.45;      // kerb | sidewalk paving
constexpr double kSidewalkOut = 8.5;   // facades start here (plus setback)
constexpr double kParkedCar = 4.3;     // parked car centre
constexpr double kParkedTruck = 4.55;  // parked truck centre
constexpr double kPoleLateral = 6.0;
constexpr double kCurveStep = 0.25;          // m, centreline table spacing
constexpr double kCameraFar = 150.0;         // m, objects beyond are culled for cameras
constexpr double kDrivingGroundFar = 200.0;  // m, ground hits beyond count as sky
constexpr double kIndoorGroundFar = 20.0;
constexpr double kIndoorFloorY = 0.25;                 // floor plane (scene y, down)
constexpr double kNear = 0.05;                         // m, camera near plane for culling
constexpr float kFogStart = 120.f, kFogLength = 80.f;  // m (z-depth), fade to the horizon
constexpr int kTile = 16;                              // px
constexpr int kSectors = 360;                          // velodyne azimuth bins
// Filter footprint of one sub-sample as a fraction of the pixel footprint (2x2 supersampling).
constexpr float kSampleFootprint = 0.5f;

}  // namespace

struct SyntheticScene::Model {
  SceneConfig config;
  bool driving = true;
  SyntheticIntrinsics K;
  Rigid world_from_scene;
  std::vector<Rigid> scene_from_cam0;  // per frame
  std::vector<double> view_key;        // per frame: along-street position of the ego (m)

  // Driving street: centreline x_c(z) = amp * sin(2 pi z / period + phase), tabulated.
  double amp = 0, period = 150, phase = 0;
  double curve_z0 = 0;
  std::vector<float> curve_x, curve_inv_norm;  // x_c and 1/sqrt(1 + x_c'^2)
  Rgb asphalt, paving;
  uint32_t ground_seed = 0;

  std::vector<Box> boxes;  // static, sorted by key
  double max_reach = 0;
  std::vector<Sphere> spheres;
  std::vector<Mover> movers;

  Vec3 light;  // unit vector towards the light (scene frame)
  float ambient = 0.55f, diffuse = 0.5f;
  float ground_shade = 1.f;
  double ground_y = kSyntheticCameraHeight;
  double ground_far = kDrivingGroundFar;

  // Analytic centreline.
  double centre_x(double z) const { return amp * std::sin(2 * kPi * z / period + phase); }
  double centre_slope(double z) const {
    return amp * 2 * kPi / period * std::cos(2 * kPi * z / period + phase);
  }
  // Street frame at along-position z, lateral offset (+ right) and height y: x = right normal,
  // y = down, z = tangent.
  Rigid street_pose(double z, double lateral, double y) const {
    const double s = centre_slope(z);
    const double inv = 1.0 / std::sqrt(1.0 + s * s);
    const Vec3 t{s * inv, 0, inv}, n{inv, 0, -s * inv};
    const Vec3 origin{centre_x(z) + lateral * n.x, y, z + lateral * n.z};
    return rigid_from_axes(n, {0, 1, 0}, t, origin);
  }
  // Lateral distance of the scene point (x, z) from the centreline (first order), + = right.
  double lateral(double x, double z) const {
    double f = (z - curve_z0) / kCurveStep;
    const int last = static_cast<int>(curve_x.size()) - 2;
    int i = fast_floor(f);
    i = std::min(std::max(i, 0), last);
    const float w = static_cast<float>(std::min(std::max(f - i, 0.0), 1.0));
    const double cx = curve_x[i] + (curve_x[i + 1] - curve_x[i]) * w;
    const double inv = curve_inv_norm[i] + (curve_inv_norm[i + 1] - curve_inv_norm[i]) * w;
    return (x - cx) * inv;
  }

  std::array<float, 6> face_shades(const Rigid& scene_from_box) const {
    std::array<float, 6> out;
    for (int f = 0; f < 6; ++f) {
      Vec3 n;
      const double s = (f % 2 == 0) ? 1.0 : -1.0;
      if (f / 2 == 0) n = {s, 0, 0};
      if (f / 2 == 1) n = {0, s, 0};
      if (f / 2 == 2) n = {0, 0, s};
      const double l = dot(scene_from_box.rotate(n), light);
      out[f] = ambient + diffuse * static_cast<float>(std::max(0.0, l));
    }
    return out;
  }
  Box make_box(const Rigid& pose, Vec3 half, const Appearance& app, double key) const {
    Box box;
    box.scene_from_box = pose;
    box.half = half;
    box.app = app;
    box.shade = face_shades(pose);
    box.key = key;
    box.reach = norm(half);
    return box;
  }

  // Boxes of the moving cars at `frame` (body and cabin of each).
  void moving_boxes(int frame, std::vector<Box>& out) const;
  // Static boxes whose centre's along-position lies within [lo, hi] (plus their reach), and the
  // moving ones, as pointers into `boxes` or `moving` (which must outlive the result).
  void gather(int frame, double lo, double hi, std::vector<Box>& moving,
              std::vector<const Box*>& out) const;
};

namespace {

using Model = SyntheticScene::Model;

// ------------------------------------------------------------------------------------------
// Textures. fp: filter footprint of the sample on the surface (metres).

Rgb sky_colour(double up) {  // up: sine of the ray's elevation
  const Rgb horizon{0.80f, 0.85f, 0.91f}, zenith{0.36f, 0.54f, 0.84f};
  return mix(horizon, zenith, clamp01(static_cast<float>(up) * 3.f));
}
const Rgb kHorizon{0.80f, 0.85f, 0.91f};

// Driving ground at scene point (x, z). Sets the label and the velodyne reflectance.
Rgb street_albedo(const Model& m, double x, double z, float fp, SyntheticLabel* label,
                  float* reflectance) {
  const double l = m.lateral(x, z);
  const double al = std::fabs(l);
  const uint32_t seed = m.ground_seed;
  if (al < kKerb) {
    *label = SyntheticLabel::kRoad;
    // Asphalt: fine multi-octave noise plus large patches; the parking strip is a bit lighter.
    float tone = 1.f + 0.55f * fbm2(x, z, 3.2, 5, fp, seed);
    if (al > kEdgeLineOut) tone *= 1.08f;
    Rgb c = tone * m.asphalt;
    // Markings: dashed centre line (3 m of every 9 m) and solid edge lines.
    const float dash_z = static_cast<float>(z - 9.0 * std::floor(z / 9.0));
    float paint = box_coverage(static_cast<float>(l), -0.06f, 0.06f, fp) *
                  std::max(box_coverage(dash_z, 0.f, 3.f, fp), box_coverage(dash_z, 9.f, 12.f, fp));
    paint = std::max(paint, box_coverage(static_cast<float>(al), static_cast<float>(kEdgeLineIn),
                                         static_cast<float>(kEdgeLineOut), fp));
    *reflectance = 0.15f + 0.7f * paint;
    if (paint > 0.f) {
      const Rgb white =
          (0.86f + 0.08f * fbm2(x, z, 0.5, 2, fp, seed ^ 0x77u)) * Rgb{1.f, 1.f, 0.97f};
      c = mix(c, white, paint);
    }
    return c;
  }
  *label = SyntheticLabel::kSidewalk;
  *reflectance = 0.3f;
  if (al < kKerbOut) {  // kerb stones, 1 m long
    const int block = fast_floor(z);
    const float tone = 0.62f + 0.08f * (lattice2(block, l > 0 ? 1 : -1, seed ^ 0x99u) - 0.5f) *
                                   lod_weight(1.f, fp);
    return (tone * (1.f + 0.3f * fbm2(x, z, 0.4, 3, fp, seed ^ 0x5u))) * Rgb{1.f, 1.f, 1.f};
  }
  // Paving slabs of 0.6 m along the street with grout lines.
  constexpr double kSlab = 0.6;
  const double a = al - kKerbOut;
  const int ia = fast_floor(a / kSlab), iz = fast_floor(z / kSlab);
  const float slab = (lattice2(ia * (l > 0 ? 1 : -1), iz, seed ^ 0xabcu) - 0.5f) *
                     lod_weight(static_cast<float>(kSlab), fp);
  Rgb c = (1.f + 0.25f * slab + 0.35f * fbm2(x, z, 0.8, 3, fp, seed ^ 0xdefu)) * m.paving;
  const float da = static_cast<float>(a - ia * kSlab), dz = static_cast<float>(z - iz * kSlab);
  const float dist_a = std::min(da, static_cast<float>(kSlab) - da);
  const float dist_z = std::min(dz, static_cast<float>(kSlab) - dz);
  const float grout = std::max(box_coverage(dist_a, -0.015f, 0.015f, fp),
                               box_coverage(dist_z, -0.015f, 0.015f, fp));
  return mix(c, 0.55f * m.paving, grout);
}

Rgb floor_albedo(const Model& m, double x, double z, float fp) {
  // Indoor floor: 0.3 m tiles in two tones with fine grain.
  const float check = filtered_square(x, 0.3, fp) * filtered_square(z, 0.3, fp);
  Rgb c = mix(m.asphalt, m.paving, 0.5f + 0.5f * check);
  return (1.f + 0.5f * fbm2(x, z, 0.12, 3, fp, m.ground_seed)) * c;
}

// Face coordinates (u, v) in metres of a box-local point p on face `face`:
// x faces: (along z, height above the bottom), z faces: (along x, height), y faces: (x, z).
inline void face_coords(const Box& box, int face, const float p[3], float* u, float* v) {
  const float hx = static_cast<float>(box.half.x), hy = static_cast<float>(box.half.y),
              hz = static_cast<float>(box.half.z);
  switch (face / 2) {
    case 0:
      *u = p[2] + hz;
      *v = hy - p[1];
      break;
    case 2:
      *u = p[0] + hx;
      *v = hy - p[1];
      break;
    default:
      *u = p[0] + hx;
      *v = p[2] + hz;
      break;
  }
}

Rgb facade_albedo(const Box& box, int face, float u, float v, float fp) {
  const Appearance& app = box.app;
  const uint32_t seed = app.seed;
  // Wall: plaster noise, or stone blocks (0.9 x 0.45 m, staggered) with mortar.
  Rgb wall = (1.f + 0.5f * fbm2(u, v, 1.5, 4, fp, seed)) * app.a;
  if (seed & 1u) {
    constexpr float kW = 0.9f, kH = 0.45f;
    const int row = fast_floor(v / kH);
    const float shifted = u + ((row & 1) ? 0.5f * kW : 0.f);
    const int col = fast_floor(shifted / kW);
    const float tone = (lattice2(col, row, seed ^ 0x51u) - 0.5f) * lod_weight(kH, fp);
    wall = (1.f + 0.3f * tone) * wall;
    const float dv = v - row * kH, du = shifted - col * kW;
    const float mortar = std::max(box_coverage(std::min(dv, kH - dv), -0.02f, 0.02f, fp),
                                  box_coverage(std::min(du, kW - du), -0.02f, 0.02f, fp));
    wall = mix(wall, 0.7f * app.a, mortar);
  }
  if (face / 2 == 1) return 0.8f * wall;  // roof / underside
  if (face / 2 == 2) return wall;         // side walls (seen in gaps): no windows
  const float floor_h = app.p[0], spacing = app.p[1], win_w = app.p[2], win_h = app.p[3];
  const float length = 2.f * static_cast<float>(box.half.z);
  const float height = 2.f * static_cast<float>(box.half.y);
  const int floor = fast_floor(v / floor_h);
  const int col = fast_floor(u / spacing);
  if (floor < 0 || (floor + 1) * floor_h > height - 0.3f || col < 0 || col * spacing < 0.3f ||
      (col + 1) * spacing > length - 0.3f) {
    return wall;
  }
  const float hin = v - floor * floor_h;
  const float ain = u - (col + 0.5f) * spacing;
  const float sill = floor == 0 ? 0.5f : 0.9f;
  const float top = floor == 0 ? floor_h - 0.5f : sill + win_h;
  const float half_w =
      floor == 0 ? std::min(0.5f * spacing - 0.25f, 0.5f * win_w + 0.4f) : 0.5f * win_w;
  constexpr float kTrim = 0.09f;
  const float trim = box_coverage(ain, -half_w - kTrim, half_w + kTrim, fp) *
                     box_coverage(hin, sill - kTrim, top + kTrim, fp);
  if (trim <= 0.f) return wall;
  const float glass = box_coverage(ain, -half_w, half_w, fp) * box_coverage(hin, sill, top, fp);
  Rgb c = mix(wall, app.b, trim);
  if (glass > 0.f) {
    const float tone = 0.12f * (lattice2(col, floor, seed ^ 0x3u) - 0.5f) * lod_weight(spacing, fp);
    Rgb pane = (1.f + 0.7f * fbm2(u, v, 1.2, 2, fp, seed ^ 0x7u) + tone) * Rgb{0.13f, 0.15f, 0.19f};
    const float mullion = std::max(box_coverage(ain, -0.03f, 0.03f, fp),
                                   box_coverage(hin, sill + 0.62f * (top - sill) - 0.03f,
                                                sill + 0.62f * (top - sill) + 0.03f, fp));
    pane = mix(pane, app.b, mullion);
    c = mix(c, pane, glass);
  }
  return c;
}

Rgb car_body_albedo(const Box& box, int face, const float p[3], float u, float v, float fp) {
  const Appearance& app = box.app;
  const bool moving = app.p[0] > 0.5f;
  Rgb paint;
  if (moving) {
    // Diagonal two-tone stripes (band-limited) plus noise: a strongly textured moving object.
    const float stripe = filtered_square(u + 0.5f * v + p[1], 0.3, fp);
    paint = (1.f + 0.35f * fbm2(u, v + p[0], 0.5, 3, fp, app.seed)) *
            mix(app.a, app.b, 0.5f + 0.5f * stripe);
  } else {
    paint = (1.f + 0.3f * fbm2(u + p[0], v + p[2], 0.6, 3, fp, app.seed)) * app.a;
  }
  if (face / 2 == 1) return paint;  // hood / underside
  const float hx = static_cast<float>(box.half.x);
  const float length = 2.f * static_cast<float>(box.half.z);
  const float height = 2.f * static_cast<float>(box.half.y);
  Rgb c = paint;
  if (face / 2 == 0) {
    // Sides: dark sill band, door lines, wheels (centres 0.12 m above the body's bottom).
    c = mix(c, grey(0.08f), box_coverage(v, -1.f, 0.16f, fp));
    const float door = std::max(box_coverage(u, 0.45f * length - 0.01f, 0.45f * length + 0.01f, fp),
                                box_coverage(u, 0.7f * length - 0.01f, 0.7f * length + 0.01f, fp));
    c = mix(c, 0.4f * paint, door);
    for (const float wheel_u : {0.8f, length - 0.8f}) {
      const float du = u - wheel_u, dv = v - 0.12f;
      const float r = std::sqrt(du * du + dv * dv);
      const float tyre = box_coverage(r, -1.f, 0.32f, fp);
      if (tyre > 0.f) {
        const float hub = box_coverage(r, -1.f, 0.14f, fp);
        c = mix(c, mix(grey(0.05f), grey(0.55f), hub), tyre);
      }
    }
    return c;
  }
  // Front (+z) / back (-z): lights and number plate.
  const float ax = std::fabs(p[0]);
  const float light = box_coverage(ax, hx - 0.38f, hx - 0.08f, fp) *
                      box_coverage(v, height - 0.3f, height - 0.1f, fp);
  const Rgb lamp = face == 4 ? Rgb{0.92f, 0.9f, 0.78f} : Rgb{0.75f, 0.06f, 0.05f};
  c = mix(c, lamp, light);
  const float plate = box_coverage(p[0], -0.26f, 0.26f, fp) * box_coverage(v, 0.12f, 0.25f, fp);
  return mix(c, grey(0.85f), plate);
}

Rgb car_cabin_albedo(const Box& box, int face, const float p[3], float u, float v, float fp) {
  const Appearance& app = box.app;
  const Rgb paint = (1.f + 0.3f * fbm2(u + p[0], v + p[2], 0.6, 3, fp, app.seed ^ 0x9u)) * app.a;
  if (face / 2 == 1) return paint;  // roof
  const float hx = static_cast<float>(box.half.x);
  const float length = 2.f * static_cast<float>(box.half.z);
  const float height = 2.f * static_cast<float>(box.half.y);
  float glass;
  if (face / 2 == 0) {
    glass = box_coverage(u, 0.12f, length - 0.12f, fp) *
            box_coverage(v, 0.05f, height - 0.06f, fp) *
            (1.f - box_coverage(u, 0.5f * length - 0.06f, 0.5f * length + 0.06f, fp));
  } else {
    glass =
        box_coverage(p[0], -hx + 0.1f, hx - 0.1f, fp) * box_coverage(v, 0.05f, height - 0.06f, fp);
  }
  const Rgb pane =
      (1.f + 0.8f * fbm2(u, v, 0.9, 3, fp, app.seed ^ 0x21u)) * Rgb{0.09f, 0.11f, 0.14f};
  return mix(paint, pane, glass);
}

// The optional fine grain of the plain walls and trucks (SceneConfig::low_texture_grain, kept in
// their Appearance's p[0]): 0 when off, so that the default scene is unchanged.
inline float grain(const Appearance& app, float u, float v, float fp) {
  return app.p[0] > 0.f ? app.p[0] * fbm2(u, v, 0.3, 3, fp, app.seed ^ 0x6a1u) : 0.f;
}

Rgb box_albedo(const Box& box, int face, const float p[3], float fp) {
  float u, v;
  face_coords(box, face, p, &u, &v);
  const Appearance& app = box.app;
  switch (app.style) {
    case Style::kFacade:
      return facade_albedo(box, face, u, v, fp);
    case Style::kPlainWall:
      return (1.f + 0.04f * fbm2(u, v, 6.0, 2, fp, app.seed) + grain(app, u, v, fp)) * app.a;
    case Style::kTruck: {
      const Rgb c = (1.f + 0.03f * fbm2(u, v, 4.0, 2, fp, app.seed) + grain(app, u, v, fp)) * app.a;
      if (face / 2 == 1) return c;
      return mix(c, grey(0.12f), box_coverage(v, -1.f, 0.3f, fp));
    }
    case Style::kCarBody:
      return car_body_albedo(box, face, p, u, v, fp);
    case Style::kCarCabin:
      return car_cabin_albedo(box, face, p, u, v, fp);
    case Style::kPole:
      return (1.f + 0.4f * fbm2(u, v, 0.5, 4, fp, app.seed)) * app.a;
    case Style::kChecker: {
      const float check = filtered_square(u, app.p[0], fp) * filtered_square(v, app.p[0], fp);
      return (1.f + 0.25f * fbm2(u, v, 0.05, 3, fp, app.seed)) *
             mix(app.a, app.b, 0.5f + 0.5f * check);
    }
    case Style::kStripes: {
      const float stripe = filtered_square(u + 0.3f * v, app.p[0], fp);
      return (1.f + 0.3f * fbm2(u, v, 0.06, 3, fp, app.seed)) *
             mix(app.a, app.b, 0.5f + 0.5f * stripe);
    }
    case Style::kMarble:
    case Style::kBackdrop: {
      const float n = fbm2(u, v, app.p[0], 5, fp, app.seed);
      return (1.f + 0.3f * fbm2(u, v, 0.2 * app.p[0], 2, fp, app.seed ^ 0x44u)) *
             mix(app.a, app.b, clamp01(0.5f + 1.6f * n));
    }
  }
  return app.a;
}

Rgb sphere_albedo(const Sphere& sphere, Vec3 rel, float fp) {
  const Appearance& app = sphere.app;
  const float n = fbm3(rel, app.p[0], 4, fp, app.seed);
  return mix(app.a, app.b, clamp01(0.5f + 1.8f * n));
}

// ------------------------------------------------------------------------------------------
// Views: primitives prepared in a view frame and binned.

struct Prim {
  float r[9];   // box: box_from_view rotation (row-major)
  float o[3];   // box: view origin in the box frame; sphere: centre in the view frame
  float h[3];   // box: half extents; sphere: h[0] = radius
  float min_t;  // lower bound of the hit parameter t of any ray of this view
  bool sphere;
  const Box* box;
  const Sphere* sph;
};

struct View {
  Rigid scene_from_view;
  float n[3];        // ground normal (scene +y, down) in the view frame
  float h;           // ground: n . p = h
  float ground_far;  // t beyond which ground hits are ignored
  std::vector<Prim> prims;
  std::vector<uint32_t> bin_start;  // CSR: bin b holds items [bin_start[b], bin_start[b+1])
  std::vector<uint32_t> items;
};

struct Hit {
  float t = kInf;
  int prim = -1;  // index into prims, kGround, or kNone
  int face = 0;
};
constexpr int kNone = -1, kGround = -2;

// Nearest hit of the ray t * d (origin at the view origin) among the ground and the bin's items.
inline Hit intersect(const View& view, const uint32_t* begin, const uint32_t* end,
                     const float d[3]) {
  Hit hit;
  const float nd = view.n[0] * d[0] + view.n[1] * d[1] + view.n[2] * d[2];
  if (nd > 1e-6f) {
    const float t = view.h / nd;
    if (t > 0.f && t < view.ground_far) {
      hit.t = t;
      hit.prim = kGround;
    }
  }
  for (const uint32_t* it = begin; it != end; ++it) {
    const Prim& p = view.prims[*it];
    if (p.min_t >= hit.t) break;  // sorted by min_t: nothing further can be nearer
    if (p.sphere) {
      const float b = p.o[0] * d[0] + p.o[1] * d[1] + p.o[2] * d[2];
      const float a = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
      const float c = p.o[0] * p.o[0] + p.o[1] * p.o[1] + p.o[2] * p.o[2] - p.h[0] * p.h[0];
      const float disc = b * b - a * c;
      if (disc < 0.f) continue;
      const float t = (b - std::sqrt(disc)) / a;
      if (t > 1e-4f && t < hit.t) {
        hit.t = t;
        hit.prim = static_cast<int>(*it);
      }
      continue;
    }
    float tn = -kInf, tf = kInf;
    int face = 0;
    bool miss = false;
    for (int k = 0; k < 3; ++k) {
      const float dk = p.r[3 * k] * d[0] + p.r[3 * k + 1] * d[1] + p.r[3 * k + 2] * d[2];
      const float ok = p.o[k], hk = p.h[k];
      if (dk == 0.f) {
        if (ok < -hk || ok > hk) {
          miss = true;
          break;
        }
        continue;
      }
      const float inv = 1.f / dk;
      float t0 = (-hk - ok) * inv, t1 = (hk - ok) * inv;
      int f = 2 * k + 1;  // entering through the -k face when dk > 0
      if (t0 > t1) {
        std::swap(t0, t1);
        f = 2 * k;
      }
      if (t0 > tn) {
        tn = t0;
        face = f;
      }
      tf = std::min(tf, t1);
      if (tn > tf) {
        miss = true;
        break;
      }
    }
    if (miss || tn <= 1e-4f || tn >= hit.t) continue;  // miss, behind, or origin inside
    hit.t = tn;
    hit.prim = static_cast<int>(*it);
    hit.face = face;
  }
  return hit;
}

// Prepares a primitive for a view; returns its 8 bounding corners in the view frame.
Prim prepare_box(const Rigid& box_from_view, const Box& box, std::array<Vec3, 8>* corners) {
  Prim p{};
  for (int i = 0; i < 9; ++i) p.r[i] = static_cast<float>(box_from_view.r[i]);
  p.o[0] = static_cast<float>(box_from_view.t.x);
  p.o[1] = static_cast<float>(box_from_view.t.y);
  p.o[2] = static_cast<float>(box_from_view.t.z);
  p.h[0] = static_cast<float>(box.half.x);
  p.h[1] = static_cast<float>(box.half.y);
  p.h[2] = static_cast<float>(box.half.z);
  p.sphere = false;
  p.box = &box;
  p.sph = nullptr;
  const Rigid view_from_box = box_from_view.inverse();
  for (int i = 0; i < 8; ++i) {
    const Vec3 local{(i & 1) ? box.half.x : -box.half.x, (i & 2) ? box.half.y : -box.half.y,
                     (i & 4) ? box.half.z : -box.half.z};
    (*corners)[i] = view_from_box.apply(local);
  }
  return p;
}

Prim prepare_sphere(const Rigid& view_from_scene, const Sphere& sphere,
                    std::array<Vec3, 8>* corners) {
  Prim p{};
  const Vec3 c = view_from_scene.apply(sphere.centre);
  p.o[0] = static_cast<float>(c.x);
  p.o[1] = static_cast<float>(c.y);
  p.o[2] = static_cast<float>(c.z);
  p.h[0] = static_cast<float>(sphere.radius);
  p.sphere = true;
  p.box = nullptr;
  p.sph = &sphere;
  const double r = sphere.radius;
  for (int i = 0; i < 8; ++i) {
    (*corners)[i] = c + Vec3{(i & 1) ? r : -r, (i & 2) ? r : -r, (i & 4) ? r : -r};
  }
  return p;
}

// Distance from the view origin to the primitive (0 when inside).
double origin_distance(const Prim& p) {
  if (p.sphere) {
    const double c =
        std::sqrt(double(p.o[0]) * p.o[0] + double(p.o[1]) * p.o[1] + double(p.o[2]) * p.o[2]);
    return std::max(0.0, c - p.h[0]);
  }
  double s = 0;
  for (int k = 0; k < 3; ++k) {
    const double e = std::max(0.0, std::fabs(double(p.o[k])) - p.h[k]);
    s += e * e;
  }
  return std::sqrt(s);
}

void set_ground(const Model& m, View* view) {
  // Ground plane y = ground_y (scene) in the view frame: n = R_view_from_scene * (0,1,0).
  const Rigid view_from_scene = view->scene_from_view.inverse();
  const Vec3 n = view_from_scene.rotate({0, 1, 0});
  view->n[0] = static_cast<float>(n.x);
  view->n[1] = static_cast<float>(n.y);
  view->n[2] = static_cast<float>(n.z);
  view->h = static_cast<float>(m.ground_y - view->scene_from_view.t.y);
}

// Builds the CSR bins from per-primitive bin ranges, each bin sorted by (min_t, index).
void build_bins(View* view, int num_bins,
                const std::vector<std::pair<uint32_t, std::vector<int>>>& prim_bins) {
  std::vector<uint32_t> counts(num_bins + 1, 0);
  for (const auto& [index, bins] : prim_bins) {
    for (int b : bins) ++counts[b + 1];
  }
  for (int b = 0; b < num_bins; ++b) counts[b + 1] += counts[b];
  view->bin_start = counts;
  view->items.assign(counts[num_bins], 0);
  std::vector<uint32_t> fill(counts.begin(), counts.end() - 1);
  for (const auto& [index, bins] : prim_bins) {
    for (int b : bins) view->items[fill[b]++] = index;
  }
  const auto& prims = view->prims;
  for (int b = 0; b < num_bins; ++b) {
    std::sort(view->items.begin() + view->bin_start[b],
              view->items.begin() + view->bin_start[b + 1], [&prims](uint32_t i, uint32_t j) {
                if (prims[i].min_t != prims[j].min_t) return prims[i].min_t < prims[j].min_t;
                return i < j;
              });
  }
}

// A camera view: primitives culled against the frustum and binned into kTile x kTile tiles.
View make_camera_view(const Model& m, int frame, const Rigid& scene_from_view,
                      std::vector<Box>& moving) {
  View view;
  view.scene_from_view = scene_from_view;
  view.ground_far = static_cast<float>(m.ground_far);
  set_ground(m, &view);
  const Rigid view_from_scene = scene_from_view.inverse();
  std::vector<const Box*> boxes;
  const double key = m.view_key[frame];
  m.gather(frame, key - 40.0, key + kCameraFar + 10.0, moving, boxes);

  const SyntheticIntrinsics& K = m.K;
  const int tiles_x = (K.width + kTile - 1) / kTile, tiles_y = (K.height + kTile - 1) / kTile;
  std::vector<std::pair<uint32_t, std::vector<int>>> prim_bins;
  auto add = [&](Prim prim, const std::array<Vec3, 8>& corners) {
    if (origin_distance(prim) > kCameraFar) return;
    // Screen rectangle of the hull of the corners clipped at z >= kNear (convex: its vertices are
    // the front corners and the crossings of the 12 edges with the near plane).
    double umin = 1e30, umax = -1e30, vmin = 1e30, vmax = -1e30, zmin = 1e30;
    bool any = false;
    auto point = [&](const Vec3& q) {
      const double u = K.cx + K.fx * q.x / q.z, v = K.cy + K.fy * q.y / q.z;
      umin = std::min(umin, u);
      umax = std::max(umax, u);
      vmin = std::min(vmin, v);
      vmax = std::max(vmax, v);
      zmin = std::min(zmin, q.z);
      any = true;
    };
    for (const Vec3& c : corners) {
      if (c.z >= kNear) point(c);
    }
    for (int bit : {1, 2, 4}) {
      for (int i = 0; i < 8; ++i) {
        if (i & bit) continue;
        const Vec3& a = corners[i];
        const Vec3& b = corners[i | bit];
        if ((a.z >= kNear) != (b.z >= kNear)) {
          const double s = (kNear - a.z) / (b.z - a.z);
          Vec3 q = a + s * (b - a);
          q.z = kNear;
          point(q);
        }
      }
    }
    if (!any) return;
    // 1 px margin covers the +-0.25 px sub-samples and rounding.
    const double lo_u = std::max(umin - 1.0, -1.0), hi_u = std::min(umax + 1.0, double(K.width));
    const double lo_v = std::max(vmin - 1.0, -1.0), hi_v = std::min(vmax + 1.0, double(K.height));
    if (lo_u > hi_u || lo_v > hi_v) return;
    const int tx0 = std::max(0, fast_floor(lo_u / kTile)),
              tx1 = std::min(tiles_x - 1, fast_floor(hi_u / kTile));
    const int ty0 = std::max(0, fast_floor(lo_v / kTile)),
              ty1 = std::min(tiles_y - 1, fast_floor(hi_v / kTile));
    if (tx0 > tx1 || ty0 > ty1) return;
    // Rays have d_z = 1, so t is the z-depth: the smallest z of the clipped hull bounds it.
    prim.min_t = static_cast<float>(std::max(0.0, zmin));
    std::vector<int> bins;
    bins.reserve(static_cast<size_t>((tx1 - tx0 + 1) * (ty1 - ty0 + 1)));
    for (int ty = ty0; ty <= ty1; ++ty) {
      for (int tx = tx0; tx <= tx1; ++tx) bins.push_back(ty * tiles_x + tx);
    }
    prim_bins.emplace_back(static_cast<uint32_t>(view.prims.size()), std::move(bins));
    view.prims.push_back(prim);
  };
  std::array<Vec3, 8> corners;
  for (const Box* box : boxes) {
    const Rigid box_from_view = box->scene_from_box.inverse() * scene_from_view;
    const Prim prim = prepare_box(box_from_view, *box, &corners);
    add(prim, corners);
  }
  for (const Sphere& sphere : m.spheres) {
    const Prim prim = prepare_sphere(view_from_scene, sphere, &corners);
    add(prim, corners);
  }
  build_bins(&view, tiles_x * tiles_y, prim_bins);
  return view;
}

// A velodyne view: primitives within range binned into azimuth sectors (view x forward, y left).
View make_velodyne_view(const Model& m, int frame, const Rigid& scene_from_view,
                        std::vector<Box>& moving) {
  View view;
  view.scene_from_view = scene_from_view;
  view.ground_far = static_cast<float>(kSyntheticVelodyneMaxRange);
  set_ground(m, &view);
  const Rigid view_from_scene = scene_from_view.inverse();
  std::vector<const Box*> boxes;
  const double key = m.view_key[frame];
  m.gather(frame, key - kSyntheticVelodyneMaxRange - 5.0, key + kSyntheticVelodyneMaxRange + 5.0,
           moving, boxes);
  constexpr double kSector = 2 * kPi / kSectors;
  std::vector<std::pair<uint32_t, std::vector<int>>> prim_bins;
  auto add = [&](Prim prim, const std::array<Vec3, 8>& corners, double radius) {
    const double dist = origin_distance(prim);
    if (dist > kSyntheticVelodyneMaxRange) return;
    prim.min_t = static_cast<float>(dist);
    Vec3 c;
    for (const Vec3& q : corners) c = c + 0.125 * q;
    const double dh = std::hypot(c.x, c.y);
    std::vector<int> bins;
    if (dh <= radius + 1e-3) {
      bins.resize(kSectors);
      for (int s = 0; s < kSectors; ++s) bins[s] = s;
    } else {
      // Not containing the vertical axis: the azimuth span of the corners is < pi around c.
      const double ac = std::atan2(c.y, c.x);
      double lo = 0, hi = 0;
      for (const Vec3& q : corners) {
        const double rel = std::atan2(c.x * q.y - c.y * q.x, c.x * q.x + c.y * q.y);
        lo = std::min(lo, rel);
        hi = std::max(hi, rel);
      }
      const int s0 = fast_floor((ac + lo - 1e-3 + kPi) / kSector);
      const int s1 = fast_floor((ac + hi + 1e-3 + kPi) / kSector);
      for (int s = s0; s <= s1; ++s) bins.push_back(((s % kSectors) + kSectors) % kSectors);
    }
    prim_bins.emplace_back(static_cast<uint32_t>(view.prims.size()), std::move(bins));
    view.prims.push_back(prim);
  };
  std::array<Vec3, 8> corners;
  for (const Box* box : boxes) {
    const Rigid box_from_view = box->scene_from_box.inverse() * scene_from_view;
    add(prepare_box(box_from_view, *box, &corners), corners, box->reach);
  }
  for (const Sphere& sphere : m.spheres) {
    add(prepare_sphere(view_from_scene, sphere, &corners), corners, sphere.radius * std::sqrt(3.0));
  }
  build_bins(&view, kSectors, prim_bins);
  return view;
}

// Scene point of the hit t * d.
inline Vec3 hit_point(const View& view, const Hit& hit, const float d[3]) {
  const Vec3 p{double(hit.t) * d[0], double(hit.t) * d[1], double(hit.t) * d[2]};
  return view.scene_from_view.apply(p);
}

SyntheticLabel ground_label(const Model& m, Vec3 q) {
  if (!m.driving) return SyntheticLabel::kBackground;
  return std::fabs(m.lateral(q.x, q.z)) < kKerb ? SyntheticLabel::kRoad : SyntheticLabel::kSidewalk;
}

SyntheticLabel hit_label(const Model& m, const View& view, const Hit& hit, const float d[3]) {
  if (hit.prim == kNone) return SyntheticLabel::kSky;
  if (hit.prim == kGround) return ground_label(m, hit_point(view, hit, d));
  const Prim& p = view.prims[hit.prim];
  return p.sphere ? p.sph->app.label : p.box->app.label;
}

// Colour of a camera ray (d_z = 1 in the view frame). pixel_angle: 1 / fx.
Rgb shade(const Model& m, const View& view, const Hit& hit, const float d[3], float pixel_angle) {
  const float dd = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
  if (hit.prim == kNone) {
    const Vec3 w = view.scene_from_view.rotate({d[0], d[1], d[2]});
    return sky_colour(-w.y / std::sqrt(dd));
  }
  // Footprint of a sub-sample on the surface: t |d| / fx / cos(incidence), cos clamped at 0.25.
  const float len = std::sqrt(dd);
  auto footprint = [&](float cos_dot) {  // cos_dot = |n . d| (unnormalised d)
    return kSampleFootprint * hit.t * dd * pixel_angle / std::max(cos_dot, 0.25f * len);
  };
  Rgb c;
  if (hit.prim == kGround) {
    const float nd = view.n[0] * d[0] + view.n[1] * d[1] + view.n[2] * d[2];
    const Vec3 q = hit_point(view, hit, d);
    const float fp = footprint(nd);
    if (m.driving) {
      SyntheticLabel label;
      float refl;
      c = m.ground_shade * street_albedo(m, q.x, q.z, fp, &label, &refl);
    } else {
      c = m.ground_shade * floor_albedo(m, q.x, q.z, fp);
    }
  } else {
    const Prim& p = view.prims[hit.prim];
    if (p.sphere) {
      const Vec3 rel_view{double(hit.t) * d[0] - p.o[0], double(hit.t) * d[1] - p.o[1],
                          double(hit.t) * d[2] - p.o[2]};
      const Vec3 rel = view.scene_from_view.rotate(rel_view);
      const double r = p.h[0];
      const float cos_dot = static_cast<float>(std::fabs(dot(rel_view, {d[0], d[1], d[2]})) / r);
      const float s =
          m.ambient + m.diffuse * static_cast<float>(std::max(0.0, dot(rel, m.light) / r));
      c = s * sphere_albedo(*p.sph, rel, footprint(cos_dot));
    } else {
      const int k = hit.face / 2;
      const float dk = p.r[3 * k] * d[0] + p.r[3 * k + 1] * d[1] + p.r[3 * k + 2] * d[2];
      float local[3];
      for (int i = 0; i < 3; ++i) {
        local[i] =
            p.o[i] + hit.t * (p.r[3 * i] * d[0] + p.r[3 * i + 1] * d[1] + p.r[3 * i + 2] * d[2]);
      }
      c = p.box->shade[hit.face] * box_albedo(*p.box, hit.face, local, footprint(std::fabs(dk)));
    }
  }
  if (hit.t > kFogStart) c = mix(c, kHorizon, clamp01((hit.t - kFogStart) / kFogLength));
  return c;
}

float hit_reflectance(const Model& m, const View& view, const Hit& hit, const float d[3]) {
  if (hit.prim == kGround) {
    if (!m.driving) return 0.3f;
    const Vec3 q = hit_point(view, hit, d);
    SyntheticLabel label;
    float refl;
    street_albedo(m, q.x, q.z, 0.05f, &label, &refl);
    return refl;
  }
  const Prim& p = view.prims[hit.prim];
  return p.sphere ? p.sph->app.reflectance : p.box->app.reflectance;
}

// ------------------------------------------------------------------------------------------
// Scene generation.

Rgb random_colour(Rng& rng, float lo, float hi, float saturation) {
  const float base = static_cast<float>(rng.uniform(lo, hi));
  Rgb c;
  c.r = base * (1.f + saturation * static_cast<float>(rng.uniform(-1, 1)));
  c.g = base * (1.f + saturation * static_cast<float>(rng.uniform(-1, 1)));
  c.b = base * (1.f + saturation * static_cast<float>(rng.uniform(-1, 1)));
  return c;
}

Rgb car_paint(Rng& rng) {
  static const Rgb kPaints[] = {{0.75f, 0.1f, 0.08f},  {0.1f, 0.2f, 0.6f},   {0.85f, 0.85f, 0.85f},
                                {0.12f, 0.12f, 0.13f}, {0.5f, 0.52f, 0.55f}, {0.1f, 0.4f, 0.2f},
                                {0.8f, 0.6f, 0.1f},    {0.3f, 0.15f, 0.4f}};
  const Rgb c = kPaints[rng.uniform_int(0, 7)];
  return static_cast<float>(rng.uniform(0.85, 1.1)) * c;
}

// Body and cabin boxes of a car of the given length/width on the ground, centred at along
// position z, lateral offset `lateral`, facing +z (or -z when reversed).
void add_car(const Model& m, double z, double lateral, bool reversed, double length, double width,
             double cabin_height, const Appearance& body, const Appearance& cabin,
             std::vector<Box>& out) {
  constexpr double kBottom = 0.22, kBodyHeight = 0.75;
  Rigid pose = m.street_pose(z, lateral, m.ground_y - kBottom - 0.5 * kBodyHeight);
  if (reversed) pose = pose * yaw_pose({0, 0, 0}, kPi);
  out.push_back(m.make_box(pose, {0.5 * width, 0.5 * kBodyHeight, 0.5 * length}, body, z));
  const double cabin_length = 0.55 * length;
  const Rigid cabin_pose =
      pose * translation({0, -0.5 * kBodyHeight - 0.5 * cabin_height, -0.08 * length});
  out.push_back(m.make_box(cabin_pose, {0.5 * width - 0.07, 0.5 * cabin_height, 0.5 * cabin_length},
                           cabin, z));
}

void car_appearance(Rng& rng, bool moving, Appearance* body, Appearance* cabin) {
  body->style = Style::kCarBody;
  body->label = moving ? SyntheticLabel::kMovingCar : SyntheticLabel::kParkedCar;
  body->a = car_paint(rng);
  body->b = moving ? Rgb{0.95f, 0.9f, 0.2f} : body->a;
  if (moving && body->a.r > 0.7f && body->a.g > 0.5f) body->b = {0.1f, 0.15f, 0.5f};
  body->p = {moving ? 1.f : 0.f, 0, 0, 0};
  body->seed = rng.next_u32();
  body->reflectance = 0.6f;
  *cabin = *body;
  cabin->style = Style::kCarCabin;
  cabin->seed = rng.next_u32();
}

void build_driving(Model& m, Rng& rng) {
  const int frames = m.config.frames;
  m.amp = rng.uniform(2.0, 5.0) * (rng.chance(0.5) ? 1.0 : -1.0);
  m.period = rng.uniform(120.0, 200.0);
  m.phase = rng.uniform(0.0, 2 * kPi);
  // Ego speed (m/frame along the street): v0 (1 + 0.1 sin(2 pi f / T + phi)), integrated.
  const double v0 = rng.uniform(0.6, 0.82), speed_period = rng.uniform(60.0, 120.0);
  const double speed_phase = rng.uniform(0.0, 2 * kPi);
  m.view_key.resize(frames);
  for (int f = 0; f < frames; ++f) {
    m.view_key[f] =
        v0 * (f + 0.1 * speed_period / (2 * kPi) *
                      (std::cos(speed_phase) - std::cos(2 * kPi * f / speed_period + speed_phase)));
  }
  const double z_lo = m.view_key.front() - 150.0, z_hi = m.view_key.back() + 200.0;
  m.curve_z0 = z_lo - 40.0;
  const int n = static_cast<int>((z_hi + 40.0 - m.curve_z0) / kCurveStep) + 2;
  m.curve_x.resize(n);
  m.curve_inv_norm.resize(n);
  for (int i = 0; i < n; ++i) {
    const double z = m.curve_z0 + i * kCurveStep, s = m.centre_slope(z);
    m.curve_x[i] = static_cast<float>(m.centre_x(z));
    m.curve_inv_norm[i] = static_cast<float>(1.0 / std::sqrt(1.0 + s * s));
  }
  m.scene_from_cam0.resize(frames);
  for (int f = 0; f < frames; ++f) m.scene_from_cam0[f] = m.street_pose(m.view_key[f], kLane, 0.0);
  m.world_from_scene = m.scene_from_cam0[0].inverse();

  m.light = normalized({-0.35, -0.85, 0.4});
  m.ambient = 0.55f;
  m.diffuse = 0.5f;
  m.ground_y = kSyntheticCameraHeight;
  m.ground_far = kDrivingGroundFar;
  m.ground_shade = m.ambient + m.diffuse * static_cast<float>(std::max(0.0, -m.light.y));
  m.asphalt = random_colour(rng, 0.3f, 0.38f, 0.03f);
  m.paving = random_colour(rng, 0.52f, 0.62f, 0.06f);
  m.ground_seed = rng.next_u32();

  std::vector<Box>& boxes = m.boxes;
  const double road_y = m.ground_y;
  for (const int side : {1, -1}) {
    // Facades: oriented boxes along the street, varied length, height, setback and small gaps.
    for (double z = z_lo; z < z_hi;) {
      if (!rng.chance(0.6)) z += rng.uniform(1.0, 5.0);
      const double length = rng.uniform(8.0, 26.0), depth = rng.uniform(8.0, 14.0);
      const double height = rng.uniform(6.0, 20.0);
      const double setback = rng.chance(0.15) ? rng.uniform(3.0, 8.0) : rng.uniform(0.0, 2.5);
      const bool plain = rng.chance(0.2);
      Appearance app;
      app.seed = rng.next_u32();
      if (plain) {
        app.style = Style::kPlainWall;
        app.label = SyntheticLabel::kPlainWall;
        app.a = random_colour(rng, 0.55f, 0.8f, 0.08f);
        app.p[0] = m.config.low_texture_grain;
        app.reflectance = 0.35f;
      } else {
        app.style = Style::kFacade;
        app.label = SyntheticLabel::kFacade;
        app.a = random_colour(rng, 0.35f, 0.75f, 0.18f);
        app.b = random_colour(rng, 0.2f, 0.9f, 0.1f);
        const float floor_h = static_cast<float>(rng.uniform(2.8, 3.5));
        const float spacing = static_cast<float>(rng.uniform(2.0, 3.6));
        app.p = {floor_h, spacing,
                 static_cast<float>(rng.uniform(0.8, std::min(1.6, spacing - 0.5))),
                 static_cast<float>(rng.uniform(1.1, std::min(1.7, floor_h - 1.2)))};
        app.reflectance = 0.45f;
      }
      const double zc = z + 0.5 * length;
      const Rigid pose =
          m.street_pose(zc, side * (kSidewalkOut + setback + 0.5 * depth), road_y - 0.5 * height);
      boxes.push_back(m.make_box(pose, {0.5 * depth, 0.5 * height, 0.5 * length}, app, zc));
      z += length;
    }
    // Parked cars and trucks in the parking strip.
    for (double z = z_lo + rng.uniform(0.0, 6.0); z < z_hi;) {
      const double r = rng.uniform();
      if (r < 0.12) {
        const double length = rng.uniform(6.5, 10.0), height = rng.uniform(2.8, 3.6);
        constexpr double kBottom = 0.35;
        Appearance app;
        app.style = Style::kTruck;
        app.label = SyntheticLabel::kTruck;
        app.a = random_colour(rng, 0.45f, 0.85f, 0.12f);
        app.seed = rng.next_u32();
        app.p[0] = m.config.low_texture_grain;
        app.reflectance = 0.5f;
        const double zc = z + 0.5 * length;
        const Rigid pose = m.street_pose(zc, side * kParkedTruck, road_y - kBottom - 0.5 * height);
        boxes.push_back(m.make_box(pose, {1.2, 0.5 * height, 0.5 * length}, app, zc));
        z += length + rng.uniform(0.8, 2.5);
      } else if (r < 0.72) {
        const double length = rng.uniform(3.8, 4.8), width = rng.uniform(1.7, 1.85);
        const double cabin_height = rng.uniform(0.45, 0.55);
        Appearance body, cabin;
        car_appearance(rng, false, &body, &cabin);
        add_car(m, z + 0.5 * length, side * kParkedCar, side < 0, length, width, cabin_height, body,
                cabin, boxes);
        z += length + rng.uniform(0.8, 2.5);
      } else {
        z += rng.uniform(3.0, 12.0);
      }
    }
    // Poles on the sidewalk.
    for (double z = z_lo + rng.uniform(0.0, 20.0); z < z_hi; z += rng.uniform(15.0, 35.0)) {
      const double height = rng.uniform(4.5, 7.0);
      Appearance app;
      app.style = Style::kPole;
      app.label = SyntheticLabel::kPole;
      app.a = random_colour(rng, 0.35f, 0.6f, 0.05f);
      app.seed = rng.next_u32();
      app.reflectance = 0.45f;
      const Rigid pose = m.street_pose(z, side * kPoleLateral, road_y - 0.5 * height);
      boxes.push_back(m.make_box(pose, {0.09, 0.5 * height, 0.09}, app, z));
    }
  }
  std::sort(boxes.begin(), boxes.end(), [](const Box& a, const Box& b) { return a.key < b.key; });
  for (const Box& box : boxes) m.max_reach = std::max(m.max_reach, box.reach);

  // Moving cars: 1-3 oncoming in the left lane (recycled 160 m apart, out of view), one ahead in
  // the ego lane, slightly faster than the ego.
  const int oncoming = rng.uniform_int(1, 3);
  const double oncoming_speed = rng.uniform(0.6, 1.1);
  const double first = rng.uniform(20.0, 45.0);
  for (int i = 0; i < oncoming + 1; ++i) {
    Mover mover;
    mover.oncoming = i < oncoming;
    mover.rel0 = mover.oncoming ? first + i * 160.0 / oncoming : rng.uniform(9.0, 14.0);
    mover.speed = mover.oncoming ? oncoming_speed : rng.uniform(0.04, 0.1);
    mover.lateral = mover.oncoming ? -kLane : kLane;
    mover.length = rng.uniform(3.9, 4.7);
    mover.width = rng.uniform(1.7, 1.85);
    mover.cabin_height = rng.uniform(0.45, 0.55);
    car_appearance(rng, true, &mover.body, &mover.cabin);
    m.movers.push_back(mover);
  }
}

void build_indoor(Model& m, Rng& rng) {
  const int frames = m.config.frames;
  // Camera arc (independent of the seed: DTU shares its cameras between scans).
  const Vec3 target{0, 0.08, 0};
  constexpr double kRadius = 1.25;
  m.scene_from_cam0.resize(frames);
  m.view_key.assign(frames, 0.0);
  for (int f = 0; f < frames; ++f) {
    const double s = frames > 1 ? static_cast<double>(f) / (frames - 1) : 0.5;
    const double az = (-40.0 + 80.0 * s) * kDeg;
    const double el = (28.0 + 6.0 * std::sin(2 * kPi * s)) * kDeg;
    const Vec3 pos = target + kRadius * Vec3{std::sin(az) * std::cos(el), -std::sin(el),
                                             -std::cos(az) * std::cos(el)};
    const Vec3 forward = normalized(target - pos);
    const Vec3 right = normalized(cross(forward, {0, -1, 0}));
    const Vec3 down = cross(forward, right);
    m.scene_from_cam0[f] = rigid_from_axes(right, down, forward, pos);
  }
  m.world_from_scene = Rigid{};

  m.light = normalized({-0.4, -0.8, -0.45});
  m.ambient = 0.5f;
  m.diffuse = 0.55f;
  m.ground_y = kIndoorFloorY;
  m.ground_far = kIndoorGroundFar;
  m.ground_shade = m.ambient + m.diffuse * static_cast<float>(std::max(0.0, -m.light.y));
  m.asphalt = random_colour(rng, 0.35f, 0.5f, 0.15f);
  m.paving = random_colour(rng, 0.55f, 0.75f, 0.15f);
  m.ground_seed = rng.next_u32();

  auto vivid = [&rng]() { return random_colour(rng, 0.3f, 0.8f, 0.5f); };
  // Backdrop: back wall and two side walls.
  {
    Appearance app;
    app.style = Style::kBackdrop;
    app.label = SyntheticLabel::kBackground;
    app.a = vivid();
    app.b = vivid();
    app.p[0] = 0.6f;
    app.reflectance = 0.3f;
    const double wall_y = kIndoorFloorY - 1.25;
    app.seed = rng.next_u32();
    m.boxes.push_back(m.make_box(translation({0, wall_y, 1.3}), {3.0, 1.25, 0.05}, app, 0));
    for (const int side : {1, -1}) {
      app.seed = rng.next_u32();
      m.boxes.push_back(
          m.make_box(translation({side * 1.9, wall_y, 0.2}), {0.05, 1.25, 1.15}, app, 0));
    }
  }
  // Objects on the floor within 0.55 m of the centre, not overlapping.
  struct Footprint {
    double x, z, r;
  };
  std::vector<Footprint> placed;
  const int count = rng.uniform_int(4, 7);
  for (int i = 0, tries = 0; i < count && tries < 400; ++tries) {
    const bool sphere = rng.chance(0.35);
    const double size = rng.uniform(0.07, 0.2);
    const double angle = rng.uniform(0.0, 2 * kPi), dist = rng.uniform(0.0, 0.55 - size);
    const double x = dist * std::cos(angle), z = dist * std::sin(angle);
    const double foot = sphere ? size : size * std::sqrt(2.0);
    bool overlap = false;
    for (const Footprint& p : placed) {
      if (std::hypot(p.x - x, p.z - z) < p.r + foot + 0.03) overlap = true;
    }
    if (overlap) continue;
    placed.push_back({x, z, foot});
    Appearance app;
    app.label = SyntheticLabel::kObject;
    app.a = vivid();
    app.b = vivid();
    app.seed = rng.next_u32();
    app.reflectance = 0.6f;
    if (sphere) {
      app.style = Style::kMarble;
      app.p[0] = static_cast<float>(rng.uniform(0.04, 0.08));
      m.spheres.push_back({{x, kIndoorFloorY - size, z}, size, app});
    } else {
      const int style = rng.uniform_int(0, 2);
      app.style = style == 0 ? Style::kChecker : (style == 1 ? Style::kStripes : Style::kMarble);
      app.p[0] = static_cast<float>(style == 2 ? rng.uniform(0.04, 0.1) : rng.uniform(0.015, 0.04));
      const double height = rng.uniform(0.06, 0.25);
      const Rigid pose = yaw_pose({x, kIndoorFloorY - height, z}, rng.uniform(0.0, kPi));
      m.boxes.push_back(m.make_box(pose, {size, height, size}, app, 0));
    }
    ++i;
  }
  for (const Box& box : m.boxes) m.max_reach = std::max(m.max_reach, box.reach);
}

}  // namespace

void SyntheticScene::Model::moving_boxes(int frame, std::vector<Box>& out) const {
  const double ego = view_key[frame];
  for (const Mover& mover : movers) {
    double z;
    if (mover.oncoming) {
      // Constant speed towards -z; recycled 160 m ahead once 40 m behind the ego.
      const double rel = view_key[0] + mover.rel0 - mover.speed * frame - ego;
      const double k = std::ceil((-40.0 - rel) / 160.0);
      z = ego + rel + 160.0 * k;
    } else {
      z = ego + mover.rel0 + mover.speed * frame;
    }
    add_car(*this, z, mover.lateral, mover.oncoming, mover.length, mover.width, mover.cabin_height,
            mover.body, mover.cabin, out);
  }
}

void SyntheticScene::Model::gather(int frame, double lo, double hi, std::vector<Box>& moving,
                                   std::vector<const Box*>& out) const {
  out.clear();
  moving.clear();
  if (!driving) {
    for (const Box& box : boxes) out.push_back(&box);
    return;
  }
  const double margin = max_reach;
  auto first = std::lower_bound(boxes.begin(), boxes.end(), lo - margin,
                                [](const Box& b, double key) { return b.key < key; });
  for (auto it = first; it != boxes.end() && it->key <= hi + margin; ++it) out.push_back(&*it);
  moving_boxes(frame, moving);
  for (const Box& box : moving) out.push_back(&box);
}

// ------------------------------------------------------------------------------------------
// Public API.

SyntheticIntrinsics synthetic_intrinsics(int height, int width) {
  SyntheticIntrinsics K;
  K.fx = K.fy = 0.58 * width;
  K.cx = 0.5 * width;
  K.cy = 0.5 * height;
  K.width = width;
  K.height = height;
  return K;
}

Mat4d synthetic_cam0_from_cam2() { return translation({kSyntheticCam2OffsetX, 0, 0}).mat4(); }

Mat4d synthetic_cam0_from_cam3() { return translation({kSyntheticCam3OffsetX, 0, 0}).mat4(); }

Mat4d synthetic_cam0_from_velodyne() {
  return {0, -1, 0, 0, 0, 0, -1, -0.08, 1, 0, 0, -0.27, 0, 0, 0, 1};
}

void SceneConfig::Check() const {
  FD_CHECK_ARG(preset == "driving" || preset == "indoor", "SceneConfig.preset = '", preset,
               "': must be 'driving' or 'indoor'");
  FD_CHECK_ARG(sequence.size() == 2 && std::isdigit(static_cast<unsigned char>(sequence[0])) &&
                   std::isdigit(static_cast<unsigned char>(sequence[1])),
               "SceneConfig.sequence = '", sequence, "': must be a two-digit id '00'..'99'");
  // The upper bound keeps scene coordinates (<= ~100 km) within the noise lattice's range.
  FD_CHECK_ARG(frames >= 1 && frames <= 100000, "SceneConfig.frames = ", frames,
               ": must be in [1, 100000]");
  FD_CHECK_ARG(height >= 32 && height <= 8192, "SceneConfig.height = ", height,
               ": must be in [32, 8192]");
  FD_CHECK_ARG(width >= 32 && width <= 8192, "SceneConfig.width = ", width,
               ": must be in [32, 8192]");
  FD_CHECK_ARG(low_texture_grain >= 0.f && low_texture_grain <= 1.f, "SceneConfig.low_texture_grain = ",
               low_texture_grain, ": must be in [0, 1]");
  FD_CHECK_ARG(low_texture_grain == 0.f || preset == "driving", "SceneConfig.low_texture_grain = ",
               low_texture_grain, " needs preset 'driving' (preset = '", preset, "')");
}

SyntheticScene::SyntheticScene(const SceneConfig& config) {
  config.Check();
  auto model = std::make_unique<Model>();
  model->config = config;
  model->driving = config.preset == "driving";
  model->K = synthetic_intrinsics(config.height, config.width);
  const uint64_t sequence =
      static_cast<uint64_t>((config.sequence[0] - '0') * 10 + (config.sequence[1] - '0'));
  Rng rng(mix64(mix64(config.seed ^ 0x5f0d5eedull) + sequence * 0x9e3779b97f4a7c15ull +
                (model->driving ? 1u : 2u)));
  if (model->driving) {
    build_driving(*model, rng);
  } else {
    build_indoor(*model, rng);
  }
  model_ = std::move(model);
}

SyntheticScene::~SyntheticScene() = default;
SyntheticScene::SyntheticScene(SyntheticScene&&) noexcept = default;
SyntheticScene& SyntheticScene::operator=(SyntheticScene&&) noexcept = default;

const SceneConfig& SyntheticScene::config() const { return model_->config; }
int SyntheticScene::frames() const { return model_->config.frames; }
const SyntheticIntrinsics& SyntheticScene::intrinsics() const { return model_->K; }

Mat4d SyntheticScene::world_from_cam0(int frame) const {
  FD_CHECK_ARG(frame >= 0 && frame < frames(), "frame ", frame, " out of range [0, ", frames(),
               ")");
  return (model_->world_from_scene * model_->scene_from_cam0[frame]).mat4();
}

Mat4d SyntheticScene::world_from_cam2(int frame) const {
  FD_CHECK_ARG(frame >= 0 && frame < frames(), "frame ", frame, " out of range [0, ", frames(),
               ")");
  return (model_->world_from_scene * model_->scene_from_cam0[frame] *
          rigid_from_mat4(synthetic_cam0_from_cam2()))
      .mat4();
}

SyntheticFrame SyntheticScene::render(int frame, int camera) const {
  FD_CHECK_ARG(frame >= 0 && frame < frames(), "frame ", frame, " out of range [0, ", frames(),
               ")");
  FD_CHECK_ARG(camera == 2 || camera == 3, "camera ", camera, ": the rendered cameras are 2 and 3");
  const Model& m = *model_;
  const SyntheticIntrinsics& K = m.K;
  std::vector<Box> moving;
  const Rigid scene_from_cam =
      m.scene_from_cam0[frame] *
      rigid_from_mat4(camera == 2 ? synthetic_cam0_from_cam2() : synthetic_cam0_from_cam3());
  const View view = make_camera_view(m, frame, scene_from_cam, moving);

  SyntheticFrame out;
  out.height = K.height;
  out.width = K.width;
  const size_t pixels = static_cast<size_t>(K.height) * K.width;
  out.rgb.resize(pixels * 3);
  out.depth.resize(pixels);
  out.label.resize(pixels);
  const float ifx = static_cast<float>(1.0 / K.fx), ify = static_cast<float>(1.0 / K.fy);
  const float cx = static_cast<float>(K.cx), cy = static_cast<float>(K.cy);
  const int tiles_x = (K.width + kTile - 1) / kTile;
  static constexpr float kSub[4][2] = {
      {-0.25f, -0.25f}, {0.25f, -0.25f}, {-0.25f, 0.25f}, {0.25f, 0.25f}};
  for (int v = 0; v < K.height; ++v) {
    for (int u = 0; u < K.width; ++u) {
      const int bin = (v / kTile) * tiles_x + u / kTile;
      const uint32_t* begin = view.items.data() + view.bin_start[bin];
      const uint32_t* end = view.items.data() + view.bin_start[bin + 1];
      const size_t index = static_cast<size_t>(v) * K.width + u;
      const float d[3] = {(u - cx) * ifx, (v - cy) * ify, 1.f};
      const Hit centre = intersect(view, begin, end, d);
      out.depth[index] = centre.prim == kNone ? 0.f : centre.t;
      out.label[index] = static_cast<uint8_t>(hit_label(m, view, centre, d));
      Rgb sum;
      for (const auto& s : kSub) {
        const float ds[3] = {(u + s[0] - cx) * ifx, (v + s[1] - cy) * ify, 1.f};
        const Hit hit = intersect(view, begin, end, ds);
        sum = sum + shade(m, view, hit, ds, ifx);
      }
      out.rgb[index * 3] = clamp01(0.25f * sum.r);
      out.rgb[index * 3 + 1] = clamp01(0.25f * sum.g);
      out.rgb[index * 3 + 2] = clamp01(0.25f * sum.b);
    }
  }
  return out;
}

std::vector<VelodynePoint> SyntheticScene::velodyne(int frame) const {
  FD_CHECK_ARG(frame >= 0 && frame < frames(), "frame ", frame, " out of range [0, ", frames(),
               ")");
  const Model& m = *model_;
  std::vector<Box> moving;
  const Rigid scene_from_velo =
      m.scene_from_cam0[frame] * rigid_from_mat4(synthetic_cam0_from_velodyne());
  const View view = make_velodyne_view(m, frame, scene_from_velo, moving);
  constexpr int kBeams = 64;
  constexpr double kTop = 2.0 * kDeg, kBottom = -24.8 * kDeg;
  const int azimuths = static_cast<int>(std::lround(360.0 / 0.35));
  const double step = 2 * kPi / azimuths;
  std::vector<VelodynePoint> points;
  points.reserve(static_cast<size_t>(kBeams) * azimuths / 2);
  std::vector<float> cos_az(azimuths), sin_az(azimuths);
  std::vector<int> sector(azimuths);
  for (int j = 0; j < azimuths; ++j) {
    const double az = -kPi + (j + 0.5) * step;
    cos_az[j] = static_cast<float>(std::cos(az));
    sin_az[j] = static_cast<float>(std::sin(az));
    sector[j] = std::min(kSectors - 1, fast_floor((az + kPi) / (2 * kPi / kSectors)));
  }
  for (int i = 0; i < kBeams; ++i) {
    const double el = kTop + (kBottom - kTop) * i / (kBeams - 1);
    const float ce = static_cast<float>(std::cos(el)), se = static_cast<float>(std::sin(el));
    for (int j = 0; j < azimuths; ++j) {
      const float d[3] = {ce * cos_az[j], ce * sin_az[j], se};
      const uint32_t* begin = view.items.data() + view.bin_start[sector[j]];
      const uint32_t* end = view.items.data() + view.bin_start[sector[j] + 1];
      const Hit hit = intersect(view, begin, end, d);
      if (hit.prim == kNone || hit.t > kSyntheticVelodyneMaxRange) continue;
      VelodynePoint p;
      p.x = hit.t * d[0];
      p.y = hit.t * d[1];
      p.z = hit.t * d[2];
      p.reflectance = hit_reflectance(m, view, hit, d);
      points.push_back(p);
    }
  }
  return points;
}

}  // namespace fd::data
