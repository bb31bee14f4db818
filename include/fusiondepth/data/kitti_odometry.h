// KITTI odometry reader (also reads the synthetic datasets, which use the same layout):
//   ROOT/sequences/SS/{image_2/NNNNNN.png, image_3/NNNNNN.png (camera 3, when read), calib.txt,
//                      times.txt, velodyne/NNNNNN.bin,
//                      depth_2/NNNNNN.png (GT depth, optional)}
//   ROOT/poses/SS.txt  (world_from_cam0, one 3x4 row-major matrix per line; optional)
#pragma once

#include <torch/types.h>

#include <string>
#include <vector>

#include "fusiondepth/data/dataset.h"
#include "fusiondepth/data/options.h"

namespace fd::data {

struct Calibration {
  torch::Tensor P[4];  // [3,4] float64 projection matrices of cameras 0-3 (rectified)
  torch::Tensor Tr;    // [4,4] float64 cam0_from_velodyne

  // [4,4] float64 intrinsics of camera i (from P[i]).
  torch::Tensor K(int camera = 2) const;
  // [4,4] float64 cam0_from_cam_i: translation -P[i][0,3]/P[i][0,0] along x (rectified rig).
  torch::Tensor cam0_from_cam(int camera = 2) const;
};

// Parses calib.txt (rows "P0:".."P3:" with 12 numbers, "Tr:" with 12 numbers). Throws FileError
// naming the file and line for a missing row or a row of the wrong length.
Calibration read_calibration(const std::string& path);

// [N,4,4] float64 world_from_cam0 from a poses file; a line without 12 numbers is an error naming
// the file and line.
torch::Tensor read_poses(const std::string& path);

// Timestamps (seconds), one per line.
std::vector<double> read_times(const std::string& path);

// Path helpers.
std::string sequence_dir(const std::string& root, const std::string& sequence);
std::string frame_name(int frame);  // "000042"

struct KittiReadOptions {
  // Load GT depth from data.depth_dir (at its native resolution).
  bool load_depth = false;
  // Require poses/SS.txt (for metric poses / multi-view stages).
  bool require_poses = false;
  // Colour cameras read from each sequence (2: image_2, 3: image_3), one after the other.
  std::vector<int> cameras = {2};
  // Which target frames of DatasetOptions::val_stride's split: all, the training frames (not held
  // out) or the held-out validation frames.
  enum class Split { kAll, kTrain, kValidation };
  Split split = Split::kAll;
};

// The read options of a trainer's training (split kTrain) or validation (kValidation) set: the
// cameras of options.cameras, poses required when `require_poses`.
KittiReadOptions training_read_options(const DatasetOptions& options, KittiReadOptions::Split split,
                                       bool require_poses);

class KittiOdometry : public Dataset {
 public:
  // Validates every sequence up front (calib shape, image count against times.txt and poses,
  // image size), so a bad dataset fails before the first step with the offending path.
  KittiOdometry(const DatasetOptions& options, const std::vector<std::string>& sequences,
                const KittiReadOptions& read_options = {});

  size_t size() const override { return items_.size(); }
  Sample get(size_t index) const override;  // thread-safe

  struct Item {
    size_t sequence;  // index into sequences()
    int frame;
  };
  const std::vector<Item>& items() const { return items_; }

  struct Sequence {
    std::string id;
    int camera = 2;                   // 2: image_2, 3: image_3
    std::string dir;
    int num_frames = 0;
    int image_width = 0, image_height = 0;  // native image size
    Calibration calib;
    torch::Tensor K;                  // [4,4] float32 at the training resolution
    torch::Tensor world_from_cam;     // [N,4,4] float64 of `camera`, undefined without poses
  };
  const std::vector<Sequence>& sequences() const { return sequences_; }

 private:
  DatasetOptions options_;
  KittiReadOptions read_options_;
  std::vector<Sequence> sequences_;
  std::vector<Item> items_;
};

}  // namespace fd::data
