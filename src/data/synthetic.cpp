// make_synthetic: options, the KITTI and DTU writers and the multi-threaded frame loop.
// The scenes themselves are in synthetic_scene.cpp.

#include "fusiondepth/data/synthetic.h"

#include <algorithm>
#include <array>
#include <atomic>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <exception>
#include <filesystem>
#include <mutex>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <thread>
#include <utility>

#include "fusiondepth/core/check.h"
#include "fusiondepth/core/progress.h"
#include "fusiondepth/geometry/rigid.h"
#include "fusiondepth/io/text.h"

namespace fd::data {
namespace {

namespace fs = std::filesystem;

// DTU lights 0..6: brightness of each relative to the nominal render (light 3).
constexpr float kDtuLightGain[7] = {0.7f, 0.8f, 0.9f, 1.0f, 1.07f, 1.14f, 1.2f};

bool is_two_digit_id(const std::string& id) {
  return id.size() == 2 && std::isdigit(static_cast<unsigned char>(id[0])) &&
         std::isdigit(static_cast<unsigned char>(id[1]));
}

std::string join_path(const std::string& a, const std::string& b) {
  return (fs::path(a) / b).string();
}

std::string printf_string(const char* format, int value) {
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), format, value);
  return buffer;
}

void make_dirs(const std::string& path) {
  std::error_code error;
  fs::create_directories(path, error);
  FD_CHECK_FILE(!error, "cannot create directory ", path, ": ", error.message());
}

// Writes bytes to path (binary), checking open, write and close.
void write_bytes(const std::string& path, const void* data, size_t size) {
  io::write_file_atomic(path, std::string(static_cast<const char*>(data), size), /*durable=*/false);
}

void write_text(const std::string& path, const std::string& text) {
  write_bytes(path, text.data(), text.size());
}

void write_png(const std::string& path, const cv::Mat& image) {
  std::vector<uchar> bytes;
  bool ok = false;
  try {
    ok = cv::imencode(".png", image, bytes);
  } catch (const cv::Exception& e) {
    FD_CHECK_FILE(false, "cannot write ", path, ": ", e.what());
  }
  FD_CHECK_FILE(ok, "cannot write ", path, ": PNG encoding failed");
  write_bytes(path, bytes.data(), bytes.size());
}

// Numbers in "%e" separated by single spaces.
std::string format_numbers(const double* values, int count) {
  std::string line;
  char buffer[32];
  for (int i = 0; i < count; ++i) {
    std::snprintf(buffer, sizeof(buffer), "%e", values[i]);
    if (i > 0) line += ' ';
    line += buffer;
  }
  return line;
}

// Appends the little-endian bytes of a float32.
void append_float_le(std::vector<unsigned char>& out, float value) {
  uint32_t bits;
  std::memcpy(&bits, &value, sizeof(bits));
  for (int i = 0; i < 4; ++i) out.push_back(static_cast<unsigned char>((bits >> (8 * i)) & 0xffu));
}

// 8-bit BGR image for cv::imwrite from RGB in [0,1], times `gain`.
cv::Mat bgr8(const SyntheticFrame& frame, float gain = 1.f) {
  cv::Mat image(frame.height, frame.width, CV_8UC3);
  for (int v = 0; v < frame.height; ++v) {
    auto* row = image.ptr<uint8_t>(v);
    const float* rgb = frame.rgb.data() + static_cast<size_t>(v) * frame.width * 3;
    for (int u = 0; u < frame.width; ++u) {
      for (int c = 0; c < 3; ++c) {
        const float x = std::min(1.f, std::max(0.f, gain * rgb[3 * u + c]));
        row[3 * u + (2 - c)] = static_cast<uint8_t>(x * 255.f + 0.5f);
      }
    }
  }
  return image;
}

// 16-bit depth PNG: round(depth * 256), 0 = no data; depth > 255 m -> 0.
cv::Mat depth16(const SyntheticFrame& frame) {
  cv::Mat image(frame.height, frame.width, CV_16UC1);
  for (int v = 0; v < frame.height; ++v) {
    auto* row = image.ptr<uint16_t>(v);
    const float* depth = frame.depth.data() + static_cast<size_t>(v) * frame.width;
    for (int u = 0; u < frame.width; ++u) {
      const float d = depth[u];
      row[u] = (d > 0.f && d <= 255.f) ? static_cast<uint16_t>(std::lround(d * 256.0)) : 0;
    }
  }
  return image;
}

cv::Mat label8(const SyntheticFrame& frame) {
  cv::Mat image(frame.height, frame.width, CV_8UC1);
  std::memcpy(image.data, frame.label.data(), frame.label.size());
  return image;
}

