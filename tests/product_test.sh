#!/usr/bin/env bash
# The product path end to end on the command line: a synthetic sequence also encoded as a video
# (make_synthetic --video-fps), two training steps per stage, `export` (TorchScript, and opened by
# Python's torch.jit.load when Debian's python3-torch is installed), and `infer` on an image
# folder, a KITTI sequence and the video in mono and fused mode, with previews, a preview video and
# the voxel-downsampled point cloud. The video's depth must match the sequence's. Its models are
# the fixture of the package.example_* tests (the examples/ programs).
#   product_test.sh FUSIONDEPTH_BINARY WORK_DIR SOURCE_DIR
set -u
bin="$1"
work="$2"
src="$3"
source "$(dirname "$0")/lib.sh" "$work"

"$bin" make_synthetic --out "$work/data" --sequences 00,09 --frames 8 --height 64 --width 128 \
  --seed 4 --no-velodyne --video-fps 10 > "$work/make.log" 2>&1
check "make_synthetic --video-fps exits 0" test $? -eq 0
check "sequence encoded as a video" test -s "$work/data/sequences/09/image_2.avi"

common=(--set "data.root=$work/data" --set data.height=64 --set data.width=128 --set data.train_sequences=00
        --set data.test_sequences=09 --set train.num_steps=2 --set train.batch_size=2 --set train.val_every=0
        --set train.threads=2 --set data.num_workers=1)
"$bin" train_mono --config "$src/configs/synthetic/mono.yaml" "${common[@]}" --set "train.out_dir=$work/mono" \
  --set model.pose.source=gt --set model.depth.init_depth=10 > "$work/mono.log" 2>&1
check "train_mono (2 steps) exits 0" test $? -eq 0
"$bin" train_mvs --config "$src/configs/synthetic/mvs.yaml" "${common[@]}" --set "train.out_dir=$work/mvs" \
  > "$work/mvs.log" 2>&1
check "train_mvs (2 steps) exits 0" test $? -eq 0

# TorchScript export; the config is found beside the checkpoint.
"$bin" export --checkpoint "$work/mono/last.pt" --out "$work/depth_net.pt" > "$work/export.log" 2>&1
check "export exits 0" test $? -eq 0
check "TorchScript archive written" test -s "$work/depth_net.pt"
if /usr/bin/python3 -c "import torch" 2> /dev/null; then
  /usr/bin/python3 - "$work/depth_net.pt" > "$work/python.log" 2>&1 <<'PY'
import sys, torch
m = torch.jit.load(sys.argv[1]); m.eval()
with torch.no_grad():
    d, s = m(torch.rand(2, 3, 64, 128))
assert d.shape == (2, 1, 64, 128) and s.shape == (2, 1, 64, 128), (d.shape, s.shape)
assert torch.isfinite(d).all() and (d > 0).all() and (s > 0).all()
assert any(k.startswith("encoder.layer1.0.conv1") for k, _ in m.named_parameters())
print("python: torch.jit.load ok", tuple(d.shape))
PY
  check "Python's torch.jit.load runs the export" test $? -eq 0
else
  echo "skip: Python's torch.jit.load (python3-torch is not installed)"
fi
expect_error "export of a missing checkpoint" "checkpoint not found: $work/nope.pt" export --checkpoint "$work/nope.pt" \
  --out "$work/x.pt"

mono_cfg="$work/mono/config.yaml"
fused=(--config "$mono_cfg" --set "fusion.mvs_checkpoint=$work/mvs/last.pt"
       --set "data.frame_ids=[0, -1, 1, -2, 2]" --set fusion.consistency.max_relative_depth_error=0.5
       --set fusion.consistency.max_reprojection_error=4)  # two training steps agree with little
seq="$work/data/sequences/09"

"$bin" infer --config "$mono_cfg" --input "$seq/image_2" --out "$work/infer_mono" > "$work/infer_mono.log" 2>&1
check "infer mono on a folder exits 0" test $? -eq 0
check "mono: depth, std and preview per image" test -s "$work/infer_mono/000007.png" -a \
  -s "$work/infer_mono/000007_std.png" -a -s "$work/infer_mono/000007_preview.png"

"$bin" infer "${fused[@]}" --mode fused --input "$seq" --out "$work/infer_seq" --ply --voxel-size 0.2 \
  > "$work/infer_seq.log" 2>&1
