#include "fusiondepth/geometry/projection.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <ATen/record_function.h>
#include <torch/torch.h>

#include <algorithm>
#include <vector>

#include "fusiondepth/core/check.h"

namespace fd::geometry {

using torch::indexing::Slice;

namespace {

// Pixels per task of the fused grid kernel (and of its offset-gradient partial sums, so that
// they are summed in one fixed order whatever the thread count).
constexpr int64_t kGridChunk = 8192;

int64_t grid_chunks(int64_t n) { return (n + kGridChunk - 1) / kGridChunk; }

// Calls fn(task, b, lo, hi) for pixels [lo, hi) of batch element b, task = b * chunks + chunk,
// the tasks spread over the intra-op threads.
template <typename Fn>
void for_each_grid_chunk(int64_t b, int64_t n, const Fn& fn) {
  const int64_t chunks = grid_chunks(n);
  at::parallel_for(0, b * chunks, 1, [&](int64_t begin, int64_t end) {
    for (int64_t t = begin; t < end; ++t) {
      const int64_t lo = (t % chunks) * kGridChunk;
      fn(t, t / chunks, lo, std::min(n, lo + kGridChunk));
    }
  });
}

// grid = q.xy / q.z, q = rays d + offset, per batch b and pixel n, in one pass (CPU, float32 or
// float64, contiguous): the composition's seven element-wise operations and their backward
// nodes over [B,3,N] become one loop each way. Backward, with g the gradient of the grid:
//   dq_x = g_x / q_z, dq_y = g_y / q_z, dq_z = -(g_x x + g_y y) / q_z   (x, y the grid values),
//   dd = dq . r, drays = dq d, doffset = sum over pixels of dq.
class RayGridFunction : public torch::autograd::Function<RayGridFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& rays,
                               const torch::Tensor& depth, const torch::Tensor& offset) {
    RECORD_FUNCTION("fd::geometry::warp_grid", std::vector<c10::IValue>());
    const auto b = rays.size(0), n = rays.size(2);
    auto grid = torch::empty({b, n, 2}, rays.options());
    AT_DISPATCH_FLOATING_TYPES(rays.scalar_type(), "ray_grid", [&] {
      const scalar_t* r = rays.data_ptr<scalar_t>();
      const scalar_t* d = depth.data_ptr<scalar_t>();
      const scalar_t* o = offset.data_ptr<scalar_t>();
      scalar_t* g = grid.data_ptr<scalar_t>();
      for_each_grid_chunk(b, n, [&](int64_t, int64_t bi, int64_t lo, int64_t hi) {
        const scalar_t *rx = r + bi * 3 * n, *ry = rx + n, *rz = ry + n, *db = d + bi * n;
        const scalar_t ox = o[bi * 3], oy = o[bi * 3 + 1], oz = o[bi * 3 + 2];
        scalar_t* gb = g + bi * 2 * n;
        for (int64_t j = lo; j < hi; ++j) {
          const scalar_t inv = scalar_t(1) / (rz[j] * db[j] + oz);
          gb[2 * j] = (rx[j] * db[j] + ox) * inv;
          gb[2 * j + 1] = (ry[j] * db[j] + oy) * inv;
        }
      });
    });
    ctx->save_for_backward({rays, depth, offset, grid});
    return grid;
  }

