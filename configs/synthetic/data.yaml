# The synthetic driving dataset that `scripts/demo.sh` renders (KITTI odometry layout).
# Training and evaluation configs of the later stages build on these data keys.
data:
  root: data/synthetic
  height: 96
  width: 320
  train_sequences: ["00", "01", "02"]
  test_sequences: ["09"]
  frame_ids: [0, -1, 1]
  intrinsics: calib
  depth_dir: depth_2
  num_workers: 2
eval:
  max_depth: 80.0
  min_depth: 0.001
  median_scaling: auto