check "infer fused on a sequence exits 0" test $? -eq 0
check "fused: 8 frames, 4 with the full window" grep -q "infer: 8 frames .* (4 fused)" "$work/infer_seq.log"
check "fused: point cloud written" test -s "$work/infer_seq/fused_points.ply"
check "fused: the cloud has points" grep -Eq "fused_points.ply: [1-9][0-9]* points" "$work/infer_seq.log"

"$bin" infer "${fused[@]}" --mode fused --input "$seq/image_2.avi" --calib "$seq/calib.txt" \
  --poses "$work/data/poses/09.txt" --out "$work/infer_video" --preview-video "$work/previews.avi" --ply \
  > "$work/infer_video.log" 2>&1
check "infer fused on the video exits 0" test $? -eq 0
check "video: 8 frames, 4 fused" grep -q "infer: 8 frames .* (4 fused)" "$work/infer_video.log"
check "video: per-frame timing in frames.csv" test "$(wc -l < "$work/infer_video/frames.csv")" -eq 9
check "video: preview video written" test -s "$work/previews.avi"

# The video's fused depth against the sequence's (as ground truth): equal up to JPEG compression.
mkdir -p "$work/seq_depth"
for f in "$work"/infer_seq/0000??.png; do cp "$f" "$work/seq_depth/"; done
"$bin" evaluate --pred-dir "$work/infer_video" --gt-dir "$work/seq_depth" --json "$work/video_vs_seq.json" \
  > /dev/null 2>&1
check "video vs sequence evaluates" test $? -eq 0
check "video depth matches the sequence's (abs_rel < 0.05)" \
  awk -v v="$(grep -o '"abs_rel":[0-9.e-]*' "$work/video_vs_seq.json" | cut -d: -f2)" 'BEGIN { exit !(v < 0.05) }'

# Bad input to the product commands: exit 1, one line naming the file or option.
expect_error "fused on a video without calib" "needs intrinsics" infer "${fused[@]}" --mode fused \
  --input "$seq/image_2.avi" --out "$work/infer_bad1"
expect_error "fused on a video without poses" "needs camera poses" infer "${fused[@]}" --mode fused \
  --input "$seq/image_2.avi" --calib "$seq/calib.txt" --out "$work/infer_bad2"
head -n 3 "$work/data/poses/09.txt" > "$work/short_poses.txt"
expect_error "poses shorter than the video" "short_poses.txt: 3 poses, but the input has frame 3" infer "${fused[@]}" \
  --mode fused --input "$seq/image_2.avi" --calib "$seq/calib.txt" --poses "$work/short_poses.txt" --out "$work/infer_bad3"
printf 'not a video' > "$work/fake.avi"
expect_error "a text file named .avi" "cannot open the video $work/fake.avi" infer --config "$mono_cfg" \
  --input "$work/fake.avi" --out "$work/infer_bad4"
expect_error "an input that is neither folder nor video" "not a video" infer --config "$mono_cfg" \
  --input "$work/short_poses.txt" --out "$work/infer_bad5"
expect_error "--ply in mono mode" "needs --mode fused" infer --config "$mono_cfg" --input "$seq" --out "$work/infer_bad6" --ply
expect_error "voxel size 0" "voxel size must be positive" infer "${fused[@]}" --mode fused --input "$seq" \
  --out "$work/infer_bad7" --ply --voxel-size 0
expect_error "export with the wrong architecture" "$work/mono/last.pt" export --checkpoint "$work/mono/last.pt" \
  --out "$work/x.pt" --set model.depth.num_layers=34
expect_error "export without a config beside the checkpoint" "config not found" export --checkpoint "$work/mvs/last.pt" \
  --config "$work/none.yaml" --out "$work/x.pt"
# Nothing a user made is overwritten without --overwrite.
expect_error "infer into a folder that holds files" "infer: $work/infer_mono already holds files; .*--overwrite" \
  infer --config "$mono_cfg" --input "$seq/image_2" --out "$work/infer_mono"
expect_error "export over an existing file" "export: $work/depth_net.pt already holds a file; .*--overwrite" \
  export --checkpoint "$work/mono/last.pt" --out "$work/depth_net.pt"
"$bin" export --checkpoint "$work/mono/last.pt" --out "$work/depth_net.pt" --overwrite > /dev/null 2>&1
check "export --overwrite replaces it" test $? -eq 0

exit $fail
