// Value noise, fractal noise (fbm), filtered patterns and the Rgb colour of the scene's textures.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "data/scene/math.h"

namespace fd::data::scene {

// ------------------------------------------------------------------------------------------
// Hash-based value noise.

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

// The table (built once, thread-safe).
const float* noise_table();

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
inline float fbm2(double x, double y, double wavelength, int octaves, float fp, uint32_t seed) {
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

inline float fbm3(Vec3 p, double wavelength, int octaves, float fp, uint32_t seed) {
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

}  // namespace fd::data::scene