void write_velodyne(const std::string& path, const std::vector<VelodynePoint>& points) {
  std::vector<unsigned char> bytes;
  bytes.reserve(points.size() * 16);
  for (const VelodynePoint& p : points) {
    append_float_le(bytes, p.x);
    append_float_le(bytes, p.y);
    append_float_le(bytes, p.z);
    append_float_le(bytes, p.reflectance);
  }
  write_bytes(path, bytes.data(), bytes.size());
}

// Single-channel little-endian PFM, rows bottom-to-top.
void write_pfm(const std::string& path, const std::vector<float>& image, int height, int width) {
  char header[64];
  const int n = std::snprintf(header, sizeof(header), "Pf\n%d %d\n-1\n", width, height);
  std::vector<unsigned char> bytes(header, header + n);
  bytes.reserve(bytes.size() + static_cast<size_t>(height) * width * 4);
  for (int v = height - 1; v >= 0; --v) {
    for (int u = 0; u < width; ++u)
      append_float_le(bytes, image[static_cast<size_t>(v) * width + u]);
  }
  write_bytes(path, bytes.data(), bytes.size());
}

// ---- KITTI layout ----------------------------------------------------------------------------

std::string kitti_calib(const SyntheticIntrinsics& K) {
  std::string text;
  const double offsets[4] = {0.0, -0.54, -kSyntheticCam2OffsetX, -kSyntheticCam3OffsetX};  // P[0,3] / fx
  for (int i = 0; i < 4; ++i) {
    const double P[12] = {K.fx, 0, K.cx, offsets[i] * K.fx, 0, K.fy, K.cy, 0, 0, 0, 1, 0};
    text += "P" + std::to_string(i) + ": " + format_numbers(P, 12) + "\n";
  }
  const Mat4d Tr = synthetic_cam0_from_velodyne();
  text += "Tr: " + format_numbers(Tr.data(), 12) + "\n";
  return text;
}

void write_kitti_sequence_files(const std::string& out_dir, const std::string& id,
                                const SyntheticScene& scene, bool velodyne, bool stereo) {
  const std::string seq_dir = join_path(join_path(out_dir, "sequences"), id);
  for (const char* sub : {"image_2", "depth_2", "label_2"}) make_dirs(join_path(seq_dir, sub));
  if (stereo) make_dirs(join_path(seq_dir, "image_3"));
  if (velodyne) make_dirs(join_path(seq_dir, "velodyne"));
  make_dirs(join_path(out_dir, "poses"));
  write_text(join_path(seq_dir, "calib.txt"), kitti_calib(scene.intrinsics()));
  std::string times, poses;
  char buffer[32];
  for (int f = 0; f < scene.frames(); ++f) {
    std::snprintf(buffer, sizeof(buffer), "%e\n", f * kSyntheticFrameInterval);
    times += buffer;
    const Mat4d pose = scene.world_from_cam0(f);
    poses += format_numbers(pose.data(), 12) + "\n";
  }
  write_text(join_path(seq_dir, "times.txt"), times);
  write_text(join_path(join_path(out_dir, "poses"), id + ".txt"), poses);
}

void write_kitti_frame(const std::string& out_dir, const std::string& id,
                       const SyntheticScene& scene, int frame, bool velodyne, bool stereo) {
  const std::string seq_dir = join_path(join_path(out_dir, "sequences"), id);
  const std::string name = printf_string("%06d", frame);
  const SyntheticFrame rendered = scene.render(frame);
  write_png(join_path(join_path(seq_dir, "image_2"), name + ".png"), bgr8(rendered));
  write_png(join_path(join_path(seq_dir, "depth_2"), name + ".png"), depth16(rendered));
  write_png(join_path(join_path(seq_dir, "label_2"), name + ".png"), label8(rendered));
  if (stereo) write_png(join_path(join_path(seq_dir, "image_3"), name + ".png"), bgr8(scene.render(frame, 3)));
  if (velodyne) {
    write_velodyne(join_path(join_path(seq_dir, "velodyne"), name + ".bin"), scene.velodyne(frame));
  }
}

// ---- DTU layout -----------------------------------------------------------------------------

std::string scan_name(const std::string& id) {
  return "scan" + std::to_string(std::stoi(id)) + "_train";
}

std::string format_plain(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%.9g", value == 0.0 ? 0.0 : value);  // no "-0"
  return buffer;
}

