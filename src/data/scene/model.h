// The scene model: appearances, primitives, layout constants and SyntheticScene::Model.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <vector>

#include "data/scene/math.h"
#include "data/scene/noise.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::data {
namespace scene {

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

}  // namespace scene

struct SyntheticScene::Model {
  SceneConfig config;
  bool driving = true;
  SyntheticIntrinsics K;
  scene::Rigid world_from_scene;
  std::vector<scene::Rigid> scene_from_cam0;  // per frame
  std::vector<double> view_key;               // per frame: along-street position of the ego (m)

  // Driving street: centreline x_c(z) = amp * sin(2 pi z / period + phase), tabulated.
  double amp = 0, period = 150, phase = 0;
  double curve_z0 = 0;
  std::vector<float> curve_x, curve_inv_norm;  // x_c and 1/sqrt(1 + x_c'^2)
  scene::Rgb asphalt, paving;
  uint32_t ground_seed = 0;

  std::vector<scene::Box> boxes;  // static, sorted by key
  double max_reach = 0;
  std::vector<scene::Sphere> spheres;
  std::vector<scene::Mover> movers;

  scene::Vec3 light;  // unit vector towards the light (scene frame)
  float ambient = 0.55f, diffuse = 0.5f;
  float ground_shade = 1.f;
  double ground_y = kSyntheticCameraHeight;
  double ground_far = scene::kDrivingGroundFar;

  // Analytic centreline.
  double centre_x(double z) const { return amp * std::sin(2 * scene::kPi * z / period + phase); }
  double centre_slope(double z) const {
    return amp * 2 * scene::kPi / period * std::cos(2 * scene::kPi * z / period + phase);
  }
  // Street frame at along-position z, lateral offset (+ right) and height y: x = right normal,
  // y = down, z = tangent.
  scene::Rigid street_pose(double z, double lateral, double y) const {
    const double s = centre_slope(z);
    const double inv = 1.0 / std::sqrt(1.0 + s * s);
    const scene::Vec3 t{s * inv, 0, inv}, n{inv, 0, -s * inv};
    const scene::Vec3 origin{centre_x(z) + lateral * n.x, y, z + lateral * n.z};
    return scene::rigid_from_axes(n, {0, 1, 0}, t, origin);
  }
  // Lateral distance of the scene point (x, z) from the centreline (first order), + = right.
  double lateral(double x, double z) const {
    double f = (z - curve_z0) / scene::kCurveStep;
    const int last = static_cast<int>(curve_x.size()) - 2;
    int i = scene::fast_floor(f);
    i = std::min(std::max(i, 0), last);
    const float w = static_cast<float>(std::min(std::max(f - i, 0.0), 1.0));
    const double cx = curve_x[i] + (curve_x[i + 1] - curve_x[i]) * w;
    const double inv = curve_inv_norm[i] + (curve_inv_norm[i + 1] - curve_inv_norm[i]) * w;
    return (x - cx) * inv;
  }

  std::array<float, 6> face_shades(const scene::Rigid& scene_from_box) const {
    std::array<float, 6> out;
    for (int f = 0; f < 6; ++f) {
      scene::Vec3 n;
      const double s = (f % 2 == 0) ? 1.0 : -1.0;
      if (f / 2 == 0) n = {s, 0, 0};
      if (f / 2 == 1) n = {0, s, 0};
      if (f / 2 == 2) n = {0, 0, s};
      const double l = scene::dot(scene_from_box.rotate(n), light);
      out[f] = ambient + diffuse * static_cast<float>(std::max(0.0, l));
    }
    return out;
  }
  scene::Box make_box(const scene::Rigid& pose, scene::Vec3 half, const scene::Appearance& app,
                      double key) const {
    scene::Box box;
    box.scene_from_box = pose;
    box.half = half;
    box.app = app;
    box.shade = face_shades(pose);
    box.key = key;
    box.reach = scene::norm(half);
    return box;
  }

  // Boxes of the moving cars at `frame` (body and cabin of each).
  void moving_boxes(int frame, std::vector<scene::Box>& out) const;
  // Static boxes whose centre's along-position lies within [lo, hi] (plus their reach), and the
  // moving ones, as pointers into `boxes` or `moving` (which must outlive the result).
  void gather(int frame, double lo, double hi, std::vector<scene::Box>& moving,
              std::vector<const scene::Box*>& out) const;
};

namespace scene {
using Model = SyntheticScene::Model;
}  // namespace scene

}  // namespace fd::data
