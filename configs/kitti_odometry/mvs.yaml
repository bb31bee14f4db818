# Stage 1 (multi-view) with the paper's settings: self-supervised Cascade MVSNet on KITTI odometry
# 00-08 (GT poses), 192x640, frames {t-1, t, t+1}, [48, 32, 8] hypotheses, ratios [4, 2, 1];
# "both models for 20 epochs with a batch size of 12", Adam lr 1e-4 -> 1e-5 after 15 epochs
# (batch_size is per process: on 4 GPUs, --set train.batch_size=3 gives the paper's 12).
data:
  root: data/kitti_odometry
  height: 192
  width: 640
  train_sequences: ["00", "01", "02", "03", "04", "05", "06", "07", "08"]
  test_sequences: ["09", "10"]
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
  batch_size: 12
  epochs: 20
  num_steps: 0
  lr: 0.0001
  lr_decay_at: 0.75
  lr_decay_factor: 0.1
  checkpoint_every: 2000
  seed: 0
  device: auto
eval:
  max_depth: 80.0
  median_scaling: "false"
  coverage: 0.5
