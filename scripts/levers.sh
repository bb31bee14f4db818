#!/usr/bin/env bash
# The fusion levers' tables of docs/results.md. Stage-1 networks on the demo's grained scene,
# shorter than the demo's (DepthNet 1500 steps, self-supervised MVSNet 400) plus the demo's
# indoor-supervised MVSNet (200 steps); then the fused evaluation of every 4th frame, the stage-1
# DepthNet as the filter's prior (no stage 2), for each lever setting on validation sequence 05,
# and for the paper's setting and the chosen ones on test sequence 09; then stage 2 (train_fusion,
# 300 steps) with the paper's setting and the chosen one for each MVSNet, on test sequence 09.
# The levers (each off in the paper's setting, which every row starts from: configs/synthetic/
# fusion.yaml with the three levers the demo uses switched off, then the row's own settings):
#   spreadW        fusion.consistency.spread_weight=W (the view sets' spread in tau^2)
#   uncertaintyB   fusion.consistency.uncertainty_weight=B (the MVSNet's log-variance in tau^2)
#   gateK          fusion.filter.max_depth_ratio=K (the config's ratio gate is 5)
#   photometricM   fusion.filter.photometric_gate=true, photometric_margin=M
# Renders the data it lacks with the demo's commands; resumes where it stopped (an evaluation
# whose JSON exists is not run again). About 2 h on 2 cores (1 h with --validation).
# Results: runs/lever/eval_SEQ_NAME.json (NAME 0: the paper's setting; pd_...: with the
# indoor-supervised MVSNet; stage2_...: after stage 2, _mono: its DepthNet alone).
#   scripts/levers.sh [--validation] [--bin FILE]
#     --validation: train and evaluate on the validation sequence only (choose before testing)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=""; validation_only=0
while [ $# -gt 0 ]; do
  case "$1" in
    --validation) validation_only=1; shift ;;
    --bin)
      [ $# -ge 2 ] && [ -x "$2" ] || { echo "levers.sh: --bin needs the path of a fusiondepth program" >&2; exit 2; }
      bin="$(realpath "$2")"; shift 2 ;;
    *) echo "levers.sh: unknown argument '$1' (usage: scripts/levers.sh [--validation] [--bin FILE])" >&2; exit 2 ;;
  esac
done
if [ -z "$bin" ]; then
  scripts/setup.sh
  bin=build/fusiondepth
fi
data=data/synthetic_grain0.4
indoor=data/indoor_dtu
out=runs/lever
if [ ! -f "$data/poses/09.txt" ] || [ ! -f "$data/poses/05.txt" ]; then
  echo "== rendering the synthetic driving dataset into $data (the demo's scene)"
  rm -rf "$data"
  "$bin" make_synthetic --out "$data" --sequences 00,01,02,05,09 --frames 200 --height 192 --width 640 --seed 0 \
    --low-texture-grain 0.4
fi
if [ ! -f "$indoor/Cameras/pair.txt" ]; then
  echo "== rendering the synthetic indoor scenes (DTU layout) into $indoor"
  rm -rf "$indoor"
  "$bin" make_synthetic --out "$indoor" --preset indoor --format dtu --sequences 01,02 --frames 30 \
    --height 128 --width 160 --seed 0
fi
"$bin" train_mono --config configs/synthetic/mono.yaml --set "data.root=$data" --set "train.out_dir=$out/mono" \
  --set train.num_steps=1500 --set train.resume=true
"$bin" train_mvs --config configs/synthetic/mvs.yaml --set "data.root=$data" --set "train.out_dir=$out/mvs" \
  --set train.num_steps=400 --set train.resume=true
"$bin" train_mvs --config configs/synthetic/mvs_indoor_supervised.yaml --set "data.root=$indoor" \
  --set "train.out_dir=$out/mvs_pd" --set train.num_steps=200 --set data.train_sequences=01,02 --set train.resume=true

# The paper's setting: the demo's fusion config without its levers (a row's --set comes after).
paper=(--set fusion.consistency.uncertainty_weight=0 --set fusion.filter.photometric_gate=false
       --set fusion.nll_max_depth_ratio=0)
