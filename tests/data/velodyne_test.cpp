#include <gtest/gtest.h>
#include <torch/torch.h>

#include <filesystem>

#include "fusiondepth/data/velodyne.h"
#include "fusiondepth/io/image.h"
#include "test_utils.h"

namespace fd::data {
namespace {

using fd::testing::error_of;
using fd::testing::temp_dir;
using fd::testing::write_text;

Calibration simple_calib() {
  Calibration c;
  auto P = torch::tensor({{50.0, 0.0, 10.0, 0.0}, {0.0, 50.0, 5.0, 0.0}, {0.0, 0.0, 1.0, 0.0}},
                         torch::kFloat64);
  for (auto& p : c.P) p = P.clone();
  // velodyne (x fwd, y left, z up) -> camera (x right, y down, z fwd)
  c.Tr = torch::tensor({{0.0, -1.0, 0.0, 0.0}, {0.0, 0.0, -1.0, 0.0}, {1.0, 0.0, 0.0, 0.0}, {0.0, 0.0, 0.0, 1.0}},
                       torch::kFloat64);
  return c;
}

TEST(Velodyne, RoundTripAndTruncation) {
  const auto dir = temp_dir();
  auto pts = torch::rand({100, 4});
  write_velodyne(dir + "/s.bin", pts);
  EXPECT_TRUE(torch::equal(read_velodyne(dir + "/s.bin"), pts));
  std::filesystem::resize_file(dir + "/s.bin", 100 * 16 - 6);
  auto msg = error_of([&] { read_velodyne(dir + "/s.bin"); });
  EXPECT_NE(msg.find("truncated velodyne scan"), std::string::npos) << msg;
  EXPECT_NE(msg.find("s.bin"), std::string::npos) << msg;
}

TEST(Velodyne, DepthMapKeepsTheNearestPointAndDropsPointsBehind) {
  // Points straight ahead at 10 m and 20 m land on the principal point; the nearest wins.
  auto pts = torch::tensor({{20.0f, 0.0f, 0.0f, 1.0f},
                            {10.0f, 0.0f, 0.0f, 1.0f},
                            {-10.0f, 0.0f, 0.0f, 1.0f},     // behind
                            {10.0f, -1.0f, 0.4f, 1.0f},     // right and up: u = 10 + 5, v = 5 - 2
                            {10.0f, 100.0f, 0.0f, 1.0f}});  // far left, out of the image
  auto depth = velodyne_to_depth(pts, simple_calib(), 10, 20);
  EXPECT_FLOAT_EQ(depth[5][10].item<float>(), 10.0f);
  EXPECT_FLOAT_EQ(depth[3][15].item<float>(), 10.0f);
  EXPECT_EQ((depth > 0).sum().item<int64_t>(), 2);
  auto shifted = velodyne_to_depth(pts, simple_calib(), 10, 20, /*monodepth2_shift=*/true);
  EXPECT_FLOAT_EQ(shifted[4][9].item<float>(), 10.0f);
  EXPECT_FLOAT_EQ(shifted[2][14].item<float>(), 10.0f);
}

TEST(Velodyne, ConvertsASequenceAndRefusesToOverwrite) {
  const auto root = temp_dir();
  const std::string dir = sequence_dir(root, "00");
  write_text(dir + "/calib.txt",
             "P0: 50 0 10 0 0 50 5 0 0 0 1 0\nP1: 50 0 10 0 0 50 5 0 0 0 1 0\n"
             "P2: 50 0 10 0 0 50 5 0 0 0 1 0\nP3: 50 0 10 0 0 50 5 0 0 0 1 0\n"
             "Tr: 0 -1 0 0 0 0 -1 0 1 0 0 0\n");
  write_text(dir + "/times.txt", "0\n0.1\n");
  for (int f = 0; f < 2; ++f) {
    io::write_rgb(dir + "/image_2/" + frame_name(f) + ".png", torch::zeros({3, 10, 20}));
    write_velodyne(dir + "/velodyne/" + frame_name(f) + ".bin", torch::tensor({{8.0f + f, 0.0f, 0.0f, 1.0f}}));
  }
  VelodyneToDepthOptions options;
  options.out_dir = "depth_velo";
  EXPECT_EQ(convert_velodyne(root, {"00"}, options), 2);
  auto d = io::read_depth_png(dir + "/depth_velo/000001.png");
  EXPECT_FLOAT_EQ(d[5][10].item<float>(), 9.0f);
  EXPECT_NE(error_of([&] { convert_velodyne(root, {"00"}, options); }).find("--overwrite"), std::string::npos);
  options.overwrite = true;
  EXPECT_EQ(convert_velodyne(root, {"00"}, options), 2);
}

}  // namespace
}  // namespace fd::data
