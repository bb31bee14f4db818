// Portable Float Map (PFM): "Pf" (1 channel) or "PF" (3 channels), width height, scale (< 0:
// little-endian), rows stored bottom-to-top.
#pragma once

#include <torch/types.h>

#include <cstddef>
#include <cstdint>
#include <string>

namespace fd::io {

// float32 [H,W] ("Pf") or [3,H,W] ("PF"), top row first. Throws FileError naming the path on a
// bad header or truncated data.
torch::Tensor read_pfm(const std::string& path);

// The header of a PFM file without reading its payload: size, channels, scale (< 0: little-endian)
// and where the data starts; throws FileError naming the path on a bad header or a file too short
// for its header's size. For validating a dataset up front.
struct PfmInfo {
  int64_t width = 0;
  int64_t height = 0;
  int channels = 0;
  double scale = 0;
  size_t offset = 0;
};
PfmInfo read_pfm_info(const std::string& path);

// [H,W] or [3,H,W] float tensor -> little-endian PFM (written atomically).
void write_pfm(const std::string& path, const torch::Tensor& image);

}  // namespace fd::io
