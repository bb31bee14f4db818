#!/usr/bin/env bash
# The main job: set up, render the synthetic driving dataset (train and test sequences), train
# every stage this build has, evaluate, and print the table. Results: runs/demo/report.json.
#   scripts/demo.sh [--quick] [--grain A] [--bin FILE] [--root DIR]
#     --quick: the same at tiny scale, a few minutes
#     --bin FILE: run this fusiondepth program (setup and build are skipped)
#     --root DIR: data/ and runs/ under DIR instead of the checkout
#     --grain A: the plain walls' and trucks' albedo grain (make_synthetic --low-texture-grain A),
#                default 0.4; the data goes to data/synthetic[_quick]_grainA (A = 0: data/synthetic
#                [_quick], nearly uniform walls, the demo's scene in earlier versions). The
#                default's run is runs/demo[_quick], another A's runs/demo[_quick]_grainA.
#
# Stages: data; stage 1: monocular (train_mono), multi-view (train_mvs, self-supervised on the
# driving sequences, and supervised on synthetic indoor scenes in the DTU layout = the paper's
# "pretrained on DTU" analogue); stage 2: online fusion retraining (train_fusion) with each
# MVSNet, then test-time fusion (evaluate --mode fused). A killed demo resumes.
set -euo pipefail
cd "$(dirname "$0")/.."

quick=0; grain=0.4; default_grain=0.4; bin=""; root=.
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=1; shift ;;
    --bin)
      [ $# -ge 2 ] && [ -x "$2" ] || { echo "demo.sh: --bin needs the path of a fusiondepth program" >&2; exit 2; }
      bin="$(realpath "$2")"; shift 2 ;;
    --root)
      [ $# -ge 2 ] || { echo "demo.sh: --root needs a folder" >&2; exit 2; }
      root="$2"; shift 2 ;;
    --grain)
      [ $# -ge 2 ] || { echo "demo.sh: --grain needs a value in [0, 1]" >&2; exit 2; }
      grain="$2"; shift 2 ;;
    *) echo "demo.sh: unknown argument '$1' (usage: scripts/demo.sh [--quick] [--grain A] [--bin FILE] [--root DIR])" >&2
       exit 2 ;;
  esac
done
if ! [[ "$grain" =~ ^(0|1|0?\.[0-9]+|1\.0*)$ ]]; then
  echo "demo.sh: --grain '$grain' is not a number in [0, 1]" >&2; exit 2
fi
grain=$(awk -v g="$grain" 'BEGIN { print g + 0 }')  # one spelling per value: .4, 0.40 -> 0.4

if [ -z "$bin" ]; then
  scripts/setup.sh
  bin=build/fusiondepth
fi
if [ $quick -eq 1 ]; then
  data=$root/data/synthetic_quick; indoor=$root/data/indoor_dtu_quick; frames=24; out=$root/runs/demo_quick
  mono_steps=60; mvs_steps=20; pd_steps=20; fusion_steps=8; extra=(--set train.checkpoint_every=30 --set train.val_every=0)
  fused_eval=(--set eval.frame_stride=4); infer_stride=4
else
  data=$root/data/synthetic; indoor=$root/data/indoor_dtu; frames=200; out=$root/runs/demo
  mono_steps=4000; mvs_steps=1200; pd_steps=200; fusion_steps=300; extra=(); fused_eval=(); infer_stride=4
fi
grain_args=()
if [ "$grain" != 0 ]; then data="${data}_grain$grain"; grain_args=(--low-texture-grain "$grain"); fi
[ "$grain" = "$default_grain" ] || out="${out}_grain$grain"
# A demo folder holds one scene's run: a killed demo resumes there, so another scene's run (or an
# older demo's, which did not record its scene) must not be resumed on this data.
scene="low_texture_grain $grain"
if [ -d "$out" ] && [ -n "$(ls -A "$out")" ] && [ "$(cat "$out/scene.txt" 2> /dev/null)" != "$scene" ]; then
  echo "demo.sh: $out holds a run on another scene ($(cat "$out/scene.txt" 2> /dev/null ||
    echo "no scene.txt: an earlier version's demo, its scene not recorded")), not $scene; move it away or delete it" >&2
  exit 2
