// Images and depth maps <-> tensors. Every reader throws fd::core::FileError naming the path when
// the file is missing, not an image, or of an unexpected type.
#pragma once

#include <torch/types.h>

#include <string>

namespace fd::io {

// Width and height of an image file without converting it. Throws on a missing/corrupt file.
struct ImageSize {
  int width = 0;
  int height = 0;
};
ImageSize read_image_size(const std::string& path);

// What a PNG's header says, read without decoding: the 8-byte signature, the IHDR chunk, and the
// IEND chunk that must end the file (a truncated download lacks it). Throws FileError naming the
// path when the file is missing, empty, not a PNG or truncated. Used to validate a dataset up
// front (two small reads per file).
struct PngInfo {
  int width = 0;
  int height = 0;
  int bit_depth = 0;   // bits per sample: 8 or 16 (1, 2, 4 for palette/grey)
  int channels = 0;    // 1 grey, 2 grey+alpha, 3 RGB (or palette), 4 RGBA
};
PngInfo read_png_info(const std::string& path);

// 8-bit colour image -> float32 [3,H,W] RGB in [0,1] (OpenCV's BGR is converted). With
// height/width > 0 the image is resized (area interpolation when shrinking, bilinear otherwise).
// `native`, when given, receives the size of the file's image.
torch::Tensor read_rgb(const std::string& path, int height = 0, int width = 0,
                       ImageSize* native = nullptr);

// float [3,H,W] RGB in [0,1] (clamped) -> 8-bit PNG/JPEG by extension.
void write_rgb(const std::string& path, const torch::Tensor& rgb);

// 16-bit PNG depth (value = metres * 256, 0 = invalid; the KITTI depth encoding) -> float32
// [H,W] metres with 0 where invalid. Rejects 8-bit or multi-channel files.
torch::Tensor read_depth_png(const std::string& path);

// float [H,W] metres -> 16-bit PNG, round(d * 256) clamped to 65535; d <= 0 or non-finite -> 0.
void write_depth_png(const std::string& path, const torch::Tensor& depth);

// 8-bit single-channel PNG -> uint8 [H,W] (e.g. the synthetic label maps).
torch::Tensor read_gray_u8(const std::string& path);

// Resizes a depth map [H,W] to (height, width) by bilinear interpolation of the inverse depth
// (Monodepth2's evaluation resizes the disparity, then inverts it). Invalid pixels (<= 0) are
// left out of the interpolation; output pixels with no valid input are 0.
torch::Tensor resize_depth(const torch::Tensor& depth, int height, int width);

}  // namespace fd::io
