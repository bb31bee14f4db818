#include "fusiondepth/data/kitti_odometry.h"

#include <torch/torch.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <utility>

#include "fusiondepth/core/check.h"
#include "fusiondepth/geometry/camera.h"
#include "fusiondepth/geometry/se3.h"
#include "fusiondepth/io/image.h"
#include "fusiondepth/io/text.h"

namespace fd::data {

namespace fs = std::filesystem;

torch::Tensor Calibration::K(int camera) const {
  FD_CHECK_ARG(camera >= 0 && camera < 4, "camera index must be 0-3, got ", camera);
  auto K = torch::eye(4, torch::kFloat64);
  K.index_put_({torch::indexing::Slice(0, 3), torch::indexing::Slice(0, 3)},
               P[camera].index({torch::indexing::Slice(), torch::indexing::Slice(0, 3)}));
  return K;
}

torch::Tensor Calibration::cam0_from_cam(int camera) const {
  FD_CHECK_ARG(camera >= 0 && camera < 4, "camera index must be 0-3, got ", camera);
  // P_i = K [I | t_i] with t_i = cam_i_from_cam0's translation; x-offset only on a rectified rig.
  const double tx = P[camera][0][3].item<double>() / P[camera][0][0].item<double>();
  auto T = torch::eye(4, torch::kFloat64);
  T[0][3] = -tx;
  return T;
}

Calibration read_calibration(const std::string& path) {
  const auto lines = io::read_lines(path);
  Calibration calib;
  bool found[5] = {false, false, false, false, false};
  const char* names[5] = {"P0", "P1", "P2", "P3", "Tr"};
  for (size_t i = 0; i < lines.size(); ++i) {
    const auto& line = lines[i];
    const auto colon = line.find(':');
    if (colon == std::string::npos) continue;
    const std::string name = line.substr(0, colon);
    for (int k = 0; k < 5; ++k) {
      if (name != names[k]) continue;
      const auto values = io::parse_numbers(line.substr(colon + 1), path, static_cast<int>(i + 1));
      FD_CHECK_FILE(values.size() == 12, path, ":", i + 1, ": row ", name,
                    " must have 12 numbers (a 3x4 matrix), found ", values.size());
      auto m = torch::tensor(values, torch::kFloat64).view({3, 4});
      if (k < 4) {
        calib.P[k] = m;
      } else {
        calib.Tr = torch::eye(4, torch::kFloat64);
        calib.Tr.index_put_({torch::indexing::Slice(0, 3)}, m);
      }
      found[k] = true;
    }
  }
  for (int k = 0; k < 5; ++k) {
    FD_CHECK_FILE(found[k], path, ": missing row '", names[k],
                  ":' (KITTI odometry calib.txt has P0, P1, P2, P3 and Tr, 12 numbers each)");
  }
  FD_CHECK_FILE(calib.P[2][0][0].item<double>() > 0 && calib.P[2][1][1].item<double>() > 0, path,
                ": P2 has a non-positive focal length");
  return calib;
}

torch::Tensor read_poses(const std::string& path) {
  const auto lines = io::read_lines(path);
  std::vector<double> values;
  int64_t n = 0;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (lines[i].find_first_not_of(" \t") == std::string::npos) {
      // Tolerate a trailing empty line only.
      FD_CHECK_FILE(i + 1 == lines.size(), path, ":", i + 1, ": empty line inside the poses file");
      continue;
    }
    const auto row = io::parse_numbers(lines[i], path, static_cast<int>(i + 1));
    FD_CHECK_FILE(row.size() == 12, path, ":", i + 1,
                  ": a pose line must have 12 numbers (3x4 row-major), found ", row.size());
    values.insert(values.end(), row.begin(), row.end());
    ++n;
  }
  auto top = torch::tensor(values, torch::kFloat64).view({n, 3, 4});
  auto bottom = torch::tensor({0.0, 0.0, 0.0, 1.0}, torch::kFloat64).view({1, 1, 4}).expand({n, 1, 4});
  return torch::cat({top, bottom}, 1).contiguous();
}

std::vector<double> read_times(const std::string& path) {
  const auto lines = io::read_lines(path);
  std::vector<double> times;
  for (size_t i = 0; i < lines.size(); ++i) {
    if (lines[i].find_first_not_of(" \t") == std::string::npos) continue;
    const auto row = io::parse_numbers(lines[i], path, static_cast<int>(i + 1));
    FD_CHECK_FILE(row.size() == 1, path, ":", i + 1, ": expected one timestamp, found ", row.size(),
                  " numbers");
    times.push_back(row[0]);
  }
  return times;
}

std::string sequence_dir(const std::string& root, const std::string& sequence) {
  return (fs::path(root) / "sequences" / sequence).string();
}

std::string frame_name(int frame) {
  char buffer[16];
  std::snprintf(buffer, sizeof(buffer), "%06d", frame);
  return buffer;
}

