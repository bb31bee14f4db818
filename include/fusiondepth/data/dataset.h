// The dataset interface the loader consumes.
#pragma once

#include <cstddef>

#include "fusiondepth/data/sample.h"

namespace fd::data {

class Dataset {
 public:
  virtual ~Dataset() = default;
  virtual size_t size() const = 0;
  // Must be safe to call from several threads at once.
  virtual Sample get(size_t index) const = 0;
};

}  // namespace fd::data
