// The public SyntheticScene API (fusiondepth/data/synthetic.h): construction, poses, rendering.
//
// The scene module (src/data/scene/): math.h (Vec3, Rigid, Rng), noise.h (value noise, Rgb),
// model.h (primitives, SyntheticScene::Model), materials (textures), ray_caster (views, hits,
// shading) and presets (scene generation).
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
#include <cctype>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

#include "data/scene/math.h"
#include "data/scene/model.h"
#include "data/scene/noise.h"
#include "data/scene/presets.h"
#include "data/scene/ray_caster.h"
#include "fusiondepth/core/check.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::data {

using scene::Box;
using scene::clamp01;
using scene::fast_floor;
using scene::Hit;
using scene::kDeg;
using scene::kNone;
using scene::kPi;
using scene::kSectors;
using scene::kTile;
using scene::mix64;
using scene::Rgb;
using scene::Rigid;
using scene::rigid_from_mat4;
using scene::Rng;
using scene::translation;
using scene::View;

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
    scene::build_driving(*model, rng);
  } else {
    scene::build_indoor(*model, rng);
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
  const View view = scene::make_camera_view(m, frame, scene_from_cam, moving);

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
      const Hit centre = scene::intersect(view, begin, end, d);
      out.depth[index] = centre.prim == kNone ? 0.f : centre.t;
      out.label[index] = static_cast<uint8_t>(scene::hit_label(m, view, centre, d));
      Rgb sum;
      for (const auto& s : kSub) {
        const float ds[3] = {(u + s[0] - cx) * ifx, (v + s[1] - cy) * ify, 1.f};
        const Hit hit = scene::intersect(view, begin, end, ds);
        sum = sum + scene::shade(m, view, hit, ds, ifx);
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
  const View view = scene::make_velodyne_view(m, frame, scene_from_velo, moving);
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
      const Hit hit = scene::intersect(view, begin, end, d);
      if (hit.prim == kNone || hit.t > kSyntheticVelodyneMaxRange) continue;
      VelodynePoint p;
      p.x = hit.t * d[0];
      p.y = hit.t * d[1];
      p.z = hit.t * d[2];
      p.reflectance = scene::hit_reflectance(m, view, hit, d);
      points.push_back(p);
    }
  }
  return points;
}

}  // namespace fd::data