KittiReadOptions training_read_options(const DatasetOptions& options, KittiReadOptions::Split split,
                                       bool require_poses) {
  KittiReadOptions read;
  read.require_poses = require_poses;
  read.cameras = options.cameras;
  read.split = options.val_stride > 0 ? split : KittiReadOptions::Split::kAll;
  return read;
}

KittiOdometry::KittiOdometry(const DatasetOptions& options, const std::vector<std::string>& sequences,
                             const KittiReadOptions& read_options)
    : options_(options), read_options_(read_options) {
  options_.Check();
  FD_CHECK_ARG(!sequences.empty(), "no sequences given for the dataset at ", options_.root);
  io::require_exists(options_.root, "dataset root");
  int min_offset = 0, max_offset = 0;
  for (int id : options_.frame_ids) {
    min_offset = std::min(min_offset, id);
    max_offset = std::max(max_offset, id);
  }
  FD_CHECK_ARG(!read_options_.cameras.empty(), "no camera to read for the dataset at ", options_.root);
  const int val_stride = options_.val_stride;
  FD_CHECK_ARG(read_options_.split == KittiReadOptions::Split::kAll || val_stride > 0,
               "a validation split needs data.val_stride > 0");
  // Each camera of each sequence is a monocular sequence of its own.
  std::vector<std::pair<int, std::string>> streams;
  for (int camera : read_options_.cameras) {
    for (const auto& id : sequences) streams.emplace_back(camera, id);
  }
  for (const auto& [camera, id] : streams) {
    FD_CHECK_ARG(is_sequence_id(id), "sequence ids are two-digit strings such as '07', got '", id, "'");
    FD_CHECK_ARG(camera == 2 || camera == 3, "camera ", camera, ": the colour cameras are 2 and 3");
    FD_CHECK_ARG(camera == 2 || !read_options_.load_depth, "ground-truth depth (", options_.depth_dir,
                 ") exists for camera 2 only: read camera 3 without it (data.cameras: [2] for supervised training)");
    Sequence seq;
    seq.id = id;
    seq.camera = camera;
    seq.dir = sequence_dir(options_.root, id);
    io::require_exists(seq.dir, "sequence folder");
    seq.calib = read_calibration((fs::path(seq.dir) / "calib.txt").string());
    const auto times_path = (fs::path(seq.dir) / "times.txt").string();
    const auto times = read_times(times_path);
    seq.num_frames = static_cast<int>(times.size());
    FD_CHECK_FILE(seq.num_frames > 0, times_path, ": no timestamps");
    // Every frame listed in times.txt must have its image (and GT depth when requested). Headers
    // only (signature, IHDR, IEND): a missing, empty, truncated or non-PNG file, or one of another
    // size or type, fails here with its path rather than hours into training (or, with
    // data.skip_bad_frames, drops that frame).
    const fs::path image_dir = fs::path(seq.dir) / ("image_" + std::to_string(camera));
    io::require_exists(image_dir.string(), "image folder");
    const bool skip = options_.skip_bad_frames;
    if (!skip) {
      int64_t images = 0;
      for (const auto& entry : fs::directory_iterator(image_dir)) {
        if (entry.path().extension() == ".png") ++images;
      }
      FD_CHECK_FILE(images == seq.num_frames, image_dir.string(), ": ", images, " images but ",
                    times_path, " lists ", seq.num_frames, " frames");
    }
    io::PngInfo first;
    int first_frame = -1;
    std::vector<bool> bad(static_cast<size_t>(seq.num_frames), false);
    int num_bad = 0;
    std::string first_bad;
    for (int f = 0; f < seq.num_frames; ++f) {
      try {
        const auto image_path = (image_dir / (frame_name(f) + ".png")).string();
        io::require_exists(image_path, "image");
        const auto info = io::read_png_info(image_path);
        FD_CHECK_FILE(info.bit_depth == 8 && info.channels != 2, "image ", image_path,
                      " must be an 8-bit grey, RGB or RGBA PNG, found ", info.bit_depth, "-bit with ",
                      info.channels, " channel(s)");
        if (first_frame < 0) first = info, first_frame = f;
        FD_CHECK_FILE(info.width == first.width && info.height == first.height, "image ", image_path, " is ",
                      info.width, "x", info.height, " but ", frame_name(first_frame), ".png of the sequence is ",
                      first.width, "x", first.height);
        if (read_options_.load_depth && camera == 2) {
          const auto depth_path = (fs::path(seq.dir) / options_.depth_dir / (frame_name(f) + ".png")).string();
          io::require_exists(depth_path, "ground-truth depth");
          const auto depth = io::read_png_info(depth_path);
          FD_CHECK_FILE(depth.bit_depth == 16 && depth.channels == 1, "ground-truth depth ", depth_path,
                        " must be a 16-bit single-channel PNG (depth * 256), found ", depth.bit_depth,
                        "-bit with ", depth.channels, " channel(s)");
        }
      } catch (const core::FileError& e) {
        if (!skip) throw;
        bad[static_cast<size_t>(f)] = true;
        if (num_bad++ == 0) first_bad = e.what();
      }
    }
    FD_CHECK_FILE(first_frame >= 0, image_dir.string(), ": no readable image among the ", seq.num_frames,
                  " frames of ", times_path, num_bad > 0 ? " (first problem: " + first_bad + ")" : "");
    if (num_bad > 0) {
      std::fprintf(stderr, "data: sequence %s: skipped %d bad frame(s) of %d (data.skip_bad_frames); first: %s\n",
                   id.c_str(), num_bad, seq.num_frames, first_bad.c_str());
    }
    seq.image_width = first.width;
    seq.image_height = first.height;
    if (options_.intrinsics == "calib") {
      seq.K = geometry::scale_intrinsics(seq.calib.K(camera).to(torch::kFloat32), first.width, first.height,
                                         options_.width, options_.height);
    } else {
      seq.K = geometry::monodepth2_kitti_intrinsics(options_.width, options_.height);
    }
    const auto poses_path = (fs::path(options_.root) / "poses" / (id + ".txt")).string();
    if (fs::exists(poses_path)) {
      const auto world_from_cam0 = read_poses(poses_path);
      FD_CHECK_FILE(world_from_cam0.size(0) == seq.num_frames, poses_path, ": ",
                    world_from_cam0.size(0), " poses but ", times_path, " lists ", seq.num_frames,
                    " frames");
      seq.world_from_cam = torch::matmul(world_from_cam0, seq.calib.cam0_from_cam(camera));
    } else {
      FD_CHECK_FILE(!read_options_.require_poses, "poses file not found: ", poses_path,
                    " (needed for ground-truth poses)");
    }
    const size_t s = sequences_.size();
    for (int f = -min_offset; f < seq.num_frames - max_offset; ++f) {
      const bool usable = std::none_of(options_.frame_ids.begin(), options_.frame_ids.end(),
                                       [&](int offset) { return bad[static_cast<size_t>(f + offset)]; });
      const bool held_out = val_stride > 0 && f % val_stride == val_stride - 1;
      const bool wanted = read_options_.split == KittiReadOptions::Split::kAll ||
                          (read_options_.split == KittiReadOptions::Split::kValidation) == held_out;
      if (usable && wanted) items_.push_back({s, f});
    }
    sequences_.push_back(std::move(seq));
  }
  // Batches hold poses for all samples or none: when only some sequences have poses (and none
  // are required), the poses are not used.
  const bool all_poses = std::all_of(sequences_.begin(), sequences_.end(),
                                     [](const Sequence& s) { return s.world_from_cam.defined(); });
  if (!all_poses) {
    for (auto& s : sequences_) s.world_from_cam = torch::Tensor();
  }
  if (items_.empty()) {
    std::string lengths;
    for (const auto& seq : sequences_) {
      lengths += (lengths.empty() ? "" : ", ") + seq.id + " (" + std::to_string(seq.num_frames) + " frames)";
    }
    FD_CHECK_ARG(false, "no frame of sequence ", lengths, " at ", options_.root, " has all neighbours t",
                 min_offset, "..t+", max_offset, " of data.frame_ids (fusion.view_sets for train_fusion) inside its sequence");
  }
}

