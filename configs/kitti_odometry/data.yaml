# KITTI odometry as the paper uses it: 192x640, sequences 00-08 for training, 09-10 for testing,
# ground truth capped at 80 m. GT depth comes from `fusiondepth velodyne_to_depth` (depth_2).
data:
  root: data/kitti_odometry
  height: 192
  width: 640
  train_sequences: ["00", "01", "02", "03", "04", "05", "06", "07", "08"]
  test_sequences: ["09", "10"]
  frame_ids: [0, -1, 1]
  intrinsics: calib
  depth_dir: depth_2
  num_workers: 4
eval:
  max_depth: 80.0
  min_depth: 0.001
  median_scaling: auto
