#pragma once

// Autocast state by device type over the two LibTorch APIs: 1.x-2.3 have one function per device
// (is_cpu_enabled, set_autocast_gpu_dtype, ...), deprecated in 2.4 in favour of functions taking
// the device type. Only CPU and CUDA are used here.

#include <ATen/autocast_mode.h>
#include <torch/version.h>

namespace fd::core {

#if TORCH_VERSION_MAJOR > 2 || (TORCH_VERSION_MAJOR == 2 && TORCH_VERSION_MINOR >= 4)
#define FD_AUTOCAST_BY_DEVICE_TYPE 1
#else
#define FD_AUTOCAST_BY_DEVICE_TYPE 0
#endif

inline bool autocast_enabled(c10::DeviceType type) {
#if FD_AUTOCAST_BY_DEVICE_TYPE
  return at::autocast::is_autocast_enabled(type);
#else
  return type == c10::DeviceType::CUDA ? at::autocast::is_enabled() : at::autocast::is_cpu_enabled();
#endif
}

inline void set_autocast_enabled(c10::DeviceType type, bool enabled) {
#if FD_AUTOCAST_BY_DEVICE_TYPE
  at::autocast::set_autocast_enabled(type, enabled);
#else
  if (type == c10::DeviceType::CUDA) {
    at::autocast::set_enabled(enabled);
  } else {
    at::autocast::set_cpu_enabled(enabled);
  }
#endif
}

inline c10::ScalarType autocast_dtype(c10::DeviceType type) {
#if FD_AUTOCAST_BY_DEVICE_TYPE
  return at::autocast::get_autocast_dtype(type);
#else
  return type == c10::DeviceType::CUDA ? at::autocast::get_autocast_gpu_dtype() : at::autocast::get_autocast_cpu_dtype();
#endif
}

inline void set_autocast_dtype(c10::DeviceType type, c10::ScalarType dtype) {
#if FD_AUTOCAST_BY_DEVICE_TYPE
  at::autocast::set_autocast_dtype(type, dtype);
#else
  if (type == c10::DeviceType::CUDA) {
    at::autocast::set_autocast_gpu_dtype(dtype);
  } else {
    at::autocast::set_autocast_cpu_dtype(dtype);
  }
#endif
}

// Whether autocast is on for CPU or CUDA.
inline bool any_autocast_enabled() {
  return autocast_enabled(c10::DeviceType::CPU) || autocast_enabled(c10::DeviceType::CUDA);
}

}  // namespace fd::core