std::string dtu_cam_text(const SyntheticScene& scene, int view) {
  const Mat4d cam_from_world = geometry::inverse_rigid(scene.world_from_cam2(view));
  const SyntheticIntrinsics& K = scene.intrinsics();
  std::string text = "extrinsic\n";
  for (int i = 0; i < 4; ++i) {
    for (int j = 0; j < 4; ++j)
      text += format_plain(cam_from_world[i * 4 + j]) + (j < 3 ? " " : "\n");
  }
  // DTU's cam files hold K at 1/4 of the image resolution (loaders multiply by 4).
  const double k[9] = {K.fx / 4, 0, K.cx / 4, 0, K.fy / 4, K.cy / 4, 0, 0, 1};
  text += "\nintrinsic\n";
  for (int i = 0; i < 3; ++i) {
    for (int j = 0; j < 3; ++j) text += format_plain(k[i * 3 + j]) + (j < 2 ? " " : "\n");
  }
  text += "\n" + format_plain(kDtuDepthMin) + " " + format_plain(kDtuDepthInterval) + "\n";
  return text;
}

// MVSNet's pair.txt: for each reference view, up to 10 source views by viewing-direction angle.
std::string dtu_pair_text(const SyntheticScene& scene) {
  const int n = scene.frames();
  std::vector<std::array<double, 3>> axes(n);
  for (int i = 0; i < n; ++i) {
    const Mat4d pose = scene.world_from_cam2(i);
    axes[i] = {pose[2], pose[6], pose[10]};
  }
  std::string text = std::to_string(n) + "\n";
  for (int i = 0; i < n; ++i) {
    std::vector<std::pair<double, int>> others;
    for (int j = 0; j < n; ++j) {
      if (j == i) continue;
      const double c = axes[i][0] * axes[j][0] + axes[i][1] * axes[j][1] + axes[i][2] * axes[j][2];
      others.emplace_back(
          std::acos(std::min(1.0, std::max(-1.0, c))) * 180.0 / 3.14159265358979323846, j);
    }
    std::sort(others.begin(), others.end());
    const int count = std::min<int>(10, static_cast<int>(others.size()));
    text += std::to_string(i) + "\n" + std::to_string(count);
    char buffer[48];
    for (int k = 0; k < count; ++k) {
      std::snprintf(buffer, sizeof(buffer), " %d %.2f", others[k].second,
                    1000.0 / (1.0 + others[k].first));
      text += buffer;
    }
    text += "\n";
  }
  return text;
}

void write_dtu_frame(const std::string& out_dir, const std::string& id, const SyntheticScene& scene,
                     int view) {
  const std::string scan = scan_name(id);
  const SyntheticFrame rendered = scene.render(view);
  const std::string rect_dir = join_path(join_path(out_dir, "Rectified"), scan);
  for (int light = 0; light < 7; ++light) {
    char name[64];
    std::snprintf(name, sizeof(name), "rect_%03d_%d_r5000.png", view + 1, light);
    write_png(join_path(rect_dir, name), bgr8(rendered, kDtuLightGain[light]));
  }
  const std::string depth_dir = join_path(join_path(out_dir, "Depths"), scan);
  write_pfm(join_path(depth_dir, printf_string("depth_map_%04d.pfm", view)), rendered.depth,
            rendered.height, rendered.width);
  cv::Mat mask(rendered.height, rendered.width, CV_8UC1);
  for (size_t i = 0; i < rendered.depth.size(); ++i)
    mask.data[i] = rendered.depth[i] > 0.f ? 255 : 0;
  write_png(join_path(depth_dir, printf_string("depth_visual_%04d.png", view)), mask);
}

}  // namespace

void SyntheticOptions::Check() const {
  FD_CHECK_ARG(preset == "driving" || preset == "indoor", "synthetic option preset = '", preset,
               "': must be 'driving' or 'indoor'");
  FD_CHECK_ARG(format == "kitti" || format == "dtu", "synthetic option format = '", format,
               "': must be 'kitti' or 'dtu'");
  FD_CHECK_ARG(format != "dtu" || preset == "indoor",
               "synthetic option format = 'dtu' needs preset ", "'indoor' (preset = '", preset,
               "')");
  FD_CHECK_ARG(!sequences.empty(), "synthetic option sequences is empty: give at least one id");
  FD_CHECK_ARG(!stereo || format == "kitti", "synthetic option stereo needs format 'kitti' (format = '", format, "')");
  std::set<std::string> seen;
  for (const std::string& id : sequences) {
    FD_CHECK_ARG(is_two_digit_id(id), "synthetic option sequences: '", id,
                 "' is not a two-digit sequence id '00'..'99'");
    FD_CHECK_ARG(seen.insert(id).second, "synthetic option sequences: '", id, "' appears twice");
  }
  FD_CHECK_ARG(frames >= 3 && frames <= 100000, "synthetic option frames = ", frames,
               ": must be in [3, 100000]");
  FD_CHECK_ARG(height >= 32 && height <= 8192, "synthetic option height = ", height,
               ": must be in [32, 8192]");
  FD_CHECK_ARG(width >= 32 && width <= 8192, "synthetic option width = ", width,
               ": must be in [32, 8192]");
  FD_CHECK_ARG(threads >= 0 && threads <= 4096, "synthetic option threads = ", threads,
               ": must be in [0, 4096] (0 = all hardware threads)");
  FD_CHECK_ARG(low_texture_grain >= 0.f && low_texture_grain <= 1.f, "synthetic option low_texture_grain = ",
               low_texture_grain, ": must be in [0, 1]");
  FD_CHECK_ARG(low_texture_grain == 0.f || preset == "driving", "synthetic option low_texture_grain = ",
               low_texture_grain, " needs preset 'driving' (preset = '", preset, "')");
}

