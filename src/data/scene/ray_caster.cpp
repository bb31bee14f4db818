// The ray caster: per-view preparation and binning of the primitives, labels and shading.

#include "data/scene/ray_caster.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <utility>
#include <vector>

#include "data/scene/materials.h"
#include "data/scene/math.h"
#include "data/scene/model.h"
#include "data/scene/noise.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::data::scene {
namespace {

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

}  // namespace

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

namespace {

// Scene point of the hit t * d.
inline Vec3 hit_point(const View& view, const Hit& hit, const float d[3]) {
  const Vec3 p{double(hit.t) * d[0], double(hit.t) * d[1], double(hit.t) * d[2]};
  return view.scene_from_view.apply(p);
}

SyntheticLabel ground_label(const Model& m, Vec3 q) {
  if (!m.driving) return SyntheticLabel::kBackground;
  return std::fabs(m.lateral(q.x, q.z)) < kKerb ? SyntheticLabel::kRoad : SyntheticLabel::kSidewalk;
}

}  // namespace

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

}  // namespace fd::data::scene