fi
mkdir -p "$out"
echo "$scene" > "$out/scene.txt"

if [ ! -f "$data/poses/09.txt" ]; then
  echo "== rendering the synthetic driving dataset into $data ($frames frames per sequence, 640x192)"
  rm -rf "$data"
  "$bin" make_synthetic --out "$data" --sequences 00,01,02,05,09 --frames "$frames" --height 192 --width 640 --seed 0 \
    "${grain_args[@]}"
elif [ ! -f "$data/poses/05.txt" ]; then
  echo "== rendering validation sequence 05 into $data"
  rm -rf "$data/sequences/05"
  "$bin" make_synthetic --out "$data" --sequences 05 --frames "$frames" --height 192 --width 640 --seed 0 \
    "${grain_args[@]}"
fi
if [ ! -f "$indoor/Cameras/pair.txt" ]; then
  echo "== rendering the synthetic indoor scenes (DTU layout) into $indoor"
  rm -rf "$indoor"
  "$bin" make_synthetic --out "$indoor" --preset indoor --format dtu --sequences 01,02 --frames 30 \
    --height 128 --width 160 --seed 0
fi
echo "== ground truth from the simulated velodyne (depth_velo) for test sequence 09"
"$bin" velodyne_to_depth --data "$data" --sequences 09 --out-dir depth_velo --overwrite > /dev/null

mono=(--config configs/synthetic/mono.yaml --set "data.root=$data" --set "train.out_dir=$out/mono"
      --set "train.num_steps=$mono_steps" "${extra[@]}")
mvs=(--config configs/synthetic/mvs.yaml --set "data.root=$data" --set "train.out_dir=$out/mvs"
     --set "train.num_steps=$mvs_steps" "${extra[@]}")
pd=(--config configs/synthetic/mvs_indoor_supervised.yaml --set "data.root=$indoor" --set "train.out_dir=$out/mvs_pd"
    --set "train.num_steps=$pd_steps" --set data.train_sequences=01,02 "${extra[@]}")

fusion=(--config configs/synthetic/fusion.yaml --set "data.root=$data" --set "train.out_dir=$out/fusion"
        --set "fusion.depth_checkpoint=$out/mono/last.pt" --set "fusion.mvs_checkpoint=$out/mvs/last.pt"
        --set "train.num_steps=$fusion_steps" "${extra[@]}")
fusion_pd=(--config configs/synthetic/fusion.yaml --set "data.root=$data" --set "train.out_dir=$out/fusion_pd"
           --set "fusion.depth_checkpoint=$out/mono/last.pt" --set "fusion.mvs_checkpoint=$out/mvs_pd/last.pt"
           --set "train.num_steps=$fusion_steps" "${extra[@]}")

# The indoor-supervised MVSNet's fused depth reports the Gaussian sigma (docs/results.md "The
# reported uncertainty": it ranks that fusion's errors better on validation sequence 05, and the
# self-supervised one's worse). It changes the reported uncertainty only, never the depth.
pd_sigma=(--set fusion.filter.reported_sigma=gaussian)

stage() {  # stage NAME COMMAND...
  local name="$1"; shift
  echo "== $name"
  local start; start=$(date +%s)
  "$@" --set train.resume=true
  echo "$name took $(( $(date +%s) - start )) s"
}
stage "stage 1: train_mono ($mono_steps steps)" "$bin" train_mono "${mono[@]}"
stage "stage 1: train_mvs, self-supervised ($mvs_steps steps)" "$bin" train_mvs "${mvs[@]}"
stage "stage 1: train_mvs, supervised on indoor DTU-layout scenes ($pd_steps steps)" "$bin" train_mvs "${pd[@]}"
stage "stage 2: train_fusion with the self-supervised MVSNet ($fusion_steps steps)" "$bin" train_fusion "${fusion[@]}"
stage "stage 2: train_fusion with the indoor-supervised MVSNet ($fusion_steps steps)" "$bin" train_fusion "${fusion_pd[@]}"

