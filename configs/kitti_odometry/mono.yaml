# Stage 1 (monocular) with the paper's settings: Monodepth2 on KITTI odometry, 192x640, batch 12,
# 20 epochs, Adam lr 1e-4 -> 1e-5 after 15 epochs, frames {0,-1,+1}, PoseNet, median scaling.
# Sequences 00-08 train, 09-10 test; GT depth from `fusiondepth velodyne_to_depth`.
data:
  root: data/kitti_odometry
  height: 192
  width: 640
  train_sequences: ["00", "01", "02", "03", "04", "05", "06", "07", "08"]
  test_sequences: ["09", "10"]
  frame_ids: [0, -1, 1]
  intrinsics: calib      # monodepth2: the fixed K of monodepth2's KITTI loader
  num_workers: 8
  augment:
    jitter_probability: 0.5
    flip_probability: 0.5
model:
  depth:
    num_layers: 18
    min_depth: 0.1
    max_depth: 100.0
    init_depth: 0.0
    uncertainty: true
    weights: ""          # ImageNet ResNet-18 weights file, if you have one (see README)
  pose:
    source: posenet
    num_layers: 18
loss:
  alpha: 0.85
  smoothness: 0.001
  automask: true
train:
  out_dir: runs/kitti/mono
  batch_size: 12
  epochs: 20
  num_steps: 0
  lr: 0.0001
  lr_decay_at: 0.75
  lr_decay_factor: 0.1
  checkpoint_every: 2000
  val_every: 2000
  seed: 0
  threads: 0
  device: auto
eval:
  max_depth: 80.0
  median_scaling: auto
