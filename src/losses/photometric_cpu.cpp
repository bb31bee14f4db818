// Fused CPU photometric error: the SSIM statistics, the SSIM map, the L1 term and the channel
// mean of one output row are computed from three input rows in registers-sized row buffers,
// instead of the tensor-op composition's five reflection pads, five 3x3 average pools and some
// twenty full-size temporaries (and their backward nodes). The loops run over contiguous rows
// so that the compiler vectorises them.
//
// Notation per channel and output pixel p, window W(p) = the 3x3 neighbourhood after
// reflection padding 1: mx = box(x)/9, my = box(y)/9, exx = box(x^2)/9, eyy = box(y^2)/9,
// exy = box(xy)/9; sx = exx - mx^2, sy = eyy - my^2, sxy = exy - mx my;
// A1 = 2 mx my + C1, A2 = 2 sxy + C2, B1 = mx^2 + my^2 + C1, B2 = sx + sy + C2;
// v = (1 - A1 A2 / (B1 B2)) / 2 clamped to [0,1].
//
// Backward: with gv = dL/dv (zero where v was clamped), gN = -gv / (2D), gD = gv N / (2 D^2),
// gA1 = gN A2, gA2 = gN A1, gB1 = gD B2, gB2 = gD B1, the gradients with respect to the
// window statistics are
//   G_mx = 2 my (gA1 - gA2) + 2 mx (gB1 - gB2),  G_my = 2 mx (gA1 - gA2) + 2 my (gB1 - gB2),
//   G_exx = G_eyy = gB2 (G_e below),            G_exy = 2 gA2,
// and dL/dx_q = (1/9) [box^T(G_mx) + 2 x_q box^T(G_e) + y_q box^T(G_exy)]_q (y symmetric),
// where box^T is the adjoint of the reflection-padded 3x3 box sum. Both are separable; the
// 1-D adjoint of "pad by reflection, then sum 3" on n >= 2 samples is
//   t_j = u_{j-1} + u_j + u_{j+1} (terms outside [0,n) dropped), t_1 += u_0, t_{n-2} += u_{n-1}
// (the padded sample -1 is sample 1, the padded sample n is sample n-2).

#include "photometric_cpu.h"

#include <ATen/Dispatch.h>
#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <vector>

