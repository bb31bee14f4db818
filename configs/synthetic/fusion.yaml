# Stage 2 (online fusion retraining, paper eq. 11) and test-time fusion on the synthetic driving
# dataset, CPU sized. Starts from stage 1's DepthNet (configs/synthetic/mono.yaml) and the frozen
# self-supervised MVSNet (configs/synthetic/mvs.yaml); model sections must match those configs.
data:
  root: data/synthetic_grain0.4   # the demo's scene (make_synthetic --low-texture-grain 0.4)
  height: 96
  width: 320
  train_sequences: ["00"]          # one sequence: the MVS observations of each training frame
                                   # cost 12 MVSNet runs (~2.2 s per frame on 2 cores), once
  test_sequences: ["09"]
  frame_ids: [0, -1, 1, -2, 2]   # L_mono uses -1, +1 (fusion.mono_frame_ids); the view sets all four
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
    init_depth: 10.0
    uncertainty: true
  pose:
    source: gt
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
  align_scale: auto          # on for PoseNet depth (up to scale), off with GT poses
  mvs_batch: 12
  nll_weight: 1.0
  nll_max_depth_ratio: 2.0     # not in the paper (0 = off): stage 2's NLL leaves out the pixels
                               # whose fused depth is over 2x off the prior's (the moving cars'
                               # wrong depth). Validation sequence 05, the demo's networks, k =
                               # 0 / 1.25 / 1.5 / 2: stage-2 DepthNet 0.1365 / 0.1392 / 0.1379 /
                               # 0.1361, its moving cars 0.274 / 0.248 / 0.253 / 0.239 (stage 1:
                               # 0.1489, 0.280); fused 0.0734 / 0.0763 / 0.0741 / 0.0723
  training_prior: pretrained   # the frozen stage-1 DepthNet is the filter prior (online: collapses)
  depth_checkpoint: runs/demo/mono/last.pt
  mvs_checkpoint: runs/demo/mvs/last.pt
  cache_observations: true
  consistency:
    max_reprojection_error: 1.0
    max_relative_depth_error: 0.05   # paper: 0.001; the CPU-trained MVSNet agrees with itself
                                     # to 0.1 % on only 6 % of the pixels. Sequence 01 (stage 1
                                     # trains on it, stage 2 does not), e2 =
                                     # 0.005 / 0.01 / 0.02 / 0.05 / 0.1 refine 35 / 51 / 67 / 82 /
                                     # 87 % of the pixels, fused Abs Rel 0.322 (5 sigmas) / 0.290 / 0.269 /
                                     # 0.238 / 0.231, RMSE 5.45 / 5.17 / 5.16 / 5.09 / 5.15
    min_consistent_views: 1
    pixel_noise: 0.125               # SVO's 1 px made tau 12x this MVSNet's true inverse-depth
                                     # error on sequence 01 (evaluate's filter_inputs)
    spread_weight: 0.0               # levers not in the paper (0 / false = off), chosen on
    uncertainty_weight: 1.5          # validation sequence 05 with shorter stage-1 networks
                                     # (docs/results.md "Fusion levers"): the MVSNet's own
                                     # log-variance in tau^2 takes moving cars 0.354 -> 0.267
                                     # (beta 0 / 1 / 1.5 / 2: fused Abs Rel 0.1252 / 0.1234 /
                                     # 0.1238 / 0.1267); the spread (w <= 64) moved it by < 0.001
  filter:
    a0: 10.0
    b0: 10.0
    min_inv_depth: 0.000001
    outlier_range_sigmas: 20.0       # paper eq. 10: 1 (mu0 +- sigma0); with 1 the uniform term
                                     # calls most observations outliers (58 % fall outside it);
                                     # 5 -> 20: fused Abs Rel 0.298 -> 0.290 (sequence 01)
    min_sigma: 0.1                   # floor of the prior's inverse-depth std (1/m): the head's
                                     # sigma fits the median error, not the heavy tail where the
                                     # DepthNet is far off. Sequence 01, floor 0.01 / 0.02 / 0.05 /
                                     # 0.1 / 0.2: fused Abs Rel 0.358 / 0.350 / 0.319 / 0.298 / 0.294
    max_depth_ratio: 5.0             # not in the paper (0 = off): observations more than 5x off the
                                     # prior's depth are not used. Moving cars pass the check with
                                     # consistently wrong depth (one ahead triangulates too far, an
                                     # oncoming one too near). Sequence 01, test time, gate off / 5 / 3:
                                     # fused Abs Rel 0.192 / 0.180 / 0.179, RMSE 4.97 / 4.46 / 4.42,
                                     # moving cars 0.666 / 0.519 / 0.505; training with the gate
                                     # (stage 2 retrained, 5 / 3) moved these by <= 0.003
    disagreement_weight: 0.25        # not in the paper (0 = posterior std): the reported sigma^2
                                     # gains 0.25 (mu - mu0)^2, the even prior/posterior mixture's
                                     # spread. Sequence 01, c = 0 / 0.25 / 1 / 4: AUSE of RMSE 1.29 /
                                     # 1.11 / 1.11 / 1.14, of Abs Rel 0.041 / 0.038 / 0.040 / 0.046
    reported_sigma: filter           # the filter's posterior std (the paper); gaussian (not in the paper)
                                     # keeps the DepthNet's unfloored sigma0 in the reported sigma.
                                     # Validation sequence 05, AUSE of Abs Rel after refinement,
                                     # filter / gaussian: 0.016 / 0.023 here; 0.070 / 0.062 with the
                                     # indoor-supervised MVSNet, which the demo runs with gaussian
    photometric_gate: true           # not in the paper: an observation is used only where it
    photometric_margin: 0.0          # explains the neighbouring frames at least as well as the
                                     # prior. Sequence 05, indoor-supervised MVSNet: fused Abs Rel
                                     # 0.2458 -> 0.2031 (DepthNet 0.2298); self-supervised, with
                                     # beta 1.5: 0.1238 -> 0.1246, moving cars 0.267 -> 0.258
train:
  out_dir: runs/demo/fusion
  batch_size: 4
  num_steps: 300
  lr: 0.0001
  lr_decay_at: 0.75
  checkpoint_every: 200
  val_every: 0
  seed: 0
  threads: 0
  device: auto
eval:
  max_depth: 80.0
  median_scaling: auto
