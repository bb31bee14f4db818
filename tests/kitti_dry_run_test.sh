#!/usr/bin/env bash
# The KITTI recipe as a user runs it: every command of the sh blocks of docs/kitti.md, verbatim
# and in order, in a scratch folder with the project's configs, on a tiny odometry benchmark
# packed as KITTI's zips (dataset/sequences/SS/{image_2,image_3,calib.txt,times.txt,velodyne},
# dataset/poses/SS.txt for 00-10 only) and the ImageNet file format torchvision publishes. The
# only change to a command: `fusiondepth SUBCOMMAND` gets --set overrides that shrink the run
# (image size, sequences, steps, hypotheses). The README's KITTI commands must be among them.
# Then the PoseNet path through fusion: every row says its scaling, and the DepthNet-alone rows
# of --mode fused are --mode mono's on the same frames; and a repeated command does not delete
# the checkpoints of the run before it.
#   kitti_dry_run_test.sh FUSIONDEPTH_BINARY WORK_DIR SOURCE_DIR
set -u
bin="$1"
work="$2"
src="$3"
source "$(dirname "$0")/lib.sh" "$work"
py=/usr/bin/python3

# 1. The benchmark: 00 and 01 train, 09 and 10 test, 11 without poses (as 11-21), both cameras.
"$bin" make_synthetic --out "$work/render" --sequences 00,01,09,10,11 --frames 14 --height 64 --width 208 \
  --seed 3 --stereo > "$work/make.log" 2>&1
check "make_synthetic --stereo exits 0" test $? -eq 0
check "camera 3 rendered" test -s "$work/render/sequences/00/image_3/000013.png"
check "camera 3 sees another view than camera 2" \
  test "$(cmp -s "$work/render/sequences/00/image_2/000005.png" "$work/render/sequences/00/image_3/000005.png"; echo $?)" -eq 1
mkdir -p "$work/home/Downloads"
"$py" - "$work/render" "$work/home/Downloads" <<'PY'
import os, sys, zipfile
render, downloads = sys.argv[1], sys.argv[2]
# What each of KITTI's odometry zips holds, under dataset/ (times.txt is in colour and calib).
parts = {"color": ("image_2", "image_3", "times.txt"), "calib": ("calib.txt", "times.txt"),
         "velodyne": ("velodyne",)}
for name, members in parts.items():
    with zipfile.ZipFile(os.path.join(downloads, f"data_odometry_{name}.zip"), "w") as z:
        for seq in sorted(os.listdir(os.path.join(render, "sequences"))):
            for m in members:
                path = os.path.join(render, "sequences", seq, m)
                files = [path] if os.path.isfile(path) else [os.path.join(path, f) for f in sorted(os.listdir(path))]
                for f in files:
                    z.write(f, os.path.join("dataset", "sequences", seq, os.path.relpath(f, os.path.join(render, "sequences", seq))))
with zipfile.ZipFile(os.path.join(downloads, "data_odometry_poses.zip"), "w") as z:
    for f in sorted(os.listdir(os.path.join(render, "poses"))):
        if int(f[:2]) <= 10:
            z.write(os.path.join(render, "poses", f), os.path.join("dataset", "poses", f))
PY
check "the benchmark's four zips written" test -s "$work/home/Downloads/data_odometry_poses.zip"

# The user's folder: the configs, and torchvision's published ImageNet file format.
user="$work/user"
mkdir -p "$user/weights"
cp -r "$src/configs" "$user/"
"$py" -c "import sys, torch, torchvision; torch.save(torchvision.models.resnet18().state_dict(), sys.argv[1])" \
  "$user/weights/resnet18-f37072fd.pth"
check "torchvision's resnet18 state_dict saved by Debian's python3-torch" test -s "$user/weights/resnet18-f37072fd.pth"