namespace fd::losses::detail {
namespace {

constexpr double kC1 = 0.01 * 0.01, kC2 = 0.03 * 0.03;

inline int64_t reflect(int64_t i, int64_t n) { return i < 0 ? -i : (i >= n ? 2 * n - 2 - i : i); }

struct Shape {
  int64_t b, c, h, w;
};

// Box sums (3 rows x 3 columns, reflection padded) of x, y, x^2, y^2, xy for output row i of
// plane (x, y), written to s[k][0..w) for k = 0..4. `s` holds five buffers of w + 2 with the
// padding sample at index 0 and w + 1 (s[k] points at index 1).
template <typename T>
void box_row(const T* x, const T* y, int64_t h, int64_t w, int64_t i, T* const s[5]) {
  const int64_t ra = reflect(i - 1, h), rz = reflect(i + 1, h);
  const T *x0 = x + ra * w, *x1 = x + i * w, *x2 = x + rz * w;
  const T *y0 = y + ra * w, *y1 = y + i * w, *y2 = y + rz * w;
  T *sx = s[0], *sy = s[1], *sxx = s[2], *syy = s[3], *sxy = s[4];
  for (int64_t j = 0; j < w; ++j) {
    sx[j] = x0[j] + x1[j] + x2[j];
    sy[j] = y0[j] + y1[j] + y2[j];
    sxx[j] = x0[j] * x0[j] + x1[j] * x1[j] + x2[j] * x2[j];
    syy[j] = y0[j] * y0[j] + y1[j] * y1[j] + y2[j] * y2[j];
    sxy[j] = x0[j] * y0[j] + x1[j] * y1[j] + x2[j] * y2[j];
  }
  for (int k = 0; k < 5; ++k) {
    s[k][-1] = s[k][1];
    s[k][w] = s[k][w - 2];
  }
}

// Row buffers of one worker: `count` buffers of w + 2 samples, each pointer at sample 1.
template <typename T>
struct RowBuffers {
  RowBuffers(int count, int64_t w) : storage(static_cast<size_t>(count * (w + 2)), T(0)) {
    for (int k = 0; k < count; ++k) row.push_back(storage.data() + k * (w + 2) + 1);
  }
  std::vector<T> storage;
  std::vector<T*> row;
};

// Calls fn(r, b, i, rows) for every output row r = b * h + i of the batch, in parallel over rows;
// each worker owns five zero-initialised row buffers (`rows`, RowBuffers' layout). The grain is
// measured in samples: kRowGrain / w rows per task (bench_photometric: 8192 and 16384 time the
// same on two threads, where parallel_for splits the rows in two anyway).
constexpr int64_t kRowGrain = 8192;

template <typename T, typename RowFn>
void for_each_row(Shape s, const RowFn& fn) {
  at::parallel_for(0, s.b * s.h, std::max<int64_t>(1, kRowGrain / s.w), [&](int64_t begin, int64_t end) {
    RowBuffers<T> buf(5, s.w);
    for (int64_t r = begin; r < end; ++r) fn(r, r / s.h, r % s.h, buf.row.data());
  });
}

// For each channel of output row i of image b: fills `rows` with box_row's window sums of (x, y)
// and calls fn(off), off the channel plane's offset in x and y.
template <typename T, typename ChannelFn>
void for_each_channel_window(const T* x, const T* y, Shape s, int64_t b, int64_t i, T* const* rows,
                             const ChannelFn& fn) {
  for (int64_t c = 0; c < s.c; ++c) {
    const int64_t off = (b * s.c + c) * s.h * s.w;
    box_row(x + off, y + off, s.h, s.w, i, rows);
    fn(off);
  }
}

// The window means of pixel j of a row from box_row's sums, and the SSIM factors
// A1, A2 (numerator) and B1, B2 (denominator).
template <typename T>
struct Window {
  T mx, my, a1, a2, b1, b2;
};

template <typename T>
inline Window<T> window(const T* const* s, int64_t j, T c1, T c2) {
  constexpr T ninth = T(1) / T(9);
  const T mx = (s[0][j - 1] + s[0][j] + s[0][j + 1]) * ninth;
  const T my = (s[1][j - 1] + s[1][j] + s[1][j + 1]) * ninth;
  const T exx = (s[2][j - 1] + s[2][j] + s[2][j + 1]) * ninth;
  const T eyy = (s[3][j - 1] + s[3][j] + s[3][j + 1]) * ninth;
  const T exy = (s[4][j - 1] + s[4][j] + s[4][j + 1]) * ninth;
  return {mx, my, 2 * mx * my + c1, 2 * (exy - mx * my) + c2, mx * mx + my * my + c1,
          (exx - mx * mx) + (eyy - my * my) + c2};
}

template <typename T>
void forward_kernel(const T* x, const T* y, T* out, Shape s, double alpha) {
  const T wa = static_cast<T>(alpha / s.c), wl = static_cast<T>((1 - alpha) / s.c);
  const T c1 = static_cast<T>(kC1), c2 = static_cast<T>(kC2);
  for_each_row<T>(s, [&](int64_t r, int64_t b, int64_t i, T* const* rows) {
    T* o = out + r * s.w;
    std::fill(o, o + s.w, T(0));
    for_each_channel_window(x, y, s, b, i, rows, [&](int64_t off) {
      const T *xr = x + off + i * s.w, *yr = y + off + i * s.w;
      for (int64_t j = 0; j < s.w; ++j) {
        const Window<T> q = window(rows, j, c1, c2);
        const T v = std::min(std::max((1 - q.a1 * q.a2 / (q.b1 * q.b2)) / 2, T(0)), T(1));
        o[j] += wa * v + wl * std::abs(xr[j] - yr[j]);
      }
    });
  });
}

// Phase 1 of the backward: the gradients with respect to the window statistics, per pixel.
template <typename T>
void stat_grad_kernel(const T* x, const T* y, const T* g, T* gmx, T* gmy, T* ge, T* gexy, Shape s,
                      double alpha) {
  const T wa = static_cast<T>(alpha / s.c);
  const T c1 = static_cast<T>(kC1), c2 = static_cast<T>(kC2);
  for_each_row<T>(s, [&](int64_t r, int64_t b, int64_t i, T* const* rows) {
    const T* gr = g + r * s.w;
    for_each_channel_window(x, y, s, b, i, rows, [&](int64_t off) {
      T* omx = gmx + off + i * s.w;
      T* omy = gmy ? gmy + off + i * s.w : nullptr;
      T* oe = ge + off + i * s.w;
      T* oxy = gexy + off + i * s.w;
      for (int64_t j = 0; j < s.w; ++j) {
        const Window<T> q = window(rows, j, c1, c2);
        const T mx = q.mx, my = q.my, a1 = q.a1, a2 = q.a2, b1 = q.b1, b2 = q.b2;
        const T n = a1 * a2, d = b1 * b2;
        const T v = (1 - n / d) / 2;
        // clamp's gradient passes where 0 <= v <= 1 (as torch's clamp backward).
        const T gv = (v >= T(0) && v <= T(1)) ? wa * gr[j] : T(0);
        const T gn = -gv / (2 * d), gd = gv * n / (2 * d * d);
        const T ga1 = gn * a2, ga2 = gn * a1, gb1 = gd * b2, gb2 = gd * b1;
        omx[j] = 2 * my * (ga1 - ga2) + 2 * mx * (gb1 - gb2);
        if (omy) omy[j] = 2 * mx * (ga1 - ga2) + 2 * my * (gb1 - gb2);
        oe[j] = gb2;
        oxy[j] = 2 * ga2;
      }
    });
  });
}

// The adjoint of the reflection-padded 3x3 box sum for row i of a plane `p`, written to t[0..w).
// u is a scratch buffer of w + 2 whose padding samples (index -1 and w) are zero.
template <typename T>
void box_adjoint_row(const T* p, int64_t h, int64_t w, int64_t i, T* u, T* t) {
  const T* mid = p + i * w;
  for (int64_t j = 0; j < w; ++j) u[j] = mid[j];
  if (i > 0) {
    const T* up = p + (i - 1) * w;
    for (int64_t j = 0; j < w; ++j) u[j] += up[j];
  }
  if (i + 1 < h) {
    const T* dn = p + (i + 1) * w;
    for (int64_t j = 0; j < w; ++j) u[j] += dn[j];
  }
  if (i == 1) {
    for (int64_t j = 0; j < w; ++j) u[j] += p[j];
  }
  if (i == h - 2) {
    const T* last = p + (h - 1) * w;
    for (int64_t j = 0; j < w; ++j) u[j] += last[j];
  }
  for (int64_t j = 0; j < w; ++j) t[j] = u[j - 1] + u[j] + u[j + 1];
  t[1] += u[0];
  t[w - 2] += u[w - 1];
}

// Phase 2: input gradients from the adjoint box sums of the statistic gradients and the L1 term.
template <typename T>
void input_grad_kernel(const T* x, const T* y, const T* g, const T* gmx, const T* gmy, const T* ge,
                       const T* gexy, T* dx, T* dy, Shape s, double alpha) {
  const T wl = static_cast<T>((1 - alpha) / s.c), ninth = T(1) / T(9);
  const int64_t plane = s.h * s.w;
  // The five row buffers: u (scratch, zero padding), t_mx, t_my, t_e, t_exy.
  for_each_row<T>(s, [&](int64_t r, int64_t b, int64_t i, T* const* rows) {
    T *u = rows[0], *tmx = rows[1], *tmy = rows[2], *te = rows[3], *txy = rows[4];
    const T* gr = g + r * s.w;
    for (int64_t c = 0; c < s.c; ++c) {
      const int64_t off = (b * s.c + c) * plane;
      box_adjoint_row(gmx + off, s.h, s.w, i, u, tmx);
      if (dy) box_adjoint_row(gmy + off, s.h, s.w, i, u, tmy);
      box_adjoint_row(ge + off, s.h, s.w, i, u, te);
      box_adjoint_row(gexy + off, s.h, s.w, i, u, txy);
      const T *xr = x + off + i * s.w, *yr = y + off + i * s.w;
      if (dx) {
        T* o = dx + off + i * s.w;
        for (int64_t j = 0; j < s.w; ++j) {
          const T e = xr[j] - yr[j];
          const T sign = static_cast<T>((e > T(0)) - (e < T(0)));
          o[j] = (tmx[j] + 2 * xr[j] * te[j] + yr[j] * txy[j]) * ninth + wl * gr[j] * sign;
        }
      }
      if (dy) {
        T* o = dy + off + i * s.w;
        for (int64_t j = 0; j < s.w; ++j) {
          const T e = xr[j] - yr[j];
          const T sign = static_cast<T>((e > T(0)) - (e < T(0)));
          o[j] = (tmy[j] + 2 * yr[j] * te[j] + xr[j] * txy[j]) * ninth - wl * gr[j] * sign;
        }
      }
    }
  });
}

Shape shape_of(const torch::Tensor& t) { return {t.size(0), t.size(1), t.size(2), t.size(3)}; }

torch::Tensor forward_cpu(const torch::Tensor& x, const torch::Tensor& y, double alpha) {
  const Shape s = shape_of(x);
  auto out = torch::empty({s.b, 1, s.h, s.w}, x.options());
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "photometric_error_cpu", [&] {
    forward_kernel<scalar_t>(x.data_ptr<scalar_t>(), y.data_ptr<scalar_t>(), out.data_ptr<scalar_t>(), s,
                             alpha);
  });
  return out;
}

std::pair<torch::Tensor, torch::Tensor> backward_cpu(const torch::Tensor& x, const torch::Tensor& y,
                                                     const torch::Tensor& g, double alpha, bool need_x,
                                                     bool need_y) {
  const Shape s = shape_of(x);
  auto gmx = torch::empty_like(x), ge = torch::empty_like(x), gexy = torch::empty_like(x);
  torch::Tensor gmy = need_y ? torch::empty_like(x) : torch::Tensor();
  torch::Tensor dx = need_x ? torch::empty_like(x) : torch::Tensor();
  torch::Tensor dy = need_y ? torch::empty_like(y) : torch::Tensor();
  AT_DISPATCH_FLOATING_TYPES(x.scalar_type(), "photometric_error_cpu_backward", [&] {
    auto ptr = [](const torch::Tensor& t) { return t.defined() ? t.data_ptr<scalar_t>() : nullptr; };
    stat_grad_kernel<scalar_t>(ptr(x), ptr(y), ptr(g), ptr(gmx), ptr(gmy), ptr(ge), ptr(gexy), s, alpha);
    input_grad_kernel<scalar_t>(ptr(x), ptr(y), ptr(g), ptr(gmx), ptr(gmy), ptr(ge), ptr(gexy), ptr(dx),
                                ptr(dy), s, alpha);
  });
  return {dx, dy};
}

class PhotometricErrorFunction : public torch::autograd::Function<PhotometricErrorFunction> {
 public:
  static torch::Tensor forward(torch::autograd::AutogradContext* ctx, const torch::Tensor& pred,
                               const torch::Tensor& target, double alpha) {
    auto x = pred.contiguous(), y = target.contiguous();
    ctx->save_for_backward({x, y});
    ctx->saved_data["alpha"] = alpha;
    return forward_cpu(x, y, alpha);
  }

