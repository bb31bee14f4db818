// The ray caster: primitives prepared and binned per view, ray intersection and shading.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <utility>
#include <vector>

#include "data/scene/math.h"
#include "data/scene/model.h"
#include "data/scene/noise.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::data::scene {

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

// A camera view (rays t * (x, y, 1)): the primitives near the camera culled against the frustum
// and binned into kTile x kTile pixel tiles. `moving` receives the moving cars' boxes of `frame`,
// which the view points to (it must outlive the view).
View make_camera_view(const Model& m, int frame, const Rigid& scene_from_view,
                      std::vector<Box>& moving);
// A velodyne view (view x forward, y left): primitives within range binned into kSectors azimuth
// sectors. `moving` as for make_camera_view.
View make_velodyne_view(const Model& m, int frame, const Rigid& scene_from_view,
                        std::vector<Box>& moving);

// Label of the surface hit by the ray t * d (kSky for no hit).
SyntheticLabel hit_label(const Model& m, const View& view, const Hit& hit, const float d[3]);
// Colour of a camera ray (d_z = 1 in the view frame). pixel_angle: 1 / fx.
Rgb shade(const Model& m, const View& view, const Hit& hit, const float d[3], float pixel_angle);
// Velodyne reflectance of the surface hit by the ray t * d (which must hit).
float hit_reflectance(const Model& m, const View& view, const Hit& hit, const float d[3]);

}  // namespace fd::data::scene