gt="$data/sequences/09/depth_2"
echo "== evaluation on test sequence 09"
"$bin" evaluate --overwrite "${mono[@]}" --mode mono --label "mono (pretrained)" --json "$out/mono.json" > "$out/mono.txt"
"$bin" evaluate --overwrite "${mvs[@]}" --mode mvs --label "MVS only" --json "$out/mvs.json" > "$out/mvs.txt"
"$bin" evaluate --overwrite "${mvs[@]}" --mode mvs --checkpoint "$out/mvs_pd/last.pt" --out-dir "$out/mvs_pd/eval_driving" \
  --label "MVS only, indoor-supervised" --json "$out/mvs_pd.json" > "$out/mvs_pd.txt"
"$bin" evaluate --overwrite "${fusion[@]}" "${fused_eval[@]}" --mode fused --label "fused" --json "$out/fused.json" > "$out/fused.txt"
"$bin" evaluate --overwrite "${mono[@]}" --mode mono --checkpoint "$out/fusion/last.pt" --out-dir "$out/fusion/eval_mono" \
  --label "mono after online fusion" --json "$out/mono_after_fusion.json" > "$out/mono_after_fusion.txt"
"$bin" evaluate --overwrite "${fusion_pd[@]}" "${fused_eval[@]}" "${pd_sigma[@]}" --mode fused \
  --label "fused, indoor-supervised MVSNet (p.d.)" \
  --json "$out/fused_pd.json" > "$out/fused_pd.txt"
# The indoor-supervised MVSNet at test time only: its observations fused into the stage-1 DepthNet
# (no stage 2 with that MVSNet, whose retraining makes the DepthNet worse on validation sequence 05).
"$bin" evaluate --overwrite "${fusion_pd[@]}" "${fused_eval[@]}" "${pd_sigma[@]}" --mode fused \
  --checkpoint "$out/mono/last.pt" \
  --out-dir "$out/fusion_pd/eval_fused_stage1" --label "fused, indoor-supervised MVSNet, stage-1 DepthNet" \
  --json "$out/fused_pd_stage1.json" > "$out/fused_pd_stage1.txt"
"$bin" evaluate --overwrite --gt-dir "$gt" --constant-baseline --label "constant (median GT)" --json "$out/constant.json" \
  > "$out/constant.txt"
"$bin" evaluate --overwrite --pred-dir "$gt" --gt-dir "$data/sequences/09/depth_velo" --label "dense GT vs velodyne GT" \
  --json "$out/velodyne_gt.json" > "$out/velodyne_gt.txt"

echo "== streaming fused inference on test sequence 09 (every ${infer_stride}th frame): depth, previews, preview video, 3D map"
"$bin" infer "${fusion[@]}" --mode fused --checkpoint "$out/fusion/last.pt" --input "$data/sequences/09" \
  --out "$out/infer_09" --overwrite --set "eval.frame_stride=$infer_stride" --ply --voxel-size 0.1 \
  --preview-video "$out/infer_09/previews.avi" --fps 5 > "$out/infer_09.txt"
cat "$out/infer_09.txt"

echo
"$bin" report --overwrite --out "$out/report.json" mono="$out/mono.json" mvs="$out/mvs.json" fused="$out/fused.json" \
  mono_after_fusion="$out/mono_after_fusion.json" fused_pd="$out/fused_pd.json" \
  fused_pd_stage1="$out/fused_pd_stage1.json" mvs_pd="$out/mvs_pd.json" \
  constant_baseline="$out/constant.json" dense_gt_vs_velodyne="$out/velodyne_gt.json" --meta "low_texture_grain=$grain"
echo
echo "each evaluation's whole report: $out/*.txt; previews: $out/{mono,mvs,fusion}/eval_*/previews/"
echo "learning curves: $out/{mono,mvs,mvs_pd,fusion,fusion_pd}/learning_curve.png"
echo "sparsification curves (before/after refinement): $out/fusion/eval_fused/sparsification_*.png"
echo "streaming inference: $out/infer_09/ (NNNNNN.png depth, NNNNNN_std.png, NNNNNN_preview.png, previews.avi,"
echo "  fused_points.ply and its rendering fused_points_view.png)"
