#include "fusiondepth/geometry/voxel_grid.h"

#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "fusiondepth/core/check.h"

namespace fd::geometry {

namespace {

constexpr int64_t kHalfRange = int64_t{1} << 20;  // 21 bits per axis

}  // namespace

VoxelGrid::VoxelGrid(double voxel_size) : voxel_size_(voxel_size) {
  FD_CHECK_ARG(voxel_size > 0 && std::isfinite(voxel_size), "voxel size must be a positive number of metres, got ",
               voxel_size);
}

void VoxelGrid::add(const torch::Tensor& points, const torch::Tensor& colors) {
  TORCH_CHECK(points.dim() == 2 && points.size(1) == 3, "VoxelGrid: points must be [N,3], got ", points.sizes());
  const auto n = points.size(0);
  if (n == 0) return;
  const auto p = points.detach().to(torch::kCPU, torch::kFloat64).contiguous();
  torch::Tensor c;
  if (colors.defined()) {
    TORCH_CHECK(colors.dim() == 2 && colors.size(0) == n && colors.size(1) == 3,
                "VoxelGrid: colors must be [N,3] like the points, got ", colors.sizes());
    c = colors.detach().to(torch::kCPU);
    c = (c.scalar_type() == torch::kUInt8 ? c.to(torch::kFloat64) / 255.0 : c.to(torch::kFloat64)).contiguous();
    if (cells_.empty()) colored_ = true;
  }
  if (!c.defined()) colored_ = false;
  const double* pp = p.data_ptr<double>();
  const double* cp = c.defined() ? c.data_ptr<double>() : nullptr;
  for (int64_t i = 0; i < n; ++i) {
    const double x = pp[3 * i], y = pp[3 * i + 1], z = pp[3 * i + 2];
    if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) continue;
    int64_t idx[3];
    bool inside = true;
    for (int k = 0; k < 3; ++k) {
      const double v = std::floor(pp[3 * i + k] / voxel_size_);
      if (v < -kHalfRange || v >= kHalfRange) inside = false;
      idx[k] = static_cast<int64_t>(v) + kHalfRange;
    }
    if (!inside) continue;
    const uint64_t key = (static_cast<uint64_t>(idx[0]) << 42) | (static_cast<uint64_t>(idx[1]) << 21) |
                         static_cast<uint64_t>(idx[2]);
    auto [it, fresh] = cells_.try_emplace(key);
    Cell& cell = it->second;
    if (fresh) cell.order = static_cast<int64_t>(cells_.size()) - 1;
    cell.x += x;
    cell.y += y;
    cell.z += z;
    if (cp != nullptr) {
      cell.r += cp[3 * i];
      cell.g += cp[3 * i + 1];
      cell.b += cp[3 * i + 2];
    }
    ++cell.n;
    ++added_;
  }
}

PointCloud VoxelGrid::cloud() const {
  std::vector<const Cell*> cells;
  cells.reserve(cells_.size());
  for (const auto& kv : cells_) cells.push_back(&kv.second);
  std::sort(cells.begin(), cells.end(), [](const Cell* a, const Cell* b) { return a->order < b->order; });
  const auto m = static_cast<int64_t>(cells.size());
  PointCloud out;
  out.points = torch::empty({m, 3}, torch::kFloat32);
  auto* pp = out.points.data_ptr<float>();
  torch::Tensor colors;
  uint8_t* cp = nullptr;
  if (colored_) {
    colors = torch::empty({m, 3}, torch::kUInt8);
    cp = colors.data_ptr<uint8_t>();
  }
  for (int64_t i = 0; i < m; ++i) {
    const Cell& cell = *cells[static_cast<size_t>(i)];
    const double inv = 1.0 / static_cast<double>(cell.n);
    pp[3 * i] = static_cast<float>(cell.x * inv);
    pp[3 * i + 1] = static_cast<float>(cell.y * inv);
    pp[3 * i + 2] = static_cast<float>(cell.z * inv);
    if (cp != nullptr) {
      for (int k = 0; k < 3; ++k) {
        const double v = (k == 0 ? cell.r : k == 1 ? cell.g : cell.b) * inv;
        cp[3 * i + k] = static_cast<uint8_t>(std::lround(std::clamp(v, 0.0, 1.0) * 255.0));
      }
    }
  }
  out.colors = colors;
  return out;
}

}  // namespace fd::geometry
