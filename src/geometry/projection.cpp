#include "fusiondepth/geometry/projection.h"

#include <torch/torch.h>

#include "fusiondepth/core/check.h"

namespace fd::geometry {

using torch::indexing::Slice;

torch::Tensor pixel_grid(int64_t height, int64_t width, const torch::TensorOptions& options) {
  auto opts = options.dtype(options.has_dtype() ? options.dtype() : caffe2::TypeMeta::Make<float>());
  auto ys = torch::arange(height, opts);
  auto xs = torch::arange(width, opts);
  auto grids = torch::meshgrid({ys, xs}, "ij");
  auto ones = torch::ones({height, width}, opts);
  return torch::stack({grids[1], grids[0], ones}, 0).view({3, height * width});
}

torch::Tensor backproject(const torch::Tensor& depth, const torch::Tensor& inv_K) {
  TORCH_CHECK(depth.dim() == 4 && depth.size(1) == 1, "depth must be [B,1,H,W], got ", depth.sizes());
  TORCH_CHECK(inv_K.dim() == 3 && inv_K.size(1) == 4 && inv_K.size(2) == 4,
              "inv_K must be [B,4,4], got ", inv_K.sizes());
  const auto b = depth.size(0), h = depth.size(2), w = depth.size(3);
  auto pix = pixel_grid(h, w, depth.options()).unsqueeze(0).expand({b, 3, h * w});
  auto rays = torch::bmm(inv_K.index({Slice(), Slice(0, 3), Slice(0, 3)}).to(depth.dtype()), pix);
  return rays * depth.view({b, 1, h * w});
}

Projection project(const torch::Tensor& points, const torch::Tensor& K, const torch::Tensor& T,
                   int64_t height, int64_t width, double eps) {
  TORCH_CHECK(points.dim() == 3 && points.size(1) == 3, "points must be [B,3,N], got ", points.sizes());
  TORCH_CHECK(points.size(2) == height * width, "points must have H*W = ", height * width,
              " columns, got ", points.size(2));
  const auto b = points.size(0);
  auto P = torch::bmm(K.to(points.dtype()), T.to(points.dtype()));  // [B,4,4]
  auto cam = torch::bmm(P.index({Slice(), Slice(0, 3), Slice(0, 3)}), points) +
             P.index({Slice(), Slice(0, 3), Slice(3, 4)});  // [B,3,N]
  auto z = cam.index({Slice(), Slice(2, 3)});
  auto xy = cam.index({Slice(), Slice(0, 2)}) / (z + eps);
  Projection out;
  out.pixels = xy.view({b, 2, height, width}).permute({0, 2, 3, 1});
  out.depth = z.view({b, 1, height, width});
  return out;
}

torch::Tensor normalize_pixels(const torch::Tensor& pixels, int64_t height, int64_t width,
                               bool align_corners) {
  TORCH_CHECK(pixels.size(-1) == 2, "pixels must be [..,2], got ", pixels.sizes());
  auto x = pixels.select(-1, 0);
  auto y = pixels.select(-1, 1);
  if (align_corners) {
    x = x * (2.0 / std::max<int64_t>(width - 1, 1)) - 1.0;
    y = y * (2.0 / std::max<int64_t>(height - 1, 1)) - 1.0;
  } else {
    x = (2.0 * x + 1.0) / static_cast<double>(width) - 1.0;
    y = (2.0 * y + 1.0) / static_cast<double>(height) - 1.0;
  }
  return torch::stack({x, y}, -1);
}

WarpResult warp_to_target(const torch::Tensor& source, const torch::Tensor& depth,
                          const torch::Tensor& inv_K_tgt, const torch::Tensor& K_src,
                          const torch::Tensor& src_from_tgt, const std::string& padding) {
  namespace F = torch::nn::functional;
  TORCH_CHECK(source.dim() == 4, "source must be [B,C,H,W], got ", source.sizes());
  FD_CHECK_ARG(padding == "border" || padding == "zeros",
               "warp padding must be 'border' or 'zeros', got '", padding, "'");
  const auto h = depth.size(2), w = depth.size(3);
  const auto hs = source.size(2), ws = source.size(3);
  auto points = backproject(depth, inv_K_tgt);
  auto proj = project(points, K_src, src_from_tgt, h, w);
  auto grid = normalize_pixels(proj.pixels, hs, ws, /*align_corners=*/false);
  auto opts = F::GridSampleFuncOptions().mode(torch::kBilinear).align_corners(false);
  if (padding == "border") {
    opts.padding_mode(torch::kBorder);
  } else {
    opts.padding_mode(torch::kZeros);
  }
  WarpResult out;
  out.image = F::grid_sample(source, grid.to(source.dtype()), opts);
  auto px = proj.pixels.select(-1, 0), py = proj.pixels.select(-1, 1);
  out.valid = ((px > -0.5) & (px < ws - 0.5) & (py > -0.5) & (py < hs - 0.5)).unsqueeze(1) &
              (proj.depth > 0);
  out.pixels = proj.pixels;
  return out;
}

}  // namespace fd::geometry