void make_synthetic(const std::string& out_dir, const SyntheticOptions& options) {
  options.Check();
  FD_CHECK_ARG(!out_dir.empty(), "make_synthetic: the output directory is empty");
  const bool dtu = options.format == "dtu";
  const bool velodyne = options.velodyne && !dtu;

  std::vector<SyntheticScene> scenes;
  scenes.reserve(options.sequences.size());
  for (const std::string& id : options.sequences) {
    SceneConfig config;
    config.preset = options.preset;
    config.seed = options.seed;
    config.sequence = id;
    config.frames = options.frames;
    config.height = options.height;
    config.width = options.width;
    config.low_texture_grain = options.low_texture_grain;
    scenes.emplace_back(config);
  }

  // Per-sequence files (main thread).
  make_dirs(out_dir);
  if (dtu) {
    const std::string cam_dir = join_path(out_dir, "Cameras");
    make_dirs(cam_dir);
    // The camera arc does not depend on the seed or the scan: one set of cameras for all scans.
    for (int view = 0; view < options.frames; ++view) {
      write_text(join_path(cam_dir, printf_string("%08d_cam.txt", view)),
                 dtu_cam_text(scenes[0], view));
    }
    write_text(join_path(cam_dir, "pair.txt"), dtu_pair_text(scenes[0]));
    for (const std::string& id : options.sequences) {
      make_dirs(join_path(join_path(out_dir, "Rectified"), scan_name(id)));
      make_dirs(join_path(join_path(out_dir, "Depths"), scan_name(id)));
    }
  } else {
    for (size_t s = 0; s < scenes.size(); ++s) {
      write_kitti_sequence_files(out_dir, options.sequences[s], scenes[s], velodyne, options.stereo);
    }
  }

  // Frames: independent tasks on a pool of threads; the output does not depend on the order.
  const int total = options.frames * static_cast<int>(scenes.size());
  int threads = options.threads > 0
                    ? options.threads
                    : static_cast<int>(std::max(1u, std::thread::hardware_concurrency()));
  threads = std::max(1, std::min(threads, total));
  core::ProgressOptions progress_options;
  progress_options.unit = "frames";
  core::Progress progress("make_synthetic", total, progress_options);
  std::mutex mutex;  // guards progress and error
  std::exception_ptr error;
  std::atomic<int> next{0};
  std::atomic<bool> failed{false};
  auto worker = [&]() {
    while (!failed.load()) {
      const int task = next.fetch_add(1);
      if (task >= total) return;
      const size_t s = static_cast<size_t>(task / options.frames);
      const int frame = task % options.frames;
      try {
        if (dtu) {
          write_dtu_frame(out_dir, options.sequences[s], scenes[s], frame);
        } else {
          write_kitti_frame(out_dir, options.sequences[s], scenes[s], frame, velodyne, options.stereo);
        }
        std::lock_guard<std::mutex> lock(mutex);
        progress.step();
      } catch (...) {
        std::lock_guard<std::mutex> lock(mutex);
        if (!error) error = std::current_exception();
        failed.store(true);
        return;
      }
    }
  };
  if (threads == 1) {
    worker();
  } else {
    std::vector<std::thread> pool;
    pool.reserve(threads);
    try {
      for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
    } catch (...) {  // could not start a thread: stop the others, then report
      failed.store(true);
      for (std::thread& thread : pool) thread.join();
      throw;
    }
    for (std::thread& thread : pool) thread.join();
  }
  if (error) std::rethrow_exception(error);
  progress.finish();
}

}  // namespace fd::data
