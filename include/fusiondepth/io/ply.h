// PLY point clouds: binary little-endian with float x,y,z and optional uchar red,green,blue.
#pragma once

#include <torch/types.h>

#include <string>

#include "fusiondepth/geometry/point_cloud.h"

namespace fd::io {

using PointCloud = geometry::PointCloud;  // [N,3] float32 points (m), [N,3] uint8 colours or undefined

// Writes the cloud atomically. colors may be undefined; float colours in [0,1] are converted.
void write_ply(const std::string& path, const PointCloud& cloud);

// Reads binary little-endian or ASCII PLY with vertex x,y,z (float or double) and optional
// red,green,blue (uchar); other vertex properties are skipped. Throws FileError naming the path.
PointCloud read_ply(const std::string& path);

}  // namespace fd::io