# 2. The commands of docs/kitti.md.
"$py" - "$src/docs/kitti.md" > "$work/commands.sh" <<'PY'
import sys
lines, block = [], None
for line in open(sys.argv[1]):
    if line.startswith("```"):
        block = [] if line.strip() == "```sh" and block is None else None
        continue
    if block is not None:
        lines.append(line)
print("".join(lines), end="")
PY
check "docs/kitti.md has commands" grep -q "^fusiondepth train_fusion" "$work/commands.sh"
# The README's KITTI commands are the doc's.
grep -o "fusiondepth [a-z_]* [^\`]*kitti_odometry[^\`]*" "$src/README.md" | sort -u > "$work/readme_commands.txt"
missing=0
while IFS= read -r c; do
  grep -qxF -- "$c" "$work/commands.sh" || { echo "README command not in docs/kitti.md: $c"; missing=1; }
done < "$work/readme_commands.txt"
check "every README KITTI command is in docs/kitti.md" test $missing -eq 0

shrink=(--set data.height=64 --set data.width=192 --set data.num_workers=0 --set train.threads=2
        --set "model.mvs.num_depths=[8,4,2]" --set data.test_sequences=09,10)
train_shrink=(--set data.train_sequences=00,01 --set data.val_stride=5 --set train.num_steps=2 --set train.batch_size=2
              --set train.val_every=1 --set train.val_batches=1 --set train.checkpoint_every=0)
ran="$work/ran.txt"
: > "$ran"
fusiondepth() {  # the doc's `fusiondepth SUBCOMMAND ...`, shrunk
  local sub="$1"
  shift
  local extra=()
  case "$sub" in
    train_*) extra=("${shrink[@]}" "${train_shrink[@]}") ;;
    evaluate) extra=("${shrink[@]}") ;;
  esac
  echo "fusiondepth $sub $*" >> "$ran"
  "$bin" "$sub" "$@" "${extra[@]}" >> "$work/recipe.log" 2>&1
  local rc=$?
  check "exit 0: fusiondepth $sub $*" test $rc -eq 0
  [ $rc -eq 0 ] || tail -5 "$work/recipe.log"
  return $rc
}
(
  cd "$user" || exit 1
  export HOME="$work/home"
  source "$work/commands.sh"
) > "$work/recipe.out" 2>&1
cat "$work/recipe.out"
check "every fusiondepth command of the doc ran" \
  test "$(grep -c '^fusiondepth ' "$ran")" -eq "$(grep -c '^fusiondepth ' "$work/commands.sh")"
check "unpacked as KITTI: camera 3 and velodyne of 00" \
  test -s "$user/data/kitti_odometry/dataset/sequences/00/image_3/000000.png" -a \
       -s "$user/data/kitti_odometry/dataset/sequences/00/velodyne/000000.bin"
check "no poses for 11" test ! -e "$user/data/kitti_odometry/dataset/poses/11.txt"
check "velodyne GT of 09" test -s "$user/data/kitti_odometry/dataset/sequences/09/depth_2/000000.png"
for stage in mono mvs fusion; do
  check "runs/kitti/$stage/last.pt" test -s "$user/runs/kitti/$stage/last.pt"
done
check "the validation loss is logged (held-out frames)" \
  awk -F, 'NR == 1 { for (i = 1; i <= NF; ++i) if ($i == "val_loss") c = i } NR == 3 && $c != "nan" && $c != "" { ok = 1 } END { exit !ok }' \
  "$user/runs/kitti/mono/log.csv"

# 3. Scoring of the PoseNet path.
fused="$user/runs/kitti/fused.json"
check "fused row: mvs_alignment" "$py" -c "import json,sys; j=json.load(open(sys.argv[1])); sys.exit(j['scaling'] != 'mvs_alignment')" "$fused"
check "DepthNet alone inside --mode fused: median scaling" \
  "$py" -c "import json,sys; j=json.load(open(sys.argv[1])); sys.exit(not (j['mono']['scaling'] == 'median' and j['on_refined']['mono']['scaling'] == 'median' and j['mvs']['scaling'] == 'metric'))" "$fused"