  static torch::autograd::tensor_list backward(torch::autograd::AutogradContext* ctx,
                                               torch::autograd::tensor_list grad_outputs) {
    const auto saved = ctx->get_saved_variables();
    const auto &rays = saved[0], &depth = saved[1], &offset = saved[2], &grid = saved[3];
    const auto grad = grad_outputs[0].contiguous();
    const bool want_rays = ctx->needs_input_grad(0), want_depth = ctx->needs_input_grad(1),
               want_offset = ctx->needs_input_grad(2);
    const auto b = rays.size(0), n = rays.size(2);
    const int64_t chunks = grid_chunks(n);
    torch::Tensor grad_rays, grad_depth, grad_offset;
    if (want_rays) grad_rays = torch::empty_like(rays);
    if (want_depth) grad_depth = torch::empty_like(depth);
    std::vector<double> partial(want_offset ? b * chunks * 3 : 0, 0.0);
    AT_DISPATCH_FLOATING_TYPES(rays.scalar_type(), "ray_grid_backward", [&] {
      const scalar_t* r = rays.data_ptr<scalar_t>();
      const scalar_t* d = depth.data_ptr<scalar_t>();
      const scalar_t* o = offset.data_ptr<scalar_t>();
      const scalar_t* gr = grid.data_ptr<scalar_t>();
      const scalar_t* go = grad.data_ptr<scalar_t>();
      scalar_t* dr = want_rays ? grad_rays.data_ptr<scalar_t>() : nullptr;
      scalar_t* dd = want_depth ? grad_depth.data_ptr<scalar_t>() : nullptr;
      for_each_grid_chunk(b, n, [&](int64_t t, int64_t bi, int64_t lo, int64_t hi) {
        const scalar_t *rx = r + bi * 3 * n, *ry = rx + n, *rz = ry + n, *db = d + bi * n;
        const scalar_t oz = o[bi * 3 + 2];
        const scalar_t *gb = gr + bi * 2 * n, *gob = go + bi * 2 * n;
        double sx = 0, sy = 0, sz = 0;
        for (int64_t j = lo; j < hi; ++j) {
          const scalar_t inv = scalar_t(1) / (rz[j] * db[j] + oz);
          const scalar_t qx = gob[2 * j] * inv, qy = gob[2 * j + 1] * inv;
          const scalar_t qz = -(gob[2 * j] * gb[2 * j] + gob[2 * j + 1] * gb[2 * j + 1]) * inv;
          if (dd != nullptr) dd[bi * n + j] = qx * rx[j] + qy * ry[j] + qz * rz[j];
          if (dr != nullptr) {
            scalar_t* drb = dr + bi * 3 * n;
            drb[j] = qx * db[j];
            drb[n + j] = qy * db[j];
            drb[2 * n + j] = qz * db[j];
          }
          sx += qx;
          sy += qy;
          sz += qz;
        }
        if (!partial.empty()) {
          partial[3 * t] = sx;
          partial[3 * t + 1] = sy;
          partial[3 * t + 2] = sz;
        }
      });
    });
    if (want_offset) {
      grad_offset = torch::zeros({b, 3}, torch::kFloat64);
      auto acc = grad_offset.accessor<double, 2>();
      for (int64_t t = 0; t < b * chunks; ++t) {
        for (int k = 0; k < 3; ++k) acc[t / chunks][k] += partial[3 * t + k];
      }
      grad_offset = grad_offset.to(offset.scalar_type());
    }
    return {grad_rays, grad_depth, grad_offset};
  }
};

bool ray_grid_kernel_applies(const torch::Tensor& rays, const torch::Tensor& depth) {
  const auto dt = rays.scalar_type();
  return rays.device().is_cpu() && depth.device().is_cpu() && (dt == torch::kFloat32 || dt == torch::kFloat64) &&
         depth.scalar_type() == dt;
}

void check_depth_for_rays(const torch::Tensor& depth, const WarpRays& rays) {
  TORCH_CHECK(depth.dim() == 4 && depth.size(1) == 1 && depth.size(2) == rays.height &&
                  depth.size(3) == rays.width,
              "depth must be [B,1,", rays.height, ",", rays.width, "] for these rays, got ", depth.sizes());
  const auto b = depth.size(0), n = rays.height * rays.width;
  TORCH_CHECK(rays.rays.defined() && rays.rays.dim() == 3 && rays.rays.size(0) == b && rays.rays.size(1) == 3 &&
                  rays.rays.size(2) == n,
              "warp rays must be [", b, ",3,", n, "] (warp_rays' output), got ",
              rays.rays.defined() ? rays.rays.sizes() : torch::IntArrayRef{});
  TORCH_CHECK(rays.offset.defined() && rays.offset.numel() == b * 3 &&
                  rays.offset.scalar_type() == rays.rays.scalar_type() && rays.offset.device() == rays.rays.device(),
              "warp offset must be [", b, ",3,1] of the rays' type and device");
}

