#!/usr/bin/env bash
# The main job: set up, render the synthetic driving dataset (train and test sequences), then run
# every stage this build has and print the table. Results go to runs/demo/ (report.json).
#   scripts/demo.sh [--quick]
#
# Stages in this build: data (synthetic KITTI layout + velodyne ground truth) and evaluation.
# The training stages (train_mono, train_mvs, train_fusion) are not built yet; the table shows the
# per-image constant-depth baseline they have to beat, and the velodyne-vs-dense GT check.
set -euo pipefail
cd "$(dirname "$0")/.."

quick=0
[ "${1:-}" = "--quick" ] && quick=1

scripts/setup.sh
bin=build/fusiondepth
out=runs/demo
data=data/synthetic
mkdir -p "$out"

if [ $quick -eq 1 ]; then
  frames=20; height=96; width=320; data=data/synthetic_quick
else
  frames=200; height=192; width=640
fi

if [ ! -f "$data/poses/09.txt" ]; then
  echo "== rendering the synthetic dataset into $data ($frames frames per sequence, ${width}x${height})"
  rm -rf "$data"
  "$bin" make_synthetic --out "$data" --sequences 00,01,02,09 --frames "$frames" \
    --height "$height" --width "$width" --seed 0
fi

echo "== ground truth from the simulated velodyne (depth_velo) for sequence 09"
"$bin" velodyne_to_depth --data "$data" --sequences 09 --out-dir depth_velo --overwrite > /dev/null

gt="$data/sequences/09/depth_2"
echo "== evaluation on test sequence 09"
"$bin" evaluate --gt-dir "$gt" --constant-baseline --json "$out/constant.json" > "$out/constant.txt"
"$bin" evaluate --pred-dir "$gt" --gt-dir "$data/sequences/09/depth_velo" --json "$out/velodyne_gt.json" \
  > "$out/velodyne_gt.txt"

{
  printf '{"constant_baseline": %s, "dense_gt_vs_velodyne": %s}\n' \
    "$(cat "$out/constant.json")" "$(cat "$out/velodyne_gt.json")"
} > "$out/report.json"

echo
head -n 1 "$out/constant.txt"
sed -n 2p "$out/constant.txt"
sed -n 2p "$out/velodyne_gt.txt" | sed 's/^predictions    /dense GT vs velodyne GT/'
echo
echo "report: $out/report.json"
