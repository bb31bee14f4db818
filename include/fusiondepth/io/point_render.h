// A software point-cloud renderer for screenshots of fused maps (no display or OpenGL needed):
// pinhole projection, square splats, z-buffer.
#pragma once

#include <torch/types.h>

#include "fusiondepth/io/ply.h"

namespace fd::io {

struct PointRenderOptions {
  int width = 960, height = 540;
  double fov_x_deg = 60.0;       // horizontal field of view
  int splat = 2;                 // splat edge in pixels
  double background = 1.0;       // grey level of empty pixels (1 = white)
};

// Renders cloud (points [N,3], colours [N,3] uint8 or undefined = grey) seen by a camera with
// pose world_from_view ([4,4], camera looks along +z, x right, y down). Returns [3,H,W] float RGB.
torch::Tensor render_points(const PointCloud& cloud, const torch::Tensor& world_from_view,
                            const PointRenderOptions& options = {});

// A pose looking at the cloud from behind and above a driving camera: `forward` and `down` are
// the camera's world-frame z and y axes (the first frame's); the view looks along forward,
// tilted `pitch_deg` down, from just far enough back that the bulk of the points (the box of
// their 5th-95th percentiles along the camera axes) fits the image of `options`.
torch::Tensor chase_view(const PointCloud& cloud, const torch::Tensor& forward, const torch::Tensor& down,
                         double pitch_deg = 55.0, const PointRenderOptions& options = {});

}  // namespace fd::io
