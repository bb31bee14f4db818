// NumPy .npy files (format versions 1.0-3.0 read, 1.0 written), C order, little-endian.
// dtypes: float32, float64, int32, int64, uint8, uint16, bool.
#pragma once

#include <torch/types.h>

#include <string>

namespace fd::io {

// Any-rank tensor from a .npy file. Throws FileError naming the path on a bad magic, header,
// unsupported dtype, Fortran order or a truncated payload.
torch::Tensor read_npy(const std::string& path);

// Writes a contiguous CPU copy of `tensor` (written atomically).
void write_npy(const std::string& path, const torch::Tensor& tensor);

}  // namespace fd::io
