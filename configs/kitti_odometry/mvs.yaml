# Stage 1 (multi-view) with the paper's settings: self-supervised Cascade MVSNet on KITTI odometry
# 00-08 (GT poses), 192x640, frames {t-1, t, t+1}, [48, 32, 8] hypotheses, ratios [4, 2, 1];
# "both models for 20 epochs with a batch size of 12", Adam lr 1e-4 -> 1e-5 after 15 epochs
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
  num_workers: 8
model:
  mvs:
    num_depths: [48, 32, 8]
    interval_ratios: [4, 2, 1]
    depth_min: 1.0
    depth_max: 100.0
    sampling: inverse
    base_channels: 8
    uncertainty: true
loss:
  alpha: 0.85
  mvs_mode: self_supervised
  mvs_stage_weights: [0.5, 1.0, 2.0]
  mvs_smoothness: 0.001
train:
  out_dir: runs/kitti/mvs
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
  val_every: 2000         # the photometric loss on the held-out frames (data.val_stride)
  seed: 0
  device: auto
eval:
  max_depth: 80.0
  median_scaling: "false"
  coverage: 0.5