check "--mode mono: median scaling" \
  "$py" -c "import json,sys; j=json.load(open(sys.argv[1])); sys.exit(not (j['scaling'] == 'median' and j['median_scaling']))" \
  "$user/runs/kitti/mono_after_fusion.json"
check "the DepthNet-alone rows of --mode fused are --mode mono's on the same frames" "$py" - \
  "$user/runs/kitti/fusion/eval_fused/frames_mono.csv" "$user/runs/kitti/fusion/eval_mono/frames.csv" <<'PY'
import csv, sys
fused = {r["frame"]: r for r in csv.DictReader(open(sys.argv[1]))}
mono = {r["frame"]: r for r in csv.DictReader(open(sys.argv[2]))}
common = sorted(set(fused) & set(mono))
bad = [(f, k, fused[f][k], mono[f][k]) for f in common for k in ("abs_rel", "rmse", "a1", "scale")
       if abs(float(fused[f][k]) - float(mono[f][k])) > 1e-4 * max(1.0, abs(float(mono[f][k])))]
print(f"{len(common)} common frames of {len(fused)} fused and {len(mono)} mono; {len(bad)} differ {bad[:3]}")
sys.exit(len(common) < 8 or len(bad) > 0 or any(float(mono[f]["scale"]) == 1.0 for f in common))
PY

# 4. Nothing lost: the same command again neither trains nor deletes; --overwrite starts afresh.
cp "$user/runs/kitti/mono/last.pt" "$work/mono_before.pt"
(cd "$user" && "$bin" train_mono --config configs/kitti_odometry/mono.yaml "${shrink[@]}" "${train_shrink[@]}") \
  > "$work/again.log" 2> "$work/again.err"
check "a repeated train_mono is refused (exit 1)" test $? -eq 1
check "one line naming the folder and both choices" \
  grep -q "^fusiondepth: error: train_mono: runs/kitti/mono holds the checkpoints of an earlier run (.*last.pt): continue it with --set train.resume=true, or start afresh over it with --overwrite" \
  "$work/again.err"
check "the earlier checkpoint is untouched" cmp -s "$user/runs/kitti/mono/last.pt" "$work/mono_before.pt"
(cd "$user" && "$bin" train_mono --config configs/kitti_odometry/mono.yaml "${shrink[@]}" "${train_shrink[@]}" --overwrite) \
  > "$work/overwrite.log" 2>&1
check "--overwrite starts afresh (exit 0)" test $? -eq 0
(cd "$user" && "$bin" evaluate --config configs/kitti_odometry/mono.yaml --mode mono --json runs/kitti/mono.json \
  "${shrink[@]}") > /dev/null 2> "$work/eval_again.err"
check "a repeated evaluate is refused (its JSON exists)" \
  grep -q "^fusiondepth: error: evaluate: runs/kitti/mono.json already holds a file; .*--overwrite" "$work/eval_again.err"
(cd "$user" && "$bin" evaluate --config configs/kitti_odometry/mono.yaml --mode mono --out-dir runs/kitti/mono/eval_mono \
  "${shrink[@]}") > /dev/null 2> "$work/eval_again2.err"
check "... and so is its folder" grep -q "evaluate: runs/kitti/mono/eval_mono already holds files" "$work/eval_again2.err"
(cd "$user" && "$bin" evaluate --config configs/kitti_odometry/mono.yaml --mode mono --json runs/kitti/mono.json \
  "${shrink[@]}" --overwrite) > /dev/null 2>&1
check "evaluate --overwrite evaluates again" test $? -eq 0
(cd "$user" && "$bin" make_synthetic --out data/kitti_odometry/dataset --sequences 09 --frames 3 --height 64 --width 192) \
  > /dev/null 2> "$work/make_again.err"
check "make_synthetic over a sequence of the dataset is refused" grep -q "sequences/09 already holds a sequence.*--overwrite" "$work/make_again.err"
exit $fail
