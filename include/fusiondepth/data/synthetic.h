// Deterministic ray-cast synthetic datasets (no torch, no OpenCV in this header).
//
// Two presets:
//  - "driving": a KITTI-like drive down a gently curving street (road with markings, sidewalks,
//    facades, parked cars and trucks, poles, sky, 2-4 independently moving cars), written in the
//    KITTI odometry layout with GT depth (depth_2), semantic labels (label_2) and velodyne scans.
//  - "indoor": an object-centric scene (textured boxes and spheres on a textured floor in front
//    of a textured backdrop) seen from cameras on an arc, written in the DTU training layout
//    (format "dtu") or in the KITTI layout (format "kitti").
//
// Conventions (all of them fixed; the rest of the project relies on them):
//  - Camera frames: x right, y down, z forward. World frame: y down; for "driving" the road is the
//    plane y = +kSyntheticCameraHeight and world_from_cam0(0) is the identity.
//  - Pixel convention: integer pixel coordinates are pixel centres. The depth and label of pixel
//    (u, v) come from the single ray through ((u - cx) / fx, (v - cy) / fy, 1); the RGB value is
//    the mean of 4 rays at (u +- 0.25, v +- 0.25) (2x2 supersampling).
//  - K of the written image size: fx = fy = 0.58 * W, cx = W / 2, cy = H / 2.
//  - Rendered images are those of camera 2 ("image_2"), whose centre is at x = -0.06 m in cam0:
//    world_from_cam2 = world_from_cam0 * cam0_from_cam2, cam0_from_cam2 = translation (-0.06, 0,
//    0); KITTI's P2 = K [I | (0.06 fx, 0, 0)].
//  - Depth is the z-depth in the camera frame, metres; 0 = no surface (sky, or ground beyond the
//    preset's far limit: 200 m driving, 20 m indoor). Objects farther than 150 m are not drawn.
//  - Velodyne frame: x forward, y left, z up; cam0_from_velodyne = KITTI's "Tr".
//  - Determinism: the same seed and options give byte-identical files on every run and for every
//    thread count (own PRNG and hash noise; no std distributions).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "fusiondepth/geometry/rigid.h"

namespace fd::data {

// Semantic classes of label_2 (one byte per pixel).
enum class SyntheticLabel : uint8_t {
  kSky = 0,         // no surface; depth 0
  kRoad = 1,        // asphalt, markings and parking strip
  kSidewalk = 2,    // paving beyond the kerb
  kFacade = 3,      // textured building facade
  kPlainWall = 4,   // large low-texture wall
  kParkedCar = 5,   // static car (body + cabin)
  kTruck = 6,       // static truck, uniform colour (low texture)
  kPole = 7,        // thin pole on the sidewalk
  kMovingCar = 8,   // independently moving car (violates the static-scene assumption)
  kObject = 9,      // indoor: foreground object
  kBackground = 10  // indoor: floor and backdrop
};
inline constexpr int kNumSyntheticLabels = 11;

// Row-major 4x4 rigid transform `a_from_b` (maps points in frame b to frame a).
using Mat4d = geometry::Mat4d;

// Pinhole intrinsics in pixels at (width, height), pixel-centre convention (see above).
struct SyntheticIntrinsics {
  double fx = 0, fy = 0, cx = 0, cy = 0;
  int width = 0, height = 0;
};

inline constexpr double kSyntheticCameraHeight = 1.65;  // metres, cam0 above the road (driving)
inline constexpr double kSyntheticCam2OffsetX = -0.06;  // metres, camera-2 centre x in cam0
inline constexpr double kSyntheticCam3OffsetX = 0.48;   // metres, camera-3 centre x in cam0
inline constexpr double kSyntheticFrameInterval = 0.1;  // seconds between frames (times.txt)
inline constexpr double kSyntheticVelodyneMaxRange = 120.0;  // metres
// DTU cam files: depth_min and depth_interval (metres). For images with H <= W the z-depths of
// all visible indoor surfaces lie within [kDtuDepthMin, kDtuDepthMin + 192 * kDtuDepthInterval]
// (measured: about 0.55 .. 3.22 m).
inline constexpr double kDtuDepthMin = 0.5;
inline constexpr double kDtuDepthInterval = 0.015;

// K for an image of the given size (fx = fy = 0.58 W, cx = W/2, cy = H/2).
SyntheticIntrinsics synthetic_intrinsics(int height, int width);
// Translation (-0.06, 0, 0).
Mat4d synthetic_cam0_from_cam2();
Mat4d synthetic_cam0_from_cam3();
// KITTI "Tr": rotation rows [0,-1,0],[0,0,-1],[1,0,0], translation (0, -0.08, -0.27).
Mat4d synthetic_cam0_from_velodyne();

// One rendered view (camera 2). Buffers are row-major.
struct SyntheticFrame {
  int height = 0, width = 0;
  std::vector<float> rgb;      // [H,W,3], RGB in [0,1]
  std::vector<float> depth;    // [H,W], metres, z-depth in the camera frame, 0 = no surface
  std::vector<uint8_t> label;  // [H,W], SyntheticLabel values
};

// One velodyne return in the velodyne frame (x forward, y left, z up), metres.
struct VelodynePoint {
  float x = 0, y = 0, z = 0;
  float reflectance = 0;  // [0,1], by material
};

// What defines one synthetic sequence.
struct SceneConfig {
  // "driving" or "indoor".
  std::string preset = "driving";
  // Scene seed (mixed with the sequence id: different ids give different scenes).
  uint64_t seed = 0;
  // Two-digit sequence id "00".."99".
  std::string sequence = "00";
  // Number of frames of the camera path, in [1, 100000].
  int frames = 40;
  // Rendered image size in pixels, each in [32, 8192].
  int height = 192;
  int width = 640;
  // Driving only: amplitude of a fine albedo grain (value noise at 0.3, 0.12 and 0.048 m, faded
  // with distance like every texture) on the plain walls and trucks, in [0, 1]; 0 (default) = the
  // nearly uniform surfaces of the scene as it always was, byte for byte. The geometry and every
  // other surface are the same for any value.
  float low_texture_grain = 0.f;

