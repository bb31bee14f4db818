#!/usr/bin/env bash
# The stage-2 table of docs/results.md ("Stage 2's NLL mask"): stage 2 (train_fusion, the demo's
# 300 steps) from the demo's stage-1 networks with each setting of fusion.nll_max_depth_ratio,
# then its DepthNet alone and as the prior of the fused evaluation, every 4th frame of validation
# sequence 05; the same with the indoor-supervised MVSNet for the chosen setting; then the chosen
# setting once on test sequence 09 (all frames, as the demo evaluates). With the chosen rows and the
# stage-1 DepthNet with the indoor-supervised MVSNet, the fused depth with each
# fusion.filter.reported_sigma (docs/results.md "The reported uncertainty") on 05, and the chosen
# one (gaussian for the indoor-supervised MVSNet) on 09.
# Needs a demo run's stage 1 (scripts/demo.sh: runs/demo/{mono,mvs,mvs_pd}/last.pt under --root)
# and its data. Resumes where it stopped (a trained row or an evaluation whose JSON exists is not
# run again). About 70 min on 2 cores (50 min with --validation).
# Every row is configs/synthetic/fusion.yaml (the demo's stage 2) with its own k.
# Results: runs/stage2/NAME/{val,test}_{mono,fused}.json (NAME nllK: fusion.nll_max_depth_ratio=K,
# 0 = off, the paper's eq. 11; pd_nllK: the same with the indoor-supervised MVSNet; the reported
# sigma rows: runs/stage2/{nll2,pd_nll2,stage1_pd}/{val,test}_fused_sigma_SETTING.json).
#   scripts/stage2_levers.sh [--validation] [--bin FILE] [--root DIR]
#     --validation: the validation rows only (choose before testing)
set -euo pipefail
cd "$(dirname "$0")/.."
bin=""; root=.; validation_only=0
while [ $# -gt 0 ]; do
  case "$1" in
    --validation) validation_only=1; shift ;;
    --bin)
      [ $# -ge 2 ] && [ -x "$2" ] ||
        { echo "stage2_levers.sh: --bin needs the path of a fusiondepth program" >&2; exit 2; }
      bin="$(realpath "$2")"; shift 2 ;;
    --root)
      [ $# -ge 2 ] || { echo "stage2_levers.sh: --root needs a folder" >&2; exit 2; }
      root="$2"; shift 2 ;;
    *) echo "stage2_levers.sh: unknown argument '$1'" \
         "(usage: scripts/stage2_levers.sh [--validation] [--bin FILE] [--root DIR])" >&2; exit 2 ;;
  esac
done
if [ -z "$bin" ]; then
  scripts/setup.sh
  bin=build/fusiondepth
fi
data=$root/data/synthetic_grain0.4
demo=$root/runs/demo
out=$root/runs/stage2
for f in "$demo/mono/last.pt" "$demo/mvs/last.pt" "$demo/mvs_pd/last.pt" "$data/poses/05.txt" "$data/poses/09.txt"; do
  [ -f "$f" ] || { echo "stage2_levers.sh: $f is missing: run scripts/demo.sh --root $root first" >&2; exit 2; }
done
mkdir -p "$out"

# The fusion config's arguments with each MVSNet (the rows name it: mvs or mvs_pd).
fusion_mvs=(--config configs/synthetic/fusion.yaml --set "data.root=$data"
            --set "fusion.depth_checkpoint=$demo/mono/last.pt" --set "fusion.mvs_checkpoint=$demo/mvs/last.pt")
fusion_mvs_pd=(--config configs/synthetic/fusion.yaml --set "data.root=$data"
               --set "fusion.depth_checkpoint=$demo/mono/last.pt" --set "fusion.mvs_checkpoint=$demo/mvs_pd/last.pt")
