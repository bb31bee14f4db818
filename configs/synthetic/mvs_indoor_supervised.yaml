# The "MVSNet pretrained on DTU" (p.d.) analogue: supervised Cascade MVSNet on the synthetic indoor
# scenes in the DTU layout (make_synthetic --preset indoor --format dtu), smooth-L1 per stage.
# Evaluate it on the driving test sequences with the driving depth range:
#   fusiondepth evaluate --config configs/synthetic/mvs.yaml --mode mvs --checkpoint runs/demo/mvs_pd/last.pt
data:
  root: data/indoor_dtu
  format: dtu
  height: 128
  width: 160
  train_sequences: ["01"]   # scan1
  test_sequences: ["01"]
  frame_ids: [0, 1, 2]      # the reference view and its 2 best source views (pair.txt)
  num_workers: 2
model:
  mvs:
    num_depths: [48, 32, 8]
    interval_ratios: [4, 2, 1]
    depth_min: 0.5
    depth_max: 3.4
    sampling: uniform
    base_channels: 8
    uncertainty: true
loss:
  mvs_mode: supervised
  mvs_stage_weights: [0.5, 1.0, 2.0]
train:
  out_dir: runs/demo/mvs_pd
  batch_size: 2
  num_steps: 400
  lr: 0.001
  checkpoint_every: 200
  seed: 0
  device: auto
eval:
  max_depth: 80.0
  median_scaling: "false"