// warp_grid as tensor operations (shapes checked by the caller).
torch::Tensor composite_grid(const torch::Tensor& depth, const WarpRays& rays) {
  const auto b = depth.size(0), n = rays.height * rays.width;
  auto q = rays.rays * depth.reshape({b, 1, n}) + rays.offset;
  return (q.index({Slice(), Slice(0, 2)}) / q.index({Slice(), Slice(2, 3)}))
      .view({b, 2, rays.height, rays.width})
      .permute({0, 2, 3, 1});
}

}  // namespace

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

WarpRays warp_rays(const torch::Tensor& inv_K_tgt, const torch::Tensor& K_src,
                   const torch::Tensor& src_from_tgt, int64_t height, int64_t width,
                   int64_t source_height, int64_t source_width, double eps) {
  TORCH_CHECK(inv_K_tgt.dim() == 3 && inv_K_tgt.size(1) == 4 && inv_K_tgt.size(2) == 4,
              "inv_K must be [B,4,4], got ", inv_K_tgt.sizes());
  TORCH_CHECK(height > 0 && width > 0 && source_height > 0 && source_width > 0,
              "warp_rays needs positive sizes");
  const auto dtype = src_from_tgt.scalar_type();
  auto P = torch::bmm(K_src.to(dtype), src_from_tgt);  // [B,4,4]
  // Source pixel -> grid_sample coordinate: x_n = (2 x + 1) / W - 1, applied to homogeneous
  // (X, Y, Z) as the rows (2/W, 0, 1/W - 1), (0, 2/H, 1/H - 1), (0, 0, 1).
  const double ws = static_cast<double>(source_width), hs = static_cast<double>(source_height);
  auto N = torch::tensor({2.0 / ws, 0.0, 1.0 / ws - 1.0, 0.0, 2.0 / hs, 1.0 / hs - 1.0, 0.0, 0.0, 1.0},
                         P.options().requires_grad(false))
               .view({1, 3, 3});
  auto A = torch::matmul(N, torch::bmm(P.index({Slice(), Slice(0, 3), Slice(0, 3)}),
                                      inv_K_tgt.index({Slice(), Slice(0, 3), Slice(0, 3)}).to(dtype)));
  auto e_z = torch::tensor({0.0, 0.0, eps}, P.options().requires_grad(false)).view({1, 3, 1});
  WarpRays out;
  out.offset = torch::matmul(N, P.index({Slice(), Slice(0, 3), Slice(3, 4)}) + e_z);
  const auto b = P.size(0);
  out.rays = torch::bmm(A, pixel_grid(height, width, P.options().requires_grad(false))
                               .unsqueeze(0)
                               .expand({b, 3, height * width}));
  out.height = height;
  out.width = width;
  return out;
}

torch::Tensor warp_with_rays(const torch::Tensor& source, const torch::Tensor& depth,
                             const WarpRays& rays) {
  namespace F = torch::nn::functional;
  TORCH_CHECK(source.dim() == 4, "source must be [B,C,H,W], got ", source.sizes());
  auto opts = F::GridSampleFuncOptions().mode(torch::kBilinear).padding_mode(torch::kBorder).align_corners(false);
  return F::grid_sample(source, warp_grid(depth, rays).to(source.dtype()), opts);
}

torch::Tensor warp_grid(const torch::Tensor& depth, const WarpRays& rays) {
  check_depth_for_rays(depth, rays);
  if (!ray_grid_kernel_applies(rays.rays, depth)) return composite_grid(depth, rays);
  const auto b = depth.size(0), n = rays.height * rays.width;
  return RayGridFunction::apply(rays.rays.contiguous(), depth.reshape({b, n}).contiguous(),
                                rays.offset.reshape({b, 3}).contiguous())
      .view({b, rays.height, rays.width, 2});
}

torch::Tensor warp_grid_composite(const torch::Tensor& depth, const WarpRays& rays) {
  check_depth_for_rays(depth, rays);
  return composite_grid(depth, rays);
}

}  // namespace fd::geometry