stage2() {  # stage2 NAME MVSNET [--set KEY=VALUE ...]: train, then evaluate on 05
  local name="$1" mvs="$2"; shift 2
  local dir="$out/$name" first="$out/${mvs}_observations"
  # The frozen MVSNet's observations of the training frames are the same for every row (the
  # cache checks that the MVSNet and the check options match, and recomputes them otherwise).
  if [ ! -d "$dir/observations" ] && [ -d "$first" ]; then
    mkdir -p "$dir"; cp -r "$first" "$dir/observations"
  fi
  local -n fusion="fusion_$mvs"
  "$bin" train_fusion "${fusion[@]}" --set "train.out_dir=$dir" --set train.num_steps=300 --set train.resume=true "$@"
  [ -d "$first" ] || cp -r "$dir/observations" "$first"
  evaluate "$name" "$mvs" 05 val "$@"
}
evaluate() {  # evaluate NAME MVSNET SEQUENCE PREFIX [--set KEY=VALUE ...]
  local name="$1" mvs="$2" seq="$3" prefix="$4"; shift 4
  local dir="$out/$name" stride=()
  local -n fusion="fusion_$mvs"
  # (mono.yaml validates on 05 during training; evaluating on it needs that list empty.)
  [ "$seq" = 05 ] && stride=(--set eval.frame_stride=4 --set "data.val_sequences=[]")
  if [ ! -f "$dir/${prefix}_mono.json" ]; then
    "$bin" evaluate --overwrite --config configs/synthetic/mono.yaml --set "data.root=$data" --mode mono \
      --checkpoint "$dir/last.pt" --set "data.test_sequences=$seq" "${stride[@]}" --label "stage 2 $name, DepthNet" \
      --json "$dir/${prefix}_mono.json" --out-dir "$dir/${prefix}_mono"
  fi
  if [ ! -f "$dir/${prefix}_fused.json" ]; then
    "$bin" evaluate --overwrite "${fusion[@]}" --checkpoint "$dir/last.pt" --mode fused \
      --set "data.test_sequences=$seq" "${stride[@]}" "$@" --label "stage 2 $name, fused" \
      --json "$dir/${prefix}_fused.json" --out-dir "$dir/${prefix}_fused"
  fi
}
if [ ! -f "$out/stage1_val_mono.json" ]; then
  "$bin" evaluate --overwrite --config configs/synthetic/mono.yaml --set "data.root=$data" --mode mono \
    --checkpoint "$demo/mono/last.pt" --set data.test_sequences=05 --set "data.val_sequences=[]" \
    --label "stage 1 DepthNet" --json "$out/stage1_val_mono.json" --out-dir "$out/stage1_val_mono"
fi
for k in 0 1.25 1.5 2; do stage2 "nll$k" mvs --set "fusion.nll_max_depth_ratio=$k"; done
chosen=(--set fusion.nll_max_depth_ratio=2)
stage2 pd_nll0 mvs_pd --set fusion.nll_max_depth_ratio=0
stage2 pd_nll2 mvs_pd "${chosen[@]}"

# The reported uncertainty (docs/results.md "The reported uncertainty"): the fused depth of the
# chosen rows, and of the stage-1 DepthNet with the indoor-supervised MVSNet, with each
# fusion.filter.reported_sigma (the same depth; only the sparsification differs).
sigma_row() {  # sigma_row DIR MVSNET CHECKPOINT SEQUENCE PREFIX SETTING...
  local dir="$1" mvs="$2" checkpoint="$3" seq="$4" prefix="$5" s stride=()
  shift 5
  local -n fusion="fusion_$mvs"
  [ "$seq" = 05 ] && stride=(--set eval.frame_stride=4 --set "data.val_sequences=[]")
  mkdir -p "$dir"
  for s in "$@"; do
    [ -f "$dir/${prefix}_fused_sigma_$s.json" ] && continue
    "$bin" evaluate --overwrite "${fusion[@]}" --checkpoint "$checkpoint" --mode fused \
      --set "data.test_sequences=$seq" "${stride[@]}" "${chosen[@]}" --set "fusion.filter.reported_sigma=$s" \
      --label "$(basename "$dir"), fused, reported sigma $s" \
      --json "$dir/${prefix}_fused_sigma_$s.json" --out-dir "$dir/${prefix}_fused_sigma_$s"
  done
}
sigma_row "$out/nll2" mvs "$out/nll2/last.pt" 05 val filter gaussian
sigma_row "$out/pd_nll2" mvs_pd "$out/pd_nll2/last.pt" 05 val filter gaussian
sigma_row "$out/stage1_pd" mvs_pd "$demo/mono/last.pt" 05 val filter gaussian
[ $validation_only -eq 1 ] && exit 0

# The setting chosen on sequence 05 (docs/results.md), once on test sequence 09 (the same runs as
# the demo's stage 2 with configs/synthetic/fusion.yaml, whose k is the chosen one).
evaluate nll2 mvs 09 test "${chosen[@]}"
evaluate pd_nll2 mvs_pd 09 test "${chosen[@]}"
# The setting chosen for each MVSNet (filter: the test_fused.json of nll2 above).
sigma_row "$out/pd_nll2" mvs_pd "$out/pd_nll2/last.pt" 09 test gaussian
sigma_row "$out/stage1_pd" mvs_pd "$demo/mono/last.pt" 09 test gaussian
