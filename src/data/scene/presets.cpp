// The scene presets (driving street, indoor table top) and the driving preset's moving cars.

#include "data/scene/presets.h"

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "data/scene/math.h"
#include "data/scene/model.h"
#include "data/scene/noise.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::data {
namespace scene {
namespace {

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

}  // namespace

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

}  // namespace scene

// ------------------------------------------------------------------------------------------
// The moving cars and the primitives near a view (SyntheticScene::Model's out-of-line members).

void SyntheticScene::Model::moving_boxes(int frame, std::vector<scene::Box>& out) const {
  const double ego = view_key[frame];
  for (const scene::Mover& mover : movers) {
    double z;
    if (mover.oncoming) {
      // Constant speed towards -z; recycled 160 m ahead once 40 m behind the ego.
      const double rel = view_key[0] + mover.rel0 - mover.speed * frame - ego;
      const double k = std::ceil((-40.0 - rel) / 160.0);
      z = ego + rel + 160.0 * k;
    } else {
      z = ego + mover.rel0 + mover.speed * frame;
    }
    scene::add_car(*this, z, mover.lateral, mover.oncoming, mover.length, mover.width,
                   mover.cabin_height, mover.body, mover.cabin, out);
  }
}

void SyntheticScene::Model::gather(int frame, double lo, double hi,
                                   std::vector<scene::Box>& moving,
                                   std::vector<const scene::Box*>& out) const {
  out.clear();
  moving.clear();
  if (!driving) {
    for (const scene::Box& box : boxes) out.push_back(&box);
    return;
  }
  const double margin = max_reach;
  auto first = std::lower_bound(boxes.begin(), boxes.end(), lo - margin,
                                [](const scene::Box& b, double key) { return b.key < key; });
  for (auto it = first; it != boxes.end() && it->key <= hi + margin; ++it) out.push_back(&*it);
  moving_boxes(frame, moving);
  for (const scene::Box& box : moving) out.push_back(&box);
}

}  // namespace fd::data
