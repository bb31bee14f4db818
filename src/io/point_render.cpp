#include "fusiondepth/io/point_render.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "fusiondepth/core/check.h"

namespace fd::io {

torch::Tensor render_points(const PointCloud& cloud, const torch::Tensor& world_from_view,
                            const PointRenderOptions& o) {
  FD_CHECK_ARG(o.width > 0 && o.height > 0 && o.splat >= 1 && o.fov_x_deg > 0 && o.fov_x_deg < 180,
               "render_points: bad image size, splat or field of view");
  TORCH_CHECK(cloud.points.dim() == 2 && cloud.points.size(1) == 3, "render_points: points must be [N,3]");
  const auto view_from_world = torch::inverse(world_from_view.to(torch::kFloat64));
  const auto R = view_from_world.slice(0, 0, 3).slice(1, 0, 3);
  const auto t = view_from_world.slice(0, 0, 3).slice(1, 3, 4);
  const auto p = (torch::matmul(R, cloud.points.to(torch::kFloat64).t()) + t).t().contiguous();  // [N,3]
  torch::Tensor colors;
  if (cloud.colors.defined()) colors = cloud.colors.to(torch::kUInt8).contiguous();
  const double f = 0.5 * o.width / std::tan(0.5 * o.fov_x_deg * M_PI / 180.0);
  const double cx = 0.5 * o.width - 0.5, cy = 0.5 * o.height - 0.5;
  const int64_t n = p.size(0);
  const double* pp = p.data_ptr<double>();
  const uint8_t* cp = colors.defined() ? colors.data_ptr<uint8_t>() : nullptr;
  std::vector<float> zbuf(static_cast<size_t>(o.width) * o.height, std::numeric_limits<float>::infinity());
  auto image = torch::full({o.height, o.width, 3}, o.background, torch::kFloat32);
  float* ip = image.data_ptr<float>();
  const int half = o.splat / 2;
  for (int64_t i = 0; i < n; ++i) {
    const double z = pp[3 * i + 2];
    if (!(z > 1e-3)) continue;
    const double u = f * pp[3 * i] / z + cx, v = f * pp[3 * i + 1] / z + cy;
    const int ui = static_cast<int>(std::lround(u)), vi = static_cast<int>(std::lround(v));
    for (int dy = -half; dy < o.splat - half; ++dy) {
      const int y = vi + dy;
      if (y < 0 || y >= o.height) continue;
      for (int dx = -half; dx < o.splat - half; ++dx) {
        const int x = ui + dx;
        if (x < 0 || x >= o.width) continue;
        const size_t k = static_cast<size_t>(y) * o.width + x;
        if (z >= zbuf[k]) continue;
        zbuf[k] = static_cast<float>(z);
        for (int c = 0; c < 3; ++c) ip[3 * k + c] = cp != nullptr ? cp[3 * i + c] / 255.0f : 0.4f;
      }
    }
  }
  return image.permute({2, 0, 1}).contiguous();
}

torch::Tensor chase_view(const PointCloud& cloud, const torch::Tensor& forward, const torch::Tensor& down,
                         double pitch_deg, const PointRenderOptions& o) {
  TORCH_CHECK(cloud.points.dim() == 2 && cloud.points.size(0) > 0, "chase_view: empty cloud");
  auto fwd = forward.to(torch::kFloat64).flatten();
  fwd = fwd / fwd.norm();
  auto dn = down.to(torch::kFloat64).flatten();
  dn = dn - fwd * torch::dot(dn, fwd);
  dn = dn / dn.norm();
  const auto right = torch::cross(dn, fwd, 0);  // x = y cross z for a right-handed camera
  const auto pts = cloud.points.to(torch::kFloat64);
  auto q = [](const torch::Tensor& x, double a) { return torch::quantile(x, a).item<double>(); };
  const auto along = torch::matmul(pts, fwd), across = torch::matmul(pts, right), height = torch::matmul(pts, dn);
  const double lo[3] = {q(across, 0.05), q(height, 0.05), q(along, 0.05)};
  const double hi[3] = {q(across, 0.95), q(height, 0.95), q(along, 0.95)};
  const auto axis = [&](int k) { return k == 0 ? right : k == 1 ? dn : fwd; };
  const auto centre = right * (0.5 * (lo[0] + hi[0])) + dn * (0.5 * (lo[1] + hi[1])) + fwd * (0.5 * (lo[2] + hi[2]));
  std::vector<torch::Tensor> corners;
  for (int c = 0; c < 8; ++c) {
    auto p = torch::zeros({3}, torch::kFloat64);
    for (int k = 0; k < 3; ++k) p = p + axis(k) * ((c >> k) & 1 ? hi[k] : lo[k]);
    corners.push_back(p);
  }
  // Tilt the view axis down by pitch about the right axis, then back off until the box fits.
  const double pitch = pitch_deg * M_PI / 180.0;
  const auto z = fwd * std::cos(pitch) + dn * std::sin(pitch);
  const auto y = torch::cross(z, right, 0);
  const double f = 0.5 * o.width / std::tan(0.5 * o.fov_x_deg * M_PI / 180.0);
  const double extent = std::max({hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-3});
  double distance = 0.1 * extent;
  auto fits = [&](double d) {
    const auto eye = centre - z * d;
    for (const auto& c : corners) {
      const auto r = c - eye;
      const double cz = torch::dot(r, z).item<double>();
      if (cz < 1e-3) return false;
      const double u = f * torch::dot(r, right).item<double>() / cz, v = f * torch::dot(r, y).item<double>() / cz;
      if (std::abs(u) > 0.48 * o.width || std::abs(v) > 0.48 * o.height) return false;
    }
    return true;
  };
  for (int i = 0; i < 60 && !fits(distance); ++i) distance *= 1.15;
  const auto eye = centre - z * distance;
  auto pose = torch::eye(4, torch::kFloat64);
  pose.index_put_({torch::indexing::Slice(0, 3), 0}, right);
  pose.index_put_({torch::indexing::Slice(0, 3), 1}, y);
  pose.index_put_({torch::indexing::Slice(0, 3), 2}, z);
  pose.index_put_({torch::indexing::Slice(0, 3), 3}, eye);
  return pose;
}

}  // namespace fd::io
