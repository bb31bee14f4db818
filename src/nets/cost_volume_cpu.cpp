// The variance cost volume of the reference and S source feature maps, fused: for each row of a
// hypothesis plane (sample b, hypothesis d, image row y) and each source, the pixels are
// projected with the source's P = K src_from_ref K^-1 at the plane's depth, the source features
// are sampled bilinearly (zero outside the image and behind the camera) and added into per-row
// sums of f and f^2, initialised with the reference feature; the variance
// E[f^2] - E[f]^2 is written once. The composition (homography_warp per source, then the sums)
// writes two [B,C,D,h,w] warped volumes, a sampling grid per source and four more full-size
// temporaries; this kernel writes only its output.
//
// The features are read channels-last ([B,h,w,C] copies, a few hundred kB), so that the four
// corners of a bilinear sample are four contiguous channel vectors and the channel loop
// vectorises. The arithmetic is grid_sample's (align_corners = false): source pixel
// (X/Z, Y/Z) with pixel centres at integers, weights from the fractional parts.

#include "cost_volume_cpu.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>

#include <cmath>
#include <vector>

namespace fd::nets::detail {

torch::Tensor variance_volume_cpu(const torch::Tensor& ref, const std::vector<torch::Tensor>& sources,
                                  const std::vector<torch::Tensor>& P, const torch::Tensor& hypotheses,
                                  double min_depth) {
  const int64_t B = ref.size(0), C = ref.size(1), h = ref.size(2), w = ref.size(3);
  const int64_t D = hypotheses.size(1);
  const int64_t S = static_cast<int64_t>(sources.size());
  const auto ref_cl = ref.permute({0, 2, 3, 1}).contiguous();  // [B,h,w,C]
  std::vector<torch::Tensor> src_cl;
  std::vector<const float*> src_ptr;
  for (const auto& s : sources) {
    src_cl.push_back(s.permute({0, 2, 3, 1}).contiguous());
    src_ptr.push_back(src_cl.back().data_ptr<float>());
  }
  std::vector<float> proj(static_cast<size_t>(S * B * 12));
  for (int64_t s = 0; s < S; ++s) {
    const auto p = P[static_cast<size_t>(s)].contiguous();
    std::copy(p.data_ptr<float>(), p.data_ptr<float>() + B * 12, proj.begin() + s * B * 12);
  }
  const auto hyp = hypotheses.contiguous();
  auto out = torch::empty({B, C, D, h, w}, ref.options());
  const float* hyp_ptr = hyp.data_ptr<float>();
  const float* ref_ptr = ref_cl.data_ptr<float>();
  float* out_ptr = out.data_ptr<float>();
  const float inv_n = 1.0f / static_cast<float>(S + 1);
  const float z_min = static_cast<float>(min_depth);
  const float fw = static_cast<float>(w), fh = static_cast<float>(h);
  const int64_t plane = D * h * w;  // one channel's volume

  at::parallel_for(0, B * D * h, 1, [&](int64_t begin, int64_t end) {
    std::vector<float> sum(static_cast<size_t>(w * C)), sq(static_cast<size_t>(w * C));
    for (int64_t row = begin; row < end; ++row) {
      const int64_t b = row / (D * h), d = (row / h) % D, y = row % h;
      const float* depth = hyp_ptr + row * w;  // rows of [B,D,h,w] in the same order
      const float* r = ref_ptr + (b * h + y) * w * C;
      for (int64_t i = 0; i < w * C; ++i) {
        sum[i] = r[i];
        sq[i] = r[i] * r[i];
      }
      for (int64_t s = 0; s < S; ++s) {
        const float* p = proj.data() + (s * B + b) * 12;
        const float* src = src_ptr[s] + b * h * w * C;
        const float fy = static_cast<float>(y);
        // The ray of pixel (x, y) is column 0 times x plus this.
        const float a0 = p[1] * fy + p[2], a1 = p[5] * fy + p[6], a2 = p[9] * fy + p[10];
        for (int64_t x = 0; x < w; ++x) {
          const float fx = static_cast<float>(x), z = depth[x];
          const float Z = (p[8] * fx + a2) * z + p[11];
          if (!(Z > z_min)) continue;  // behind the source camera: zero
          const float ix = ((p[0] * fx + a0) * z + p[3]) / Z;
          const float iy = ((p[4] * fx + a1) * z + p[7]) / Z;
          if (!(ix > -1.0f && ix < fw && iy > -1.0f && iy < fh)) continue;  // all corners outside
          const float x0f = std::floor(ix), y0f = std::floor(iy);
          const int64_t x0 = static_cast<int64_t>(x0f), y0 = static_cast<int64_t>(y0f);
          const float tx = ix - x0f, ty = iy - y0f;
          float w00 = (1 - tx) * (1 - ty), w01 = tx * (1 - ty), w10 = (1 - tx) * ty, w11 = tx * ty;
          // Corners outside the image get weight 0 and read a valid pixel.
          const bool xa = x0 >= 0, xb = x0 + 1 < w, ya = y0 >= 0, yb = y0 + 1 < h;
          if (!(xa && ya)) w00 = 0;
          if (!(xb && ya)) w01 = 0;
          if (!(xa && yb)) w10 = 0;
          if (!(xb && yb)) w11 = 0;
          const int64_t cx0 = xa ? x0 : x0 + 1, cx1 = xb ? x0 + 1 : x0;
          const int64_t cy0 = ya ? y0 : y0 + 1, cy1 = yb ? y0 + 1 : y0;
          const float* __restrict__ p00 = src + (cy0 * w + cx0) * C;
          const float* __restrict__ p01 = src + (cy0 * w + cx1) * C;
          const float* __restrict__ p10 = src + (cy1 * w + cx0) * C;
          const float* __restrict__ p11 = src + (cy1 * w + cx1) * C;
          float* __restrict__ su = sum.data() + x * C;
          float* __restrict__ sqr = sq.data() + x * C;
          for (int64_t c = 0; c < C; ++c) {
            const float v = w00 * p00[c] + w01 * p01[c] + w10 * p10[c] + w11 * p11[c];
            su[c] += v;
            sqr[c] += v * v;
          }
        }
      }
      float* o = out_ptr + b * C * plane + (d * h + y) * w;
      for (int64_t c = 0; c < C; ++c, o += plane) {
        for (int64_t x = 0; x < w; ++x) {
          const float mean = sum[x * C + c] * inv_n;
          o[x] = sq[x * C + c] * inv_n - mean * mean;
        }
      }
    }
  });
  return out;
}

}  // namespace fd::nets::detail
