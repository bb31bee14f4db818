// Surface albedos (textures) of the sky, the ground, boxes and spheres of the synthetic scene.
#pragma once

#include "data/scene/math.h"
#include "data/scene/model.h"
#include "data/scene/noise.h"
#include "fusiondepth/data/synthetic.h"

namespace fd::data::scene {

// fp: filter footprint of the sample on the surface (metres).

// Sky colour; up: sine of the ray's elevation.
Rgb sky_colour(double up);
// Colour that distant surfaces fade to (fog).
inline constexpr Rgb kHorizon{0.80f, 0.85f, 0.91f};

// Driving ground at scene point (x, z). Sets the label and the velodyne reflectance.
Rgb street_albedo(const Model& m, double x, double z, float fp, SyntheticLabel* label,
                  float* reflectance);
// Indoor floor at scene point (x, z).
Rgb floor_albedo(const Model& m, double x, double z, float fp);
// Box face `face` at the box-local point p.
Rgb box_albedo(const Box& box, int face, const float p[3], float fp);
// Sphere at `rel`, the hit point relative to the centre (scene axes).
Rgb sphere_albedo(const Sphere& sphere, Vec3 rel, float fp);

}  // namespace fd::data::scene
