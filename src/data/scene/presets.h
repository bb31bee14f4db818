// The scene presets: generation of the driving street and of the indoor table-top scene.
#pragma once

#include "data/scene/math.h"
#include "data/scene/model.h"

namespace fd::data::scene {

// Fill a Model whose config, driving flag and K are set, drawing from rng (the draws' order
// defines the scene of a seed).
void build_driving(Model& m, Rng& rng);
void build_indoor(Model& m, Rng& rng);

}  // namespace fd::data::scene
