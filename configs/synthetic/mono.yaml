# Stage 1 (monocular) on the synthetic driving dataset, sized for a 2-core CPU.
# Ground-truth poses (metric depth, no median scaling): self-supervised PoseNet training needs far
# more images than a CPU run sees (Monodepth2 trains on ~40k KITTI frames); model.pose.source=posenet is
# the Monodepth2 setup.
data:
  root: data/synthetic_grain0.4   # the demo's scene (make_synthetic --low-texture-grain 0.4)
  height: 96
  width: 320
  train_sequences: ["00", "01", "02"]
  val_sequences: ["05"]   # the validation loss of train.val_every (scripts/demo.sh renders it)
  test_sequences: ["09"]
  frame_ids: [0, -1, 1]
  intrinsics: calib
  num_workers: 2
  augment:
    jitter_probability: 0.5
    flip_probability: 0.5
model:
  depth:
    num_layers: 18
    min_depth: 0.1
    max_depth: 100.0
    init_depth: 10.0     # start near 10 m: with metric poses the scale needs a sane start
    uncertainty: true
  pose:
    source: gt
loss:
  alpha: 0.85
  smoothness: 0.001
  automask: true
train:
  out_dir: runs/demo/mono
  batch_size: 4
  num_steps: 4000
  lr: 0.0001
  lr_decay_at: 0.75
  checkpoint_every: 250
  val_every: 250
  val_batches: 4
  seed: 0
  threads: 0
  device: auto
eval:
  max_depth: 80.0
  median_scaling: auto
