#!/usr/bin/env bash
# The fusion levers' table of docs/results.md: stage-1 networks on the demo's grained scene
# (shorter than the demo's: DepthNet 1500 steps, MVSNet 400), then the fused evaluation of every
# 4th frame with each value of fusion.consistency.spread_weight on validation sequence 05, and
# with 0 and the chosen value on test sequence 09. Resumes where it stopped; about an hour on
# 2 cores. Results: runs/lever/eval_SEQ_W.json.
#   scripts/levers.sh [--bin FILE]
set -euo pipefail
cd "$(dirname "$0")/.."
bin=""
if [ "${1:-}" = "--bin" ]; then
  [ $# -ge 2 ] && [ -x "$2" ] || { echo "levers.sh: --bin needs the path of a fusiondepth program" >&2; exit 2; }
  bin="$(realpath "$2")"
elif [ $# -gt 0 ]; then
  echo "levers.sh: unknown argument '$1' (usage: scripts/levers.sh [--bin FILE])" >&2; exit 2
fi
if [ -z "$bin" ]; then
  scripts/setup.sh
  bin=build/fusiondepth
fi
data=data/synthetic_grain0.4
out=runs/lever
if [ ! -f "$data/poses/09.txt" ] || [ ! -f "$data/poses/05.txt" ]; then
  echo "levers.sh: $data is missing; scripts/demo.sh renders it" >&2; exit 2
fi
"$bin" train_mono --config configs/synthetic/mono.yaml --set "data.root=$data" --set "train.out_dir=$out/mono" \
  --set train.num_steps=1500 --set train.resume=true
"$bin" train_mvs --config configs/synthetic/mvs.yaml --set "data.root=$data" --set "train.out_dir=$out/mvs" \
  --set train.num_steps=400 --set train.resume=true
evaluate() {  # evaluate SEQUENCE WEIGHT
  "$bin" evaluate --overwrite --config configs/synthetic/fusion.yaml --set "data.root=$data" \
    --set "fusion.depth_checkpoint=$out/mono/last.pt" --set "fusion.mvs_checkpoint=$out/mvs/last.pt" \
    --checkpoint "$out/mono/last.pt" --mode fused --set "data.test_sequences=$1" --set eval.frame_stride=4 \
    --set "fusion.consistency.spread_weight=$2" --label "spread $2, sequence $1" --json "$out/eval_$1_$2.json" \
    --out-dir "$out/eval_$1_$2"
}
for w in 0 1 4 16 64; do evaluate 05 "$w"; done
for w in 0 16; do evaluate 09 "$w"; done
