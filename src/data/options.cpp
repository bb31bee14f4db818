#include "fusiondepth/data/options.h"

#include <algorithm>
#include <cctype>

#include "fusiondepth/core/check.h"

namespace fd::data {

bool is_sequence_id(const std::string& id) {
  return id.size() == 2 && std::isdigit(static_cast<unsigned char>(id[0])) &&
         std::isdigit(static_cast<unsigned char>(id[1]));
}

void DatasetOptions::Check() const {
  FD_CHECK_ARG(!root.empty(), "data.root must not be empty");
  FD_CHECK_ARG(height >= 32 && height % 32 == 0, "data.height must be a positive multiple of 32, got ",
               height);
  FD_CHECK_ARG(width >= 32 && width % 32 == 0, "data.width must be a positive multiple of 32, got ",
               width);
  for (const auto* list : {&train_sequences, &test_sequences, &val_sequences}) {
    const char* name = list == &train_sequences ? "train" : list == &test_sequences ? "test" : "val";
    for (const auto& id : *list) {
      FD_CHECK_ARG(is_sequence_id(id), "data.", name, "_sequences: sequence ids are two-digit strings such as '07', got '",
                   id, "'");
    }
  }
  for (const auto& id : val_sequences) {
    FD_CHECK_ARG(std::count(test_sequences.begin(), test_sequences.end(), id) == 0, "data.val_sequences: ", id,
                 " is a test sequence (data.test_sequences); the test sequences never validate");
    FD_CHECK_ARG(std::count(train_sequences.begin(), train_sequences.end(), id) == 0, "data.val_sequences: ", id,
                 " is a training sequence; hold out frames of the training sequences with data.val_stride instead");
  }
  FD_CHECK_ARG(val_stride == 0 || val_sequences.empty(),
               "data.val_stride and data.val_sequences are two kinds of validation set: give one of them");
  FD_CHECK_ARG(!frame_ids.empty() && frame_ids[0] == 0,
               "data.frame_ids must start with 0 (the target frame)");
  for (size_t i = 0; i < frame_ids.size(); ++i) {
    FD_CHECK_ARG(std::count(frame_ids.begin(), frame_ids.end(), frame_ids[i]) == 1,
                 "data.frame_ids must not repeat an offset, got ", frame_ids[i], " twice");
  }
  FD_CHECK_ARG(intrinsics == "calib" || intrinsics == "monodepth2",
               "data.intrinsics must be 'calib' or 'monodepth2', got '", intrinsics, "'");
  FD_CHECK_ARG(format == "kitti" || format == "dtu", "data.format must be kitti or dtu, got '", format, "'");
  FD_CHECK_ARG(!depth_dir.empty(), "data.depth_dir must not be empty");
  FD_CHECK_ARG(num_workers >= 0 && num_workers <= 64, "data.num_workers must be in [0, 64], got ",
               num_workers);
  FD_CHECK_ARG(!cameras.empty() && cameras.size() <= 2, "data.cameras must be [2], [3] or [2, 3], got ",
               cameras.size(), " entries");
  for (size_t i = 0; i < cameras.size(); ++i) {
    FD_CHECK_ARG(cameras[i] == 2 || cameras[i] == 3, "data.cameras: the colour cameras are 2 (image_2) and 3 "
                 "(image_3), got ", cameras[i]);
    FD_CHECK_ARG(i == 0 || cameras[i] != cameras[0], "data.cameras must not repeat camera ", cameras[i]);
  }
  FD_CHECK_ARG(val_stride == 0 || val_stride >= 2, "data.val_stride must be 0 (no validation split) or >= 2, got ",
               val_stride);
}

}  // namespace fd::data