  static torch::autograd::variable_list backward(torch::autograd::AutogradContext* ctx,
                                                 torch::autograd::variable_list grads) {
    auto saved = ctx->get_saved_variables();
    const bool need_x = ctx->needs_input_grad(0), need_y = ctx->needs_input_grad(1);
    if (!need_x && !need_y) return {torch::Tensor(), torch::Tensor(), torch::Tensor()};
    auto [dx, dy] = backward_cpu(saved[0], saved[1], grads[0].contiguous(), ctx->saved_data["alpha"].toDouble(),
                                 need_x, need_y);
    return {dx, dy, torch::Tensor()};
  }
};

}  // namespace

bool photometric_cpu_supports(const torch::Tensor& pred, const torch::Tensor& target) {
  const auto type = pred.scalar_type();
  return pred.device().is_cpu() && target.device().is_cpu() && type == target.scalar_type() &&
         (type == torch::kFloat32 || type == torch::kFloat64) && pred.dim() == 4 &&
         pred.sizes() == target.sizes() && pred.size(2) >= 2 && pred.size(3) >= 2;
}

torch::Tensor photometric_error_cpu(const torch::Tensor& pred, const torch::Tensor& target, double alpha) {
  TORCH_CHECK(photometric_cpu_supports(pred, target),
              "photometric_error_cpu expects two CPU float [B,C,H,W] of one size with H, W >= 2, got ",
              pred.sizes(), " ", pred.scalar_type(), " and ", target.sizes(), " ", target.scalar_type());
  return PhotometricErrorFunction::apply(pred, target, alpha);
}

}  // namespace fd::losses::detail