Sample KittiOdometry::get(size_t index) const {
  FD_CHECK_ARG(index < items_.size(), "sample index ", index, " out of range (", items_.size(), ")");
  const auto& item = items_[index];
  const auto& seq = sequences_[item.sequence];
  Sample sample;
  sample.frame_ids = options_.frame_ids;
  sample.sequence = seq.id;
  sample.camera = seq.camera;
  sample.frame = item.frame;
  sample.K = seq.K.clone();
  for (int offset : options_.frame_ids) {
    const int f = item.frame + offset;
    const auto path = (fs::path(seq.dir) / ("image_" + std::to_string(seq.camera)) / (frame_name(f) + ".png")).string();
    io::ImageSize size;
    sample.images.push_back(io::read_rgb(path, options_.height, options_.width, &size));
    FD_CHECK_FILE(size.width == seq.image_width && size.height == seq.image_height, path, ": image is ",
                  size.width, "x", size.height, " but the sequence's images are ", seq.image_width,
                  "x", seq.image_height);
    if (seq.world_from_cam.defined()) sample.poses.push_back(seq.world_from_cam[f].clone());
  }
  if (read_options_.load_depth) {
    FD_CHECK_ARG(seq.camera == 2, "ground-truth depth (", options_.depth_dir, ") is read for camera 2 only");
    const auto path =
        (fs::path(seq.dir) / options_.depth_dir / (frame_name(item.frame) + ".png")).string();
    sample.depth = io::read_depth_png(path).unsqueeze(0);
  }
  return sample;
}

}  // namespace fd::data