evaluate() {  # evaluate SEQUENCE NAME MVSNET [--set KEY=VALUE ...]
  local seq="$1" name="$2" mvs="$3"; shift 3
  [ -f "$out/eval_${seq}_$name.json" ] && return 0
  "$bin" evaluate --overwrite --config configs/synthetic/fusion.yaml --set "data.root=$data" \
    --set "fusion.depth_checkpoint=$out/mono/last.pt" --set "fusion.mvs_checkpoint=$out/$mvs/last.pt" \
    --checkpoint "$out/mono/last.pt" --mode fused --set "data.test_sequences=$seq" --set eval.frame_stride=4 \
    "${paper[@]}" "$@" --label "$name, sequence $seq" --json "$out/eval_${seq}_$name.json" \
    --out-dir "$out/eval_${seq}_$name"
}
evaluate 05 0 mvs
for w in 1 4 16 64; do evaluate 05 "spread$w" mvs --set "fusion.consistency.spread_weight=$w"; done
for b in 0.5 1 1.5 2 4; do evaluate 05 "uncertainty$b" mvs --set "fusion.consistency.uncertainty_weight=$b"; done
for k in 2 3; do evaluate 05 "gate$k" mvs --set "fusion.filter.max_depth_ratio=$k"; done
for m in 0 0.05; do evaluate 05 "photometric$m" mvs --set fusion.filter.photometric_gate=true --set "fusion.filter.photometric_margin=$m"; done
chosen=(--set fusion.consistency.uncertainty_weight=1.5 --set fusion.filter.photometric_gate=true)
evaluate 05 uncertainty1.5_photometric0 mvs "${chosen[@]}"
evaluate 05 pd_0 mvs_pd
for b in 1 2; do evaluate 05 "pd_uncertainty$b" mvs_pd --set "fusion.consistency.uncertainty_weight=$b"; done
for m in 0 0.05; do evaluate 05 "pd_photometric$m" mvs_pd --set fusion.filter.photometric_gate=true --set "fusion.filter.photometric_margin=$m"; done
[ $validation_only -eq 1 ] && exit 0

# The settings chosen on sequence 05 (docs/results.md), each once on the test sequence.
evaluate 09 0 mvs
evaluate 09 spread64 mvs --set fusion.consistency.spread_weight=64
evaluate 09 uncertainty1.5 mvs --set fusion.consistency.uncertainty_weight=1.5
evaluate 09 photometric0 mvs --set fusion.filter.photometric_gate=true
evaluate 09 uncertainty1.5_photometric0 mvs "${chosen[@]}"
evaluate 09 pd_0 mvs_pd
evaluate 09 pd_photometric0 mvs_pd --set fusion.filter.photometric_gate=true

# Stage 2 (train_fusion, 300 steps on sequence 00, the stage-1 DepthNet as the frozen prior) with
# the paper's setting and with the chosen levers, for each MVSNet; then its DepthNet alone
# (mono_after_fusion) and as the prior of the fused evaluation, on the test sequence.
stage2() {  # stage2 NAME MVSNET [--set KEY=VALUE ...]
  local name="$1" mvs="$2"; shift 2
  "$bin" train_fusion --config configs/synthetic/fusion.yaml --set "data.root=$data" --set "train.out_dir=$out/stage2_$name" \
    --set "fusion.depth_checkpoint=$out/mono/last.pt" --set "fusion.mvs_checkpoint=$out/$mvs/last.pt" \
    --set train.num_steps=300 --set train.resume=true "${paper[@]}" "$@"
  if [ ! -f "$out/eval_09_stage2_${name}_mono.json" ]; then
    "$bin" evaluate --overwrite --config configs/synthetic/mono.yaml --set "data.root=$data" --mode mono \
      --checkpoint "$out/stage2_$name/last.pt" --label "mono after stage 2 ($name)" \
      --json "$out/eval_09_stage2_${name}_mono.json" --out-dir "$out/eval_09_stage2_${name}_mono"
  fi
  if [ ! -f "$out/eval_09_stage2_$name.json" ]; then
    "$bin" evaluate --overwrite --config configs/synthetic/fusion.yaml --set "data.root=$data" \
      --set "fusion.depth_checkpoint=$out/mono/last.pt" --set "fusion.mvs_checkpoint=$out/$mvs/last.pt" \
      --checkpoint "$out/stage2_$name/last.pt" --mode fused --set eval.frame_stride=4 \
      "${paper[@]}" "$@" \
      --label "fused after stage 2 ($name)" --json "$out/eval_09_stage2_$name.json" --out-dir "$out/eval_09_stage2_$name"
  fi
}
if [ ! -f "$out/eval_09_stage1_mono.json" ]; then
  "$bin" evaluate --overwrite --config configs/synthetic/mono.yaml --set "data.root=$data" --mode mono \
    --checkpoint "$out/mono/last.pt" --label "mono (stage 1)" --json "$out/eval_09_stage1_mono.json" \
    --out-dir "$out/eval_09_stage1_mono"
fi
stage2 0 mvs
stage2 chosen mvs "${chosen[@]}"
stage2 pd_0 mvs_pd
stage2 pd_photometric0 mvs_pd --set fusion.filter.photometric_gate=true
