// Options of the datasets (the `data` config section).
#pragma once

#include <string>
#include <vector>

namespace fd::data {

struct DatasetOptions {
  // Dataset root in the KITTI odometry layout (sequences/SS/..., poses/SS.txt), or the DTU
  // training layout with format "dtu" (then the sequence ids are scan numbers: "01" = scan1).
  std::string root = "data/synthetic";
  // "kitti" | "dtu" (DTU: MVS training only; frame_ids.size()-1 source views from pair.txt).
  std::string format = "kitti";
  // Network input resolution (pixels); images are resized to it and K is scaled with them.
  int height = 192;
  int width = 640;
  // Two-digit sequence ids ("00".."21") for training and testing.
  std::vector<std::string> train_sequences = {"00"};
  std::vector<std::string> test_sequences = {"09"};
  // Colour cameras of the training sequences, each read as a monocular sequence with its own K
  // (calib.txt's P2 / P3) and poses (world_from_cam0 * cam0_from_camN): [2] (image_2) or [2, 3]
  // (image_2 and image_3, as the paper's KITTI training set). Test sequences use camera 2.
  std::vector<int> cameras = {2};
  // Validation of train.val_every, one of two kinds (never the test sequences): every
  // val_stride-th target frame of the training sequences (frame % val_stride == val_stride - 1,
  // each camera) held out of training (0 = none), or whole sequences of their own.
  int val_stride = 0;
  std::vector<std::string> val_sequences;
  // Frame offsets of a sample; the first must be 0 (the target frame).
  std::vector<int> frame_ids = {0, -1, 1};
  // "calib": K from the sequence's P2 scaled to (width, height); "monodepth2": Monodepth2's
  // fixed KITTI K.
  std::string intrinsics = "calib";
  // Ground-truth depth folder inside each sequence (16-bit PNG, depth*256).
  std::string depth_dir = "depth_2";
  // Loader worker threads.
  int num_workers = 2;
  // A frame whose image (or GT depth) is missing, empty, truncated, not a PNG or of another size is
  // an error naming it (false), or is dropped with every sample that needs it and counted on
  // stderr (true).
  bool skip_bad_frames = false;

  void Check() const;
};

// True when `id` is a two-digit sequence id such as "07".
bool is_sequence_id(const std::string& id);

}  // namespace fd::data
