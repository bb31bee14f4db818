# Stage 2 with the paper's settings, and three levers that are not in the paper (marked below):
# online fusion retraining on KITTI odometry 00-08 (192x640, batch 12, lr 1e-4), PoseNet for
# L_mono (the monocular depth is aligned to the MVS depths by the per-image median ratio before
# the filter), the frozen self-supervised MVSNet with GT poses, view sets {t-1,t+1}, {t-2,t+1},
# {t-1,t+2}, {t-2,t+2}, e1 = 1 px, e2 = 0.001, a0 = b0 = 10.
# The observation cache holds ~6 MB per training frame at 192x640 (~210 GB for 00-08): set
# fusion.cache_observations=false to recompute them every step, as the paper's online training.
data:
  root: data/kitti_odometry/dataset   # where KITTI's odometry zips unpack (dataset/sequences, dataset/poses)
  height: 192
  width: 640
  # 00-08 without 03 (no raw data, so no GT depth), both colour cameras: 39,152 samples with
  # t-2..t+2, of which val_stride 10 holds out 3,904 and leaves 35,248 for training.
  train_sequences: ["00", "01", "02", "04", "05", "06", "07", "08"]
  cameras: [2, 3]
  val_stride: 10
  test_sequences: ["09", "10"]   # camera 2: 2,792 frames (the paper: 2,778)
  frame_ids: [0, -1, 1, -2, 2]
  intrinsics: calib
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
    weights: ""
  pose:
    source: posenet
    num_layers: 18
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
  smoothness: 0.001
  automask: true
fusion:
  view_sets: [[-1, 1], [-2, 1], [-1, 2], [-2, 2]]
  mono_frame_ids: [-1, 1]
  align_scale: auto
  mvs_batch: 12
  nll_weight: 1.0
  nll_max_depth_ratio: 2.0     # not in the paper (0 = the paper's eq. 11): the NLL leaves out the
                               # pixels whose fused depth is over 2x off the prior's; on the
                               # synthetic data stage 2 then learns less of the moving cars'
                               # wrong depth (docs/results.md "Stage 2's NLL mask")
  training_prior: pretrained   # the frozen stage-1 DepthNet is the filter prior (online: collapses)
  depth_checkpoint: runs/kitti/mono/last.pt
  mvs_checkpoint: runs/kitti/mvs/last.pt
  cache_observations: false
  # The paper's values but for the three levers. Calibrate the check and the filter on a sequence
  # that is not a test sequence: `evaluate --mode fused` reports what the filter was given
  # (filter_inputs: tau and sigma0 beside the true errors, their RMS, the share outside the outlier
  # range). On the synthetic data, the CPU-trained networks needed e2 0.05, pixel_noise 0.125,
  # 20 sigmas and min_sigma 0.1 (configs/synthetic/fusion.yaml, docs/results.md "Measured"); a
  # GPU-trained MVSNet should need less.
  consistency:
    max_reprojection_error: 1.0
    max_relative_depth_error: 0.001
    min_consistent_views: 1
    pixel_noise: 1.0
    spread_weight: 0.0        # off (not in the paper): it moved no figure by more than 0.001
    uncertainty_weight: 1.5   # not in the paper (0 = the paper's tau): the MVSNet's own
                              # log-variance in tau^2; on the synthetic data (docs/results.md
                              # "Fusion levers") beta = 1.5 takes moving cars' fused Abs Rel
                              # 0.35 -> 0.27. Choose it on a KITTI validation sequence
  filter:
    a0: 10.0
    b0: 10.0
    min_inv_depth: 0.000001
    outlier_range_sigmas: 1.0
    min_sigma: 0.000001
    max_depth_ratio: 0.0             # off, as in the paper; the synthetic data uses 5 against
                                     # moving cars' consistently wrong MVS depth
    disagreement_weight: 0.0         # the filter's posterior std, as in the paper (synthetic: 0.25)
    photometric_gate: true           # not in the paper (false = the paper's filter): an
    photometric_margin: 0.0          # observation is used only where its depth explains the
                                     # neighbouring frames at least as well as the prior's. On the
                                     # synthetic data it turns an MVSNet from another domain (p.d.)
                                     # from hurting (1.07x the DepthNet's Abs Rel) to helping (0.88x)
train:
  out_dir: runs/kitti/fusion
  # Per process: the global batch is batch_size x processes (12 on 4 GPUs: 3 each). 5 epochs
  # of 35,248 samples at a global batch of 12 = 14,685 steps (the paper gives no stage-2 length).
  batch_size: 12
  epochs: 5
  num_steps: 0
  lr: 0.0001
  lr_decay_at: 0.75
  lr_decay_factor: 0.1
  checkpoint_every: 2000
  val_every: 0
  seed: 0
  threads: 0
  device: auto
eval:
  max_depth: 80.0
  median_scaling: auto
