// The lattice table of the scene's value noise (see noise.h).

#include "data/scene/noise.h"

#include <cstddef>
#include <vector>

namespace fd::data::scene {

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

}  // namespace fd::data::scene
