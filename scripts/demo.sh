#!/usr/bin/env bash
# The main job: set up, render the synthetic driving dataset (train and test sequences), train
# every stage this build has, evaluate, and print the table. Results: runs/demo/report.json.
#   scripts/demo.sh [--quick]        (--quick: the same at tiny scale, a few minutes)
#
# Stages in this build: data, monocular (train_mono + evaluate --mode mono). The multi-view and
# fusion stages are not built yet.
set -euo pipefail
cd "$(dirname "$0")/.."

quick=0
[ "${1:-}" = "--quick" ] && quick=1

scripts/setup.sh
bin=build/fusiondepth
out=runs/demo
mkdir -p "$out"

if [ $quick -eq 1 ]; then
  data=data/synthetic_quick; frames=24; steps=60; out=runs/demo_quick
else
  data=data/synthetic; frames=200; steps=1500
fi
mkdir -p "$out"
set_args=(--set "data.root=$data" --set "train.out_dir=$out/mono" --set "train.num_steps=$steps")
[ $quick -eq 1 ] && set_args+=(--set train.checkpoint_every=30 --set train.val_every=30)

if [ ! -f "$data/poses/09.txt" ]; then
  echo "== rendering the synthetic dataset into $data ($frames frames per sequence, 640x192)"
  rm -rf "$data"
  "$bin" make_synthetic --out "$data" --sequences 00,01,02,09 --frames "$frames" \
    --height 192 --width 640 --seed 0
fi

echo "== ground truth from the simulated velodyne (depth_velo) for test sequence 09"
"$bin" velodyne_to_depth --data "$data" --sequences 09 --out-dir depth_velo --overwrite > /dev/null

echo "== stage 1: train_mono ($steps steps; log: $out/mono/log.csv)"
start=$(date +%s)
"$bin" train_mono --config configs/synthetic/mono.yaml "${set_args[@]}" --set train.resume=true
echo "train_mono took $(( $(date +%s) - start )) s"

gt="$data/sequences/09/depth_2"
echo "== evaluation on test sequence 09"
"$bin" evaluate --config configs/synthetic/mono.yaml "${set_args[@]}" --mode mono \
  --label "mono (pretrained)" --json "$out/mono.json" > "$out/mono.txt"
"$bin" evaluate --gt-dir "$gt" --constant-baseline --label "constant (median GT)" --json "$out/constant.json" > "$out/constant.txt"
"$bin" evaluate --pred-dir "$gt" --gt-dir "$data/sequences/09/depth_velo" \
  --label "dense GT vs velodyne GT" --json "$out/velodyne_gt.json" \
  > "$out/velodyne_gt.txt"

printf '{"mono": %s, "constant_baseline": %s, "dense_gt_vs_velodyne": %s}\n' \
  "$(cat "$out/mono.json")" "$(cat "$out/constant.json")" "$(cat "$out/velodyne_gt.json")" > "$out/report.json"

echo
head -n 1 "$out/mono.txt"
sed -n 2p "$out/mono.txt"
sed -n 2p "$out/constant.txt"
sed -n 2p "$out/velodyne_gt.txt"
sed -n 3p "$out/mono.txt"
echo
echo "report: $out/report.json; previews: $out/mono/eval_mono/previews/"