  // Throws std::invalid_argument naming the field, the value and the rule.
  void Check() const;
};

// A generated scene and its camera path. Immutable after construction; all methods are const and
// safe to call from several threads at once.
class SyntheticScene {
 public:
  explicit SyntheticScene(const SceneConfig& config);
  ~SyntheticScene();
  SyntheticScene(SyntheticScene&&) noexcept;
  SyntheticScene& operator=(SyntheticScene&&) noexcept;

  const SceneConfig& config() const;
  int frames() const;
  // K of camera 2 at (width, height) (cam0 has the same K).
  const SyntheticIntrinsics& intrinsics() const;
  // Pose of cam0 (KITTI poses file), frame in [0, frames).
  Mat4d world_from_cam0(int frame) const;
  // Pose of camera 2 (the rendered camera) = world_from_cam0 * cam0_from_cam2.
  Mat4d world_from_cam2(int frame) const;
  // Renders camera 2 (or 3, the right colour camera of the rig, calib.txt's P3) at `frame`: RGB
  // (2x2 supersampled), depth and labels.
  SyntheticFrame render(int frame, int camera = 2) const;
  // Simulated 64-beam scan at `frame`: elevations +2 .. -24.8 deg, 0.35 deg azimuth step over
  // 360 deg, returns up to kSyntheticVelodyneMaxRange. Points in the velodyne frame.
  std::vector<VelodynePoint> velodyne(int frame) const;

  struct Model;  // scene internals (src/data/scene/model.h)

 private:
  std::unique_ptr<const Model> model_;
};

struct SyntheticOptions {
  // Scene preset: "driving" | "indoor".
  std::string preset = "driving";
  // Output layout: "kitti" (any preset) | "dtu" (preset "indoor" only).
  std::string format = "kitti";
  // Two-digit sequence ids "00".."99" (distinct). DTU: "01" -> scan1.
  std::vector<std::string> sequences = {"00"};
  // Frames per sequence, in [3, 100000]; DTU: views per scan.
  int frames = 40;
  // Output image size in pixels (>= 32 each, <= 8192).
  int height = 192, width = 640;
  // Scene seed; the same seed and options give byte-identical output.
  uint64_t seed = 0;
  // Worker threads; 0 = std::thread::hardware_concurrency().
  int threads = 0;
  // Write velodyne scans (format "kitti" only; ignored for "dtu").
  bool velodyne = true;
  // SceneConfig::low_texture_grain (driving), in [0, 1].
  float low_texture_grain = 0.f;
  // Also write camera 3, the right colour camera, as sequences/SS/image_3 (format "kitti").
  bool stereo = false;

  // Throws std::invalid_argument naming the field, the value and the rule.
  void Check() const;
};

// Writes the dataset under out_dir (created if needed). Deterministic for a given seed regardless
// of the thread count. Throws on bad options (std::invalid_argument) and on any failed write
// (fd::core::FileError naming the path); an exception in a worker thread reaches the caller.
//
// format "kitti", per sequence SS and frame NNNNNN:
//   sequences/SS/image_2/NNNNNN.png  8-bit RGB
//   sequences/SS/image_3/NNNNNN.png  8-bit RGB of camera 3 (stereo only)
//   sequences/SS/depth_2/NNNNNN.png  16-bit, round(depth_m * 256), 0 = no data (depth > 255 m -> 0)
//   sequences/SS/label_2/NNNNNN.png  8-bit single channel, SyntheticLabel
//   sequences/SS/velodyne/NNNNNN.bin float32 x, y, z, reflectance (velodyne frame), if velodyne
//   sequences/SS/calib.txt           P0..P3 and Tr, 12 numbers each ("%e")
//   sequences/SS/times.txt           one time per line, 0.1 s per frame ("%e")
//   poses/SS.txt                     world_from_cam0, 12 numbers (3x4 row-major) per line ("%e")
// format "dtu" (preset indoor; the camera arc is the same for every scan, as in DTU):
//   Cameras/NNNNNNNN_cam.txt  "extrinsic", 4x4 cam2_from_world, "intrinsic", 3x3 K at 1/4 of the
//                             written image resolution (as DTU: loaders multiply by 4), then
//                             "kDtuDepthMin kDtuDepthInterval"
//   Cameras/pair.txt          MVSNet view selection (up to 10 source views per reference view)
//   Rectified/scanN_train/rect_VVV_L_r5000.png   VVV = view + 1 (001..), L = light 0..6 (light 3 is
//                             the nominal render; the others scale its brightness by 0.7..1.2)
//   Depths/scanN_train/depth_map_VVVV.pfm        float32 z-depth (metres, 0 = none) at the SAME
//                             resolution as the images (unlike DTU's 1/4), VVVV = view (0000..)
//   Depths/scanN_train/depth_visual_VVVV.png     8-bit mask, 255 where depth > 0
void make_synthetic(const std::string& out_dir, const SyntheticOptions& options);

}  // namespace fd::data
