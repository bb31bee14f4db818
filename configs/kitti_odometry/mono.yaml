# Stage 1 (monocular) with the paper's settings: Monodepth2 on KITTI odometry, 192x640, batch 12,
# 20 epochs, Adam lr 1e-4 -> 1e-5 after 15 epochs, frames {0,-1,+1}, PoseNet, median scaling.
# Sequences 00-08 without 03 train (both cameras), every 10th frame validates, 09-10 test; GT
# depth from `fusiondepth velodyne_to_depth`.
data:
  root: data/kitti_odometry/dataset   # where KITTI's odometry zips unpack (dataset/sequences, dataset/poses)
  height: 192
  width: 640
  # 00-08 without 03 (no raw data, so no GT depth), both colour cameras: 39,184 samples with
  # t-1 and t+1, of which val_stride 10 holds out 3,920 (validation) and leaves 35,264 for
  # training (the paper: 35,186 and 3,912).
  train_sequences: ["00", "01", "02", "04", "05", "06", "07", "08"]
  cameras: [2, 3]
  val_stride: 10
  test_sequences: ["09", "10"]   # camera 2: 2,792 frames (the paper: 2,778)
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
    weights: ""          # torchvision's ImageNet resnet18-f37072fd.pth as downloaded (docs/kitti.md)
  pose:
    source: posenet
    num_layers: 18
loss:
  alpha: 0.85
  smoothness: 0.001
  automask: true
train:
  out_dir: runs/kitti/mono
  # Per process: the global batch is batch_size x processes (the paper's 12 on 4 GPUs: 3 each).
  # 20 epochs of 35,264 samples at a global batch of 12 = 58,760 steps (the LR drops after 15
  # epochs, lr_decay_at 0.75). The paper also quotes 1e5 pretraining iterations: num_steps=100000.
  batch_size: 12
  epochs: 20
  num_steps: 0
  lr: 0.0001
  lr_decay_at: 0.75
  lr_decay_factor: 0.1
  checkpoint_every: 2000
  val_every: 2000         # the loss on the held-out frames (data.val_stride), never 09/10
  seed: 0
  threads: 0
  device: auto
eval:
  max_depth: 80.0
  median_scaling: auto
