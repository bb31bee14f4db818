// Portable Float Map (PFM): "Pf" (1 channel) or "PF" (3 channels), width height, scale (< 0:
// little-endian), rows stored bottom-to-top.
#pragma once

#include <torch/types.h>

#include <string>

namespace fd::io {

// float32 [H,W] ("Pf") or [3,H,W] ("PF"), top row first. Throws FileError naming the path on a
// bad header or truncated data.
torch::Tensor read_pfm(const std::string& path);

// [H,W] or [3,H,W] float tensor -> little-endian PFM (written atomically).
void write_pfm(const std::string& path, const torch::Tensor& image);

}  // namespace fd::io
