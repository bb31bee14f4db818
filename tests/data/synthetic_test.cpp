// Tests of the synthetic dataset generator (fusiondepth/data/synthetic.h).

#include "fusiondepth/data/synthetic.h"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iterator>
#include <map>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "fusiondepth/geometry/rigid.h"

namespace fd::data {
namespace {

namespace fs = std::filesystem;
using Label = SyntheticLabel;
using geometry::inverse_rigid;
using geometry::mat4_mul;

// ---- helpers --------------------------------------------------------------------------------

std::array<double, 3> apply(const Mat4d& m, double x, double y, double z) {
  return {m[0] * x + m[1] * y + m[2] * z + m[3], m[4] * x + m[5] * y + m[6] * z + m[7],
          m[8] * x + m[9] * y + m[10] * z + m[11]};
}

SceneConfig driving_config(uint64_t seed, int height, int width, int frames = 40,
                           const std::string& sequence = "00") {
  SceneConfig config;
  config.preset = "driving";
  config.seed = seed;
  config.sequence = sequence;
  config.frames = frames;
  config.height = height;
  config.width = width;
  return config;
}

bool is_static_textured(uint8_t label) {
  const auto l = static_cast<Label>(label);
  return l == Label::kRoad || l == Label::kSidewalk || l == Label::kFacade ||
         l == Label::kParkedCar || l == Label::kPole;
}

// Bilinear sample of channel c of an [H,W,3] image at (u, v) (pixel centres at integers).
float bilinear(const SyntheticFrame& f, double u, double v, int c) {
  const int u0 = static_cast<int>(std::floor(u)), v0 = static_cast<int>(std::floor(v));
  const int u1 = std::min(u0 + 1, f.width - 1), v1 = std::min(v0 + 1, f.height - 1);
  const float a = static_cast<float>(u - u0), b = static_cast<float>(v - v0);
  auto at = [&](int x, int y) { return f.rgb[(static_cast<size_t>(y) * f.width + x) * 3 + c]; };
  return (1 - a) * (1 - b) * at(u0, v0) + a * (1 - b) * at(u1, v0) + (1 - a) * b * at(u0, v1) +
         a * b * at(u1, v1);
}

struct WarpErrors {
  double static_error = 0, moving_error = 0;
  int static_count = 0, moving_count = 0;
};

// Warps frame `source` into frame `target` with the target's GT depth and the GT poses, and
// averages |I_target - I_source(warped)| over static textured and over moving-car pixels.
WarpErrors warp_errors(const SyntheticScene& scene, const SyntheticFrame& target,
                       const SyntheticFrame& source, int target_frame, int source_frame) {
  const SyntheticIntrinsics& K = scene.intrinsics();
  const Mat4d src_from_tgt =
      mat4_mul(inverse_rigid(scene.world_from_cam2(source_frame)),
               scene.world_from_cam2(target_frame));
  WarpErrors out;
  for (int v = 0; v < K.height; ++v) {
    for (int u = 0; u < K.width; ++u) {
      const size_t i = static_cast<size_t>(v) * K.width + u;
      const float z = target.depth[i];
      if (z <= 0.f) continue;
      const auto p = apply(src_from_tgt, z * (u - K.cx) / K.fx, z * (v - K.cy) / K.fy, z);
      if (p[2] <= 0.1) continue;
      const double us = K.fx * p[0] / p[2] + K.cx, vs = K.fy * p[1] / p[2] + K.cy;
      if (us < 0 || vs < 0 || us > K.width - 1 || vs > K.height - 1) continue;
      double error = 0;
      for (int c = 0; c < 3; ++c)
        error += std::fabs(target.rgb[i * 3 + c] - bilinear(source, us, vs, c));
      error /= 3;
      if (is_static_textured(target.label[i])) {
        out.static_error += error;
        ++out.static_count;
      } else if (static_cast<Label>(target.label[i]) == Label::kMovingCar) {
        out.moving_error += error;
        ++out.moving_count;
      }
    }
  }
  if (out.static_count > 0) out.static_error /= out.static_count;
  if (out.moving_count > 0) out.moving_error /= out.moving_count;
  return out;
}

// A fresh directory under the gtest temp dir, unique per test and process.
std::string temp_dir(const std::string& suffix) {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  const fs::path path =
      fs::path(::testing::TempDir()) / ("fd_synthetic_" + std::string(info->name()) + "_" +
                                        std::to_string(::getpid()) + "_" + suffix);
  fs::remove_all(path);
  return path.string();
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

std::vector<std::string> lines_of(const std::string& path) {
  std::ifstream in(path);
  std::vector<std::string> lines;
  for (std::string line; std::getline(in, line);) lines.push_back(line);
  return lines;
}

std::vector<double> numbers_of(const std::string& text) {
  std::istringstream in(text);
  std::vector<double> out;
  for (double x; in >> x;) out.push_back(x);
  return out;
}

// Relative path -> contents of every regular file under root.
std::map<std::string, std::string> tree(const std::string& root) {
  std::map<std::string, std::string> files;
  for (const auto& entry : fs::recursive_directory_iterator(root)) {
    if (entry.is_regular_file()) {
      files[fs::relative(entry.path(), root).string()] = read_file(entry.path().string());
    }
  }
  return files;
}

size_t count_files(const std::string& dir, const std::string& extension) {
  size_t n = 0;
  for (const auto& entry : fs::directory_iterator(dir)) {
    if (entry.path().extension() == extension) ++n;
  }
  return n;
}

// Minimal PFM reader: single channel, little-endian, rows bottom-to-top. Returns [H,W] top first.
std::vector<float> read_pfm(const std::string& path, int* height, int* width) {
  const std::string data = read_file(path);
  std::istringstream header(data);
  std::string magic;
  double scale = 0;
  header >> magic >> *width >> *height >> scale;
  EXPECT_EQ(magic, "Pf");
  EXPECT_LT(scale, 0.0);  // little-endian
  // The header ends with exactly one whitespace byte after the scale.
  const size_t offset = static_cast<size_t>(header.tellg()) + 1;
  const size_t count = static_cast<size_t>(*height) * *width;
  EXPECT_EQ(data.size(), offset + count * 4);
  std::vector<float> out(count);
  for (int v = 0; v < *height; ++v) {
    const int file_row = *height - 1 - v;
    std::memcpy(out.data() + static_cast<size_t>(v) * *width,
                data.data() + offset + static_cast<size_t>(file_row) * *width * 4, *width * 4);
  }
  return out;
}

// EXPECTs that `fn` throws std::invalid_argument whose message contains `needle`.
void expect_invalid(const std::function<void()>& fn, const std::string& needle) {
  try {
    fn();
    ADD_FAILURE() << "no exception; expected one mentioning '" << needle << "'";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
        << "message '" << e.what() << "' does not mention '" << needle << "'";
  }
}

// ---- 1. determinism -------------------------------------------------------------------------

TEST(SyntheticScene, RenderIsDeterministic) {
  const SyntheticScene a(driving_config(7, 64, 192)), b(driving_config(7, 64, 192));
  const SyntheticFrame fa = a.render(3), fa2 = a.render(3), fb = b.render(3);
  EXPECT_EQ(fa.rgb, fa2.rgb);
  EXPECT_EQ(fa.rgb, fb.rgb);
  EXPECT_EQ(fa.depth, fb.depth);
  EXPECT_EQ(fa.label, fb.label);
  EXPECT_EQ(a.world_from_cam0(5), b.world_from_cam0(5));
  const auto va = a.velodyne(3), vb = b.velodyne(3);
  ASSERT_EQ(va.size(), vb.size());
  EXPECT_EQ(0, std::memcmp(va.data(), vb.data(), va.size() * sizeof(VelodynePoint)));

  const SyntheticScene other_seed(driving_config(8, 64, 192));
  EXPECT_NE(fa.rgb, other_seed.render(3).rgb);
  const SyntheticScene other_sequence(driving_config(7, 64, 192, 40, "01"));
  EXPECT_NE(fa.rgb, other_sequence.render(3).rgb);
  EXPECT_NE(a.world_from_cam0(5), other_sequence.world_from_cam0(5));
}

// ---- 2. geometry: GT depth + poses warp static surfaces, not moving cars --------------------

TEST(SyntheticScene, DepthAndPosesWarpStaticSurfaces) {
  const SyntheticScene scene(driving_config(0, 192, 640));
  // The frame with the most moving-car pixels among a few candidates.
  int best = -1, best_count = -1;
  for (int t = 0; t < 12; t += 3) {
    const SyntheticFrame f = scene.render(t);
    const int n = static_cast<int>(
        std::count(f.label.begin(), f.label.end(), static_cast<uint8_t>(Label::kMovingCar)));
    if (n > best_count) {
      best_count = n;
      best = t;
    }
  }
  ASSERT_GT(best_count, 100) << "no moving car in view";
  const SyntheticFrame target = scene.render(best), source = scene.render(best + 1);
  const WarpErrors e = warp_errors(scene, target, source, best, best + 1);
  ASSERT_GT(e.static_count, 20000);
  ASSERT_GT(e.moving_count, 100);
  EXPECT_LT(e.static_error, 0.03) << "frame " << best;
  EXPECT_GT(e.moving_error, 2.0 * e.static_error) << "frame " << best;
  EXPECT_GT(e.moving_error, 0.04) << "frame " << best;

  // Identity warp (a frame onto itself) is exact.
  const WarpErrors self = warp_errors(scene, target, target, best, best);
  EXPECT_LT(self.static_error, 1e-4);
}

// Camera 3 is the right colour camera, 0.54 m beside camera 2 on the rig (calib.txt's P2 and P3):
// a pixel of camera 2 at depth d shows the same surface at u - fx 0.54 / d in camera 3, with the
// same depth and colour (both render the same instant), away from occlusion edges.
TEST(SyntheticScene, CameraThreeIsTheRightCameraOfTheRig) {
  const SyntheticScene scene(driving_config(0, 96, 320));
  const SyntheticFrame left = scene.render(4), right = scene.render(4, 3);
  EXPECT_NE(left.rgb, right.rgb);
  const double fx = scene.intrinsics().fx, baseline = kSyntheticCam3OffsetX - kSyntheticCam2OffsetX;
  EXPECT_NEAR(baseline, 0.54, 1e-12);
  std::vector<double> depth_error, colour_error;
  for (int v = 0; v < left.height; ++v) {
    for (int u = 0; u < left.width; ++u) {
      const double d = left.depth[static_cast<size_t>(v) * left.width + u];
      if (d < 2 || d > 60) continue;
      const int u3 = static_cast<int>(std::lround(u - fx * baseline / d));
      if (u3 < 0 || u3 >= right.width) continue;
      const size_t a = static_cast<size_t>(v) * left.width + u, b = static_cast<size_t>(v) * right.width + u3;
      if (right.depth[b] <= 0) continue;
      depth_error.push_back(std::abs(right.depth[b] - d) / d);
      colour_error.push_back(std::abs(right.rgb[b * 3 + 1] - left.rgb[a * 3 + 1]));
    }
  }
  ASSERT_GT(depth_error.size(), 10000u);
  const auto median = [](std::vector<double> x) {
    std::nth_element(x.begin(), x.begin() + static_cast<long>(x.size() / 2), x.end());
    return x[x.size() / 2];
  };
  EXPECT_LT(median(depth_error), 0.02);
  EXPECT_LT(median(colour_error), 0.05);
  EXPECT_ANY_THROW(scene.render(4, 1));
}

// The optional grain (SceneConfig::low_texture_grain) textures the plain walls and trucks and
// nothing else: the same geometry, labels, poses and velodyne scans, the same colours away from
// those surfaces, and on them a change that varies from pixel to pixel around a zero mean.
TEST(SyntheticScene, LowTextureGrainTexturesOnlyPlainWallsAndTrucks) {
  SceneConfig grained_config = driving_config(0, 96, 320);
  grained_config.low_texture_grain = 0.4f;
  const SyntheticScene plain(driving_config(0, 96, 320)), grained(grained_config);
  auto low = [](uint8_t l) {
    return l == static_cast<uint8_t>(Label::kPlainWall) || l == static_cast<uint8_t>(Label::kTruck);
  };
  // Over the pixels whose 3x3 window is all plain wall or truck, with d = grained - plain: the
  // mean |d(u+1) - d(u)| (the grain itself; edges and shading cancel in d), the mean d and the
  // mean plain colour.
  double grain_variation = 0, mean_change = 0, mean_colour = 0;
  long interior = 0, far_away = 0, changed_far_away = 0;
  for (int t = 0; t < 40; t += 13) {
    const SyntheticFrame a = plain.render(t), b = grained.render(t);
    ASSERT_EQ(a.depth, b.depth) << "frame " << t;
    ASSERT_EQ(a.label, b.label) << "frame " << t;
    EXPECT_EQ(plain.world_from_cam2(t), grained.world_from_cam2(t));
    const auto va = plain.velodyne(t), vb = grained.velodyne(t);
    ASSERT_EQ(va.size(), vb.size());
    EXPECT_EQ(0, std::memcmp(va.data(), vb.data(), va.size() * sizeof(VelodynePoint)));
    const int H = a.height, W = a.width;
    for (int v = 1; v + 1 < H; ++v) {
      for (int u = 1; u + 1 < W; ++u) {
        int low_near = 0;  // plain-wall or truck labels in the 3x3 window (supersampling reach)
        for (int dv = -1; dv <= 1; ++dv) {
          for (int du = -1; du <= 1; ++du) low_near += low(a.label[(v + dv) * W + u + du]);
        }
        const size_t i = static_cast<size_t>(v * W + u) * 3;
        if (low_near == 0) {
          bool same = true;
          for (int c = 0; c < 3; ++c) same = same && a.rgb[i + c] == b.rgb[i + c];
          changed_far_away += !same;
          ++far_away;
        } else if (low_near == 9) {
          for (int c = 0; c < 3; ++c) {
            const double d = b.rgb[i + c] - a.rgb[i + c], d_next = b.rgb[i + 3 + c] - a.rgb[i + 3 + c];
            grain_variation += std::fabs(d_next - d);
            mean_change += d;
            mean_colour += a.rgb[i + c];
          }
          ++interior;
        }
      }
    }
  }
  ASSERT_GT(interior, 2000) << "too few plain-wall and truck pixels to compare";
  ASSERT_GT(far_away, 20000);
  // Away from those labels only a sub-pixel sliver of wall or truck, which one of a pixel's four
  // sub-samples hits but no pixel centre nearby, can change a colour: a handful of pixels, where
  // grain on another surface would change thousands.
  EXPECT_LE(changed_far_away, far_away / 2000) << "of " << far_away << " pixels away from walls and trucks";
  grain_variation /= 3.0 * interior;
  EXPECT_GT(grain_variation, 2e-3) << "the grain barely changes from pixel to pixel";
  EXPECT_LT(std::fabs(mean_change) / mean_colour, 0.03) << "the grain shifts the mean colour";
}

// ---- 3. velodyne agrees with the dense depth ------------------------------------------------

TEST(SyntheticScene, VelodyneAgreesWithDenseDepth) {
  const SyntheticScene scene(driving_config(3, 192, 640));
  const int frame = 5;
  const SyntheticFrame dense = scene.render(frame);
  const std::vector<VelodynePoint> points = scene.velodyne(frame);
  ASSERT_GT(points.size(), 30000u);
  const SyntheticIntrinsics& K = scene.intrinsics();
  // KITTI's projection P2 * Tr: cam2 = cam2_from_cam0 * Tr * p.
  const Mat4d cam2_from_velo =
      mat4_mul(inverse_rigid(synthetic_cam0_from_cam2()), synthetic_cam0_from_velodyne());
  int checked = 0, agree = 0;
  for (const VelodynePoint& p : points) {
    EXPECT_GE(p.reflectance, 0.f);
    EXPECT_LE(p.reflectance, 1.f);
    EXPECT_LE(std::sqrt(p.x * p.x + p.y * p.y + p.z * p.z), kSyntheticVelodyneMaxRange + 1e-3);
    const auto c = apply(cam2_from_velo, p.x, p.y, p.z);
    if (c[2] <= 0.5) continue;
    const int u = static_cast<int>(std::lround(K.fx * c[0] / c[2] + K.cx));
    const int v = static_cast<int>(std::lround(K.fy * c[1] / c[2] + K.cy));
    if (u < 0 || v < 0 || u >= K.width || v >= K.height) continue;
    const size_t i = static_cast<size_t>(v) * K.width + u;
    const auto label = static_cast<Label>(dense.label[i]);
    if (dense.depth[i] <= 0.f || label == Label::kMovingCar) continue;
    ++checked;
    if (std::fabs(c[2] - dense.depth[i]) < 0.03 * dense.depth[i]) ++agree;
  }
  ASSERT_GT(checked, 5000);
  EXPECT_GE(static_cast<double>(agree) / checked, 0.95) << agree << " of " << checked;
}

// ---- 4. make_synthetic in the KITTI layout --------------------------------------------------

TEST(MakeSynthetic, WritesKittiLayoutIdenticallyForAnyThreadCount) {
  SyntheticOptions options;
  options.sequences = {"00", "09"};
  options.frames = 5;
  options.height = 48;
  options.width = 160;
  options.seed = 11;
  options.threads = 1;
  const std::string one = temp_dir("t1"), two = temp_dir("t2");
  make_synthetic(one, options);
  options.threads = 2;
  make_synthetic(two, options);

  for (const std::string id : {"00", "09"}) {
    const std::string seq = one + "/sequences/" + id;
    EXPECT_EQ(count_files(seq + "/image_2", ".png"), 5u);
    EXPECT_EQ(count_files(seq + "/depth_2", ".png"), 5u);
    EXPECT_EQ(count_files(seq + "/label_2", ".png"), 5u);
    EXPECT_EQ(count_files(seq + "/velodyne", ".bin"), 5u);
    for (int f = 0; f < 5; ++f) {
      char name[16];
      std::snprintf(name, sizeof(name), "%06d", f);
      const cv::Mat image = cv::imread(seq + "/image_2/" + name + ".png", cv::IMREAD_UNCHANGED);
      ASSERT_EQ(image.type(), CV_8UC3);
      EXPECT_EQ(image.rows, 48);
      EXPECT_EQ(image.cols, 160);
      const cv::Mat depth = cv::imread(seq + "/depth_2/" + name + ".png", cv::IMREAD_UNCHANGED);
      ASSERT_EQ(depth.type(), CV_16UC1);
      EXPECT_EQ(depth.rows, 48);
      EXPECT_EQ(depth.cols, 160);
      const cv::Mat label = cv::imread(seq + "/label_2/" + name + ".png", cv::IMREAD_UNCHANGED);
      ASSERT_EQ(label.type(), CV_8UC1);
      EXPECT_EQ(label.size(), image.size());
      const auto velodyne_size = fs::file_size(seq + "/velodyne/" + name + ".bin");
      EXPECT_GT(velodyne_size, 0u);
      EXPECT_EQ(velodyne_size % 16, 0u);
    }
    const auto calib = lines_of(seq + "/calib.txt");
    ASSERT_EQ(calib.size(), 5u);
    const char* keys[] = {"P0: ", "P1: ", "P2: ", "P3: ", "Tr: "};
    for (int r = 0; r < 5; ++r) {
      EXPECT_EQ(calib[r].rfind(keys[r], 0), 0u) << calib[r];
      EXPECT_EQ(numbers_of(calib[r].substr(4)).size(), 12u) << calib[r];
    }
    const auto p2 = numbers_of(calib[2].substr(4));
    EXPECT_NEAR(p2[3] / p2[0], 0.06, 1e-9);  // T_cam2_from_cam0 = +0.06 m along x
    EXPECT_NEAR(p2[0], 0.58 * 160, 1e-9);
    EXPECT_NEAR(p2[2], 80, 1e-9);
    EXPECT_NEAR(p2[6], 24, 1e-9);
    const auto poses = lines_of(one + "/poses/" + id + ".txt");
    ASSERT_EQ(poses.size(), 5u);
    for (const auto& line : poses) EXPECT_EQ(numbers_of(line).size(), 12u) << line;
    const auto first = numbers_of(poses[0]);
    const double identity[12] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0};
    for (int k = 0; k < 12; ++k) EXPECT_NEAR(first[k], identity[k], 1e-6);
    const auto times = lines_of(seq + "/times.txt");
    ASSERT_EQ(times.size(), 5u);
    EXPECT_NEAR(numbers_of(times[4])[0], 0.4, 1e-9);
  }

  // The files hold exactly what the scene renders (RGB order, depth encoding, labels).
  SceneConfig config = driving_config(11, 48, 160, 5, "09");
  const SyntheticScene scene(config);
  const SyntheticFrame f = scene.render(2);
  const cv::Mat bgr = cv::imread(one + "/sequences/09/image_2/000002.png", cv::IMREAD_UNCHANGED);
  const cv::Mat depth = cv::imread(one + "/sequences/09/depth_2/000002.png", cv::IMREAD_UNCHANGED);
  const cv::Mat label = cv::imread(one + "/sequences/09/label_2/000002.png", cv::IMREAD_UNCHANGED);
  int mismatches = 0;
  for (int v = 0; v < 48; ++v) {
    for (int u = 0; u < 160; ++u) {
      const size_t i = static_cast<size_t>(v) * 160 + u;
      const cv::Vec3b px = bgr.at<cv::Vec3b>(v, u);
      for (int c = 0; c < 3; ++c) {
        mismatches += px[2 - c] != static_cast<int>(f.rgb[i * 3 + c] * 255.f + 0.5f);
      }
      const float d = f.depth[i];
      mismatches += depth.at<uint16_t>(v, u) != (d > 0 && d <= 255 ? std::lround(d * 256.0) : 0);
      mismatches += label.at<uint8_t>(v, u) != f.label[i];
    }
  }
  EXPECT_EQ(mismatches, 0);
  const auto poses = lines_of(one + "/poses/09.txt");
  const auto pose3 = numbers_of(poses[3]);
  const Mat4d expected = scene.world_from_cam0(3);
  for (int k = 0; k < 12; ++k)
    EXPECT_NEAR(pose3[k], expected[k], 1e-5 * (1 + std::fabs(expected[k])));
  // Velodyne file = the scan, float32 x, y, z, reflectance.
  const std::string bin = read_file(one + "/sequences/09/velodyne/000002.bin");
  const auto scan = scene.velodyne(2);
  ASSERT_EQ(bin.size(), scan.size() * 16);
  EXPECT_EQ(0, std::memcmp(bin.data(), scan.data(), bin.size()));

  EXPECT_EQ(tree(one), tree(two));
  fs::remove_all(one);
  fs::remove_all(two);
}

TEST(MakeSynthetic, WorkerErrorsReachTheCaller) {
  SyntheticOptions options;
  options.frames = 4;
  options.height = 32;
  options.width = 64;
  options.threads = 2;
  const std::string dir = temp_dir("err");
  // A directory where frame 2's image should go makes that write fail inside a worker.
  fs::create_directories(dir + "/sequences/00/image_2/000002.png");
  try {
    make_synthetic(dir, options);
    ADD_FAILURE() << "expected a write error";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("000002.png"), std::string::npos) << e.what();
  }
  fs::remove_all(dir);
}

// ---- 5. scene statistics --------------------------------------------------------------------

TEST(SyntheticScene, DrivingFramesLookLikeKitti) {
  for (const uint64_t seed : {0u, 1u, 2u}) {
    const SyntheticScene scene(driving_config(seed, 96, 320));
    for (const int frame : {0, 20}) {
      const SyntheticFrame f = scene.render(frame);
      std::map<Label, int> counts;
      std::vector<float> valid;
      for (size_t i = 0; i < f.label.size(); ++i) {
        ++counts[static_cast<Label>(f.label[i])];
        if (f.depth[i] > 0) valid.push_back(f.depth[i]);
        if (static_cast<Label>(f.label[i]) == Label::kSky) {
          EXPECT_EQ(f.depth[i], 0.f);
        } else {
          EXPECT_GT(f.depth[i], 0.f);
        }
      }
      SCOPED_TRACE("seed " + std::to_string(seed) + " frame " + std::to_string(frame));
      EXPECT_GT(counts[Label::kSky], 100);
      EXPECT_GT(counts[Label::kRoad], 3000);
      EXPECT_GT(counts[Label::kFacade] + counts[Label::kPlainWall], 2000);
      ASSERT_FALSE(valid.empty());
      std::nth_element(valid.begin(), valid.begin() + valid.size() / 2, valid.end());
      const float median = valid[valid.size() / 2];
      EXPECT_GT(median, 5.f);
      EXPECT_LT(median, 40.f);
      for (const float x : f.rgb) {
        ASSERT_GE(x, 0.f);
        ASSERT_LE(x, 1.f);
      }
    }
    for (int t = 0; t + 1 < scene.frames(); ++t) {
      const Mat4d a = scene.world_from_cam0(t), b = scene.world_from_cam0(t + 1);
      const double step = std::hypot(b[3] - a[3], b[7] - a[7], b[11] - a[11]);
      EXPECT_GE(step, 0.5) << "frame " << t;
      EXPECT_LE(step, 1.0) << "frame " << t;
      EXPECT_NEAR(b[7], 0.0, 1e-9);  // the camera stays 1.65 m above the road
    }
  }
}

TEST(SyntheticScene, KittiConventions) {
  const SyntheticIntrinsics K = synthetic_intrinsics(192, 640);
  EXPECT_DOUBLE_EQ(K.fx, 0.58 * 640);
  EXPECT_DOUBLE_EQ(K.fy, 0.58 * 640);
  EXPECT_DOUBLE_EQ(K.cx, 320);
  EXPECT_DOUBLE_EQ(K.cy, 96);
  const Mat4d c02 = synthetic_cam0_from_cam2();
  EXPECT_DOUBLE_EQ(c02[3], -0.06);
  // Tr maps velodyne forward (x) to camera forward (z), left (y) to -x, up (z) to -y.
  const Mat4d tr = synthetic_cam0_from_velodyne();
  const auto forward = apply(tr, 1, 0, 0), left = apply(tr, 0, 1, 0), up = apply(tr, 0, 0, 1);
  EXPECT_NEAR(forward[2] - tr[11], 1, 1e-12);
  EXPECT_NEAR(left[0] - tr[3], -1, 1e-12);
  EXPECT_NEAR(up[1] - tr[7], -1, 1e-12);
  EXPECT_DOUBLE_EQ(tr[7], -0.08);
  EXPECT_DOUBLE_EQ(tr[11], -0.27);
  // world_from_cam2 = world_from_cam0 * cam0_from_cam2.
  const SyntheticScene scene(driving_config(4, 32, 64, 10));
  const Mat4d expected = mat4_mul(scene.world_from_cam0(6), c02), actual = scene.world_from_cam2(6);
  for (int k = 0; k < 16; ++k) EXPECT_NEAR(actual[k], expected[k], 1e-12);
  // The road is the plane y = 1.65 below every camera: a bottom-row pixel's point lies on it.
  const SyntheticFrame f = scene.render(6);
  const int u = 32, v = 31;
  const size_t i = static_cast<size_t>(v) * 64 + u;
  ASSERT_EQ(static_cast<Label>(f.label[i]), Label::kRoad);
  const SyntheticIntrinsics& k = scene.intrinsics();
  const double z = f.depth[i];
  const auto world = apply(actual, z * (u - k.cx) / k.fx, z * (v - k.cy) / k.fy, z);
  EXPECT_NEAR(world[1], kSyntheticCameraHeight, 1e-3);
}

// ---- 6. option validation -------------------------------------------------------------------

TEST(SyntheticOptions, DefaultsAreValid) {
  EXPECT_NO_THROW(SyntheticOptions().Check());
  EXPECT_NO_THROW(SceneConfig().Check());
}

TEST(SyntheticOptions, RejectsBadValues) {
  auto check = [](const std::function<void(SyntheticOptions&)>& edit, const std::string& field) {
    SyntheticOptions options;
    edit(options);
    expect_invalid([&] { options.Check(); }, field);
    expect_invalid([&] { make_synthetic(temp_dir("never"), options); }, field);
  };
  check([](SyntheticOptions& o) { o.frames = 2; }, "frames");
  check([](SyntheticOptions& o) { o.preset = "city"; }, "preset");
  check([](SyntheticOptions& o) { o.format = "tum"; }, "format");
  check([](SyntheticOptions& o) { o.format = "dtu"; }, "format");  // dtu needs preset indoor
  check([](SyntheticOptions& o) { o.sequences = {"7"}; }, "sequences");
  check([](SyntheticOptions& o) { o.sequences = {"ab"}; }, "sequences");
  check([](SyntheticOptions& o) { o.sequences = {"01", "01"}; }, "sequences");
  check([](SyntheticOptions& o) { o.sequences = {}; }, "sequences");
  check([](SyntheticOptions& o) { o.height = 31; }, "height");
  check([](SyntheticOptions& o) { o.width = 16; }, "width");
  check([](SyntheticOptions& o) { o.threads = -1; }, "threads");
  check([](SyntheticOptions& o) { o.low_texture_grain = -0.1f; }, "low_texture_grain");
  check([](SyntheticOptions& o) { o.low_texture_grain = 1.5f; }, "low_texture_grain");
  check([](SyntheticOptions& o) { o.low_texture_grain = std::nanf(""); }, "low_texture_grain");
  check([](SyntheticOptions& o) { o.preset = "indoor"; o.low_texture_grain = 0.2f; }, "low_texture_grain");
  SyntheticOptions dtu;
  dtu.preset = "indoor";
  dtu.format = "dtu";
  EXPECT_NO_THROW(dtu.Check());

  SceneConfig config;
  config.sequence = "123";
  expect_invalid([&] { SyntheticScene scene(config); }, "sequence");
  config = SceneConfig();
  config.preset = "";
  expect_invalid([&] { SyntheticScene scene(config); }, "preset");
  for (const float bad : {2.f, -0.1f, std::nanf("")}) {
    config = SceneConfig();
    config.low_texture_grain = bad;
    expect_invalid([&] { SyntheticScene scene(config); }, "low_texture_grain");
  }
  config = SceneConfig();
  config.preset = "indoor";
  config.low_texture_grain = 0.2f;
  expect_invalid([&] { SyntheticScene scene(config); }, "low_texture_grain");
  const SyntheticScene scene(driving_config(0, 32, 32, 3));
  expect_invalid([&] { scene.render(3); }, "frame");
  expect_invalid([&] { scene.world_from_cam0(-1); }, "frame");
}

// ---- 7. DTU layout --------------------------------------------------------------------------

TEST(MakeSynthetic, WritesDtuLayout) {
  SyntheticOptions options;
  options.preset = "indoor";
  options.format = "dtu";
  options.sequences = {"01", "12"};
  options.frames = 4;
  options.height = 64;
  options.width = 80;
  options.seed = 5;
  options.threads = 2;
  const std::string dir = temp_dir("dtu");
  make_synthetic(dir, options);
  EXPECT_FALSE(fs::exists(dir + "/sequences"));
  EXPECT_EQ(count_files(dir + "/Cameras", ".txt"), 5u);  // 4 cams + pair.txt

  SceneConfig config;
  config.preset = "indoor";
  config.seed = 5;
  config.sequence = "12";
  config.frames = 4;
  config.height = 64;
  config.width = 80;
  const SyntheticScene scene(config);
  for (int view = 0; view < 4; ++view) {
    char name[64];
    std::snprintf(name, sizeof(name), "/Cameras/%08d_cam.txt", view);
    const auto lines = lines_of(dir + name);
    ASSERT_GE(lines.size(), 11u);
    EXPECT_EQ(lines[0], "extrinsic");
    EXPECT_EQ(lines[5], "");
    EXPECT_EQ(lines[6], "intrinsic");
    EXPECT_EQ(lines[10], "");
    std::vector<double> extrinsic;
    for (int r = 1; r <= 4; ++r) {
      const auto row = numbers_of(lines[r]);
      ASSERT_EQ(row.size(), 4u);
      extrinsic.insert(extrinsic.end(), row.begin(), row.end());
    }
    const Mat4d cam_from_world = inverse_rigid(scene.world_from_cam2(view));
    for (int k = 0; k < 16; ++k) EXPECT_NEAR(extrinsic[k], cam_from_world[k], 1e-7);
    std::vector<double> intrinsic;
    for (int r = 7; r <= 9; ++r) {
      const auto row = numbers_of(lines[r]);
      ASSERT_EQ(row.size(), 3u);
      intrinsic.insert(intrinsic.end(), row.begin(), row.end());
    }
    const SyntheticIntrinsics& K = scene.intrinsics();
    const double expected_k[9] = {K.fx / 4, 0, K.cx / 4, 0, K.fy / 4, K.cy / 4, 0, 0, 1};
    for (int k = 0; k < 9; ++k) EXPECT_NEAR(intrinsic[k], expected_k[k], 1e-7);
    const auto range = numbers_of(lines[11]);
    ASSERT_EQ(range.size(), 2u);
    EXPECT_DOUBLE_EQ(range[0], kDtuDepthMin);
    EXPECT_DOUBLE_EQ(range[1], kDtuDepthInterval);

    for (int light = 0; light < 7; ++light) {
      std::snprintf(name, sizeof(name), "/Rectified/scan12_train/rect_%03d_%d_r5000.png", view + 1,
                    light);
      ASSERT_TRUE(fs::exists(dir + name)) << name;
    }
    std::snprintf(name, sizeof(name), "/Rectified/scan1_train/rect_%03d_3_r5000.png", view + 1);
    EXPECT_TRUE(fs::exists(dir + name)) << name;
    std::snprintf(name, sizeof(name), "/Rectified/scan12_train/rect_%03d_3_r5000.png", view + 1);
    const cv::Mat image = cv::imread(dir + name, cv::IMREAD_UNCHANGED);
    ASSERT_EQ(image.type(), CV_8UC3);
    EXPECT_EQ(image.rows, 64);
    EXPECT_EQ(image.cols, 80);

    std::snprintf(name, sizeof(name), "/Depths/scan12_train/depth_map_%04d.pfm", view);
    int height = 0, width = 0;
    const std::vector<float> depth = read_pfm(dir + name, &height, &width);
    ASSERT_EQ(height, 64);
    ASSERT_EQ(width, 80);
    const SyntheticFrame f = scene.render(view);
    EXPECT_EQ(depth, f.depth);
    // The cam file's depth range covers every visible surface.
    int valid = 0;
    for (const float d : f.depth) {
      if (d <= 0) continue;
      ++valid;
      EXPECT_GE(d, kDtuDepthMin);
      EXPECT_LE(d, kDtuDepthMin + 192 * kDtuDepthInterval);
    }
    EXPECT_GT(valid, 64 * 80 * 9 / 10);
    int objects = 0;
    for (const uint8_t l : f.label) objects += l == static_cast<uint8_t>(Label::kObject);
    EXPECT_GT(objects, 64 * 80 / 20);
    std::snprintf(name, sizeof(name), "/Depths/scan12_train/depth_visual_%04d.png", view);
    const cv::Mat mask = cv::imread(dir + name, cv::IMREAD_UNCHANGED);
    ASSERT_EQ(mask.type(), CV_8UC1);
    EXPECT_EQ(mask.at<uint8_t>(32, 40), f.depth[32 * 80 + 40] > 0 ? 255 : 0);
  }
  const auto pair = lines_of(dir + "/Cameras/pair.txt");
  ASSERT_EQ(pair.size(), 9u);
  EXPECT_EQ(pair[0], "4");
  EXPECT_EQ(numbers_of(pair[2])[0], 3);  // 3 source views for 4 views in all
  fs::remove_all(dir);
}

TEST(MakeSynthetic, IndoorInKittiLayout) {
  SyntheticOptions options;
  options.preset = "indoor";
  options.frames = 3;
  options.height = 32;
  options.width = 48;
  options.threads = 1;
  const std::string dir = temp_dir("indoor");
  make_synthetic(dir, options);
  EXPECT_EQ(count_files(dir + "/sequences/00/image_2", ".png"), 3u);
  EXPECT_EQ(count_files(dir + "/sequences/00/velodyne", ".bin"), 3u);
  EXPECT_EQ(lines_of(dir + "/poses/00.txt").size(), 3u);
  fs::remove_all(dir);
}

}  // namespace
}  // namespace fd::data
