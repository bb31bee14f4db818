// Surface albedos (textures) of the synthetic scene (see materials.h).

#include "data/scene/materials.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "data/scene/math.h"
#include "data/scene/model.h"
#include "data/scene/noise.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::data::scene {

// ------------------------------------------------------------------------------------------
// Textures. fp: filter footprint of the sample on the surface (metres).

Rgb sky_colour(double up) {  // up: sine of the ray's elevation
  const Rgb horizon{0.80f, 0.85f, 0.91f}, zenith{0.36f, 0.54f, 0.84f};
  return mix(horizon, zenith, clamp01(static_cast<float>(up) * 3.f));
}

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
namespace {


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

}  // namespace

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

}  // namespace fd::data::scene
