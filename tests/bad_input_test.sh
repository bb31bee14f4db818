#!/usr/bin/env bash
# Malformed input through the command line: every case must exit 1 with one error line on stderr
# (progress lines aside) that names the file (and line) or config key and what was expected.
#   bad_input_test.sh FUSIONDEPTH_BINARY WORK_DIR SOURCE_DIR
set -u
bin="$1"
work="$2"
src="$3"
source "$(dirname "$0")/lib.sh" "$work"

"$bin" make_synthetic --out "$work/good" --sequences 00,09 --frames 6 --height 64 --width 192 --seed 5 \
  > /dev/null 2>&1
check "make_synthetic exits 0" test $? -eq 0
"$bin" make_synthetic --out "$work/small" --sequences 00 --frames 3 --height 32 --width 96 --no-velodyne \
  > /dev/null 2>&1
mono=("--config" "$src/configs/synthetic/mono.yaml" --set data.height=64 --set data.width=192
      --set data.train_sequences=00 --set data.test_sequences=09 --set data.num_workers=0
      --set train.num_steps=1 --set train.batch_size=2 --set train.val_every=0 --set train.threads=2
      --set train.device=cpu)
fresh() {  # fresh NAME: a copy of the good dataset to break
  rm -rf "$work/$1"
  cp -r "$work/good" "$work/$1"
  echo "$work/$1"
}
train_on() {  # train_on ROOT NAME PATTERN [extra args]: train_mono must refuse the dataset
  local root="$1" name="$2" pattern="$3"; shift 3
  expect_error "$name" "$pattern" train_mono "${mono[@]}" --set "data.root=$root" --set "train.out_dir=$work/run_$name" "$@"
}

# Images of a training sequence (validated up front from their headers).
d=$(fresh missing_png); rm "$d/sequences/00/image_2/000003.png"
train_on "$d" "missing PNG" "$d/sequences/00/image_2: 5 images but .*times.txt lists 6 frames"
d=$(fresh empty_png); : > "$d/sequences/00/image_2/000003.png"
train_on "$d" "empty PNG" "image $d/sequences/00/image_2/000003.png is empty"
d=$(fresh truncated_png); f="$d/sequences/00/image_2/000003.png"; head -c 300 "$f" > "$f.cut"; mv "$f.cut" "$f"
train_on "$d" "truncated PNG" "image $f is truncated"
d=$(fresh text_png); echo "not an image" > "$d/sequences/00/image_2/000003.png"
train_on "$d" "non-image PNG" "image $d/sequences/00/image_2/000003.png is not a PNG file"
d=$(fresh jpeg_as_png); printf '\xff\xd8\xff\xe0\x00\x10JFIF\x00' > "$d/sequences/00/image_2/000001.png"
train_on "$d" "JPEG named .png" "000001.png is not a PNG file"
d=$(fresh wrong_size); cp "$work/small/sequences/00/image_2/000000.png" "$d/sequences/00/image_2/000004.png"
train_on "$d" "image of another size inside the sequence" "000004.png is 96x32 but 000000.png of the sequence is 192x64"
d=$(fresh depth_as_image); cp "$d/sequences/00/depth_2/000002.png" "$d/sequences/00/image_2/000002.png"
train_on "$d" "16-bit PNG as a colour image" "000002.png must be an 8-bit grey, RGB or RGBA PNG, found 16-bit"

# data.skip_bad_frames: the same kind of damage drops the frame (and its samples) with a count.
d=$(fresh skip_bad); f="$d/sequences/00/image_2/000000.png"; head -c 300 "$f" > "$f.cut"; mv "$f.cut" "$f"
"$bin" train_mono "${mono[@]}" --set "data.root=$d" --set "train.out_dir=$work/run_skip" --set data.skip_bad_frames=true \
  > /dev/null 2> "$work/skip.err"
check "skip_bad_frames: trains on the rest" test $? -eq 0
check "skip_bad_frames: says what it dropped" grep -q "data: sequence 00: skipped 1 bad frame(s) of 6 (data.skip_bad_frames); first: image $f is truncated" "$work/skip.err"

# Calibration.
d=$(fresh calib_missing_row); sed -i '/^P2:/d' "$d/sequences/00/calib.txt"
train_on "$d" "calib.txt without P2" "$d/sequences/00/calib.txt: missing row 'P2:'"
d=$(fresh calib_short_row); sed -i -E 's/^(P2:( [^ ]+){8}).*/\1/' "$d/sequences/00/calib.txt"
train_on "$d" "calib.txt with a short row" "$d/sequences/00/calib.txt:3: row P2"
d=$(fresh calib_text); sed -i -E 's/^(P2: [^ ]+ )[^ ]+/\1focal/' "$d/sequences/00/calib.txt"
train_on "$d" "calib.txt with a word for a number" "calib.txt:3: expected a number, got 'focal'"
d=$(fresh calib_empty); : > "$d/sequences/00/calib.txt"
train_on "$d" "empty calib.txt" "$d/sequences/00/calib.txt: missing row 'P0:'"

# Poses and timestamps.
d=$(fresh poses_short); sed -i '$d' "$d/poses/00.txt"
train_on "$d" "poses file with too few lines" "$d/poses/00.txt: 5 poses but .*times.txt lists 6 frames"
d=$(fresh poses_nan); sed -i -E '2s/^[^ ]+/one/' "$d/poses/00.txt"
train_on "$d" "poses file with a non-number" "$d/poses/00.txt:2: expected a number, got 'one'"
d=$(fresh poses_11); sed -i -E '3s/ [^ ]+$//' "$d/poses/00.txt"
train_on "$d" "pose line with 11 numbers" "$d/poses/00.txt:3: a pose line must have 12 numbers"
d=$(fresh poses_missing); rm "$d/poses/00.txt"
train_on "$d" "ground-truth poses missing" "poses file not found: $d/poses/00.txt"
d=$(fresh times_bad); sed -i '2s/.*/0.1 0.2/' "$d/sequences/00/times.txt"
train_on "$d" "times.txt with two numbers on a line" "$d/sequences/00/times.txt:2: expected one timestamp"

# Velodyne scans and depth maps.
d=$(fresh velodyne_cut); f="$d/sequences/09/velodyne/000002.bin"; head -c 1001 "$f" > "$f.cut"; mv "$f.cut" "$f"
expect_error "truncated velodyne scan" "truncated velodyne scan $f" velodyne_to_depth --data "$d" --sequences 09 \
  --out-dir depth_velo
gt="$work/good/sequences/09/depth_2"
d=$(fresh depth_8bit); cp "$d/sequences/09/image_2/000001.png" "$d/sequences/09/depth_2/000001.png"
expect_error "8-bit depth PNG" "expected a 16-bit single-channel depth PNG (depth\*256): $d/sequences/09/depth_2/000001.png" \
  evaluate --pred-dir "$gt" --gt-dir "$d/sequences/09/depth_2"
d=$(fresh depth_truncated); f="$d/sequences/09/depth_2/000001.png"; head -c 500 "$f" > "$f.cut"; mv "$f.cut" "$f"
expect_error "truncated depth PNG" "$f" evaluate --pred-dir "$gt" --gt-dir "$d/sequences/09/depth_2"
mkdir -p "$work/npy_bad"
for f in "$gt"/*.png; do printf 'NUMPY not really' > "$work/npy_bad/$(basename "$f" .png).npy"; done
expect_error "NPY prediction with a wrong header" "$work/npy_bad/000000.npy" evaluate --pred-dir "$work/npy_bad" --gt-dir "$gt"
mkdir -p "$work/npy_short"
for f in "$gt"/*.png; do printf "\x93NUMPY\x01\x00v\x00{'descr': '<f4', 'fortran_order': False, 'shape': (64, 192), }          \n" \
  > "$work/npy_short/$(basename "$f" .png).npy"; done
expect_error "NPY prediction with its data cut off" "$work/npy_short/000000.npy" evaluate --pred-dir "$work/npy_short" --gt-dir "$gt"

# DTU layout: a PFM depth map with a bad header.
"$bin" make_synthetic --out "$work/dtu" --preset indoor --format dtu --sequences 01 --frames 6 --height 64 --width 96 \
  > /dev/null 2>&1
check "make_synthetic DTU exits 0" test $? -eq 0
pfm=$(find "$work/dtu" -name '*.pfm' | sort | head -1)
printf 'PX\n96 64\n-1\n' > "$pfm"
mvs=("--config" "$src/configs/synthetic/mvs_indoor_supervised.yaml" --set "data.root=$work/dtu" --set data.height=64
     --set data.width=96 --set data.num_workers=0 --set train.num_steps=1 --set train.val_every=0 --set train.device=cpu
     --set "train.out_dir=$work/run_pfm")
expect_error "PFM with a bad header" "$pfm" train_mvs "${mvs[@]}"

# Configuration files and --set.
root=(--set "data.root=$work/good")
expect_error "unknown key in --set" "train.bogus" train_mono "${mono[@]}" "${root[@]}" --set train.bogus=1
printf 'data:\n  root: x\ntrian:\n  lr: 1\n' > "$work/typo.yaml"
expect_error "unknown section in a YAML file" "trian" train_mono --config "$work/typo.yaml"
printf 'train:\n  lr: [1, 2\n' > "$work/syntax.yaml"
expect_error "YAML syntax error" "$work/syntax.yaml" train_mono --config "$work/syntax.yaml"
expect_error "wrong type" "train.batch_size" train_mono "${mono[@]}" "${root[@]}" --set train.batch_size=four
expect_error "wrong type (list for a number)" "train.lr" train_mono "${mono[@]}" "${root[@]}" --set "train.lr=[1, 2]"
expect_error "out of range: batch size 0" "train.batch_size" train_mono "${mono[@]}" "${root[@]}" --set train.batch_size=0
expect_error "out of range: height not a multiple of 32" "data.height" train_mono "${mono[@]}" "${root[@]}" --set data.height=100
expect_error "out of range: negative learning rate" "train.lr" train_mono "${mono[@]}" "${root[@]}" --set train.lr=-1
expect_error "unknown autocast type" "train.autocast must be none or bf16" train_mono "${mono[@]}" "${root[@]}" \
  --set train.autocast=fp16
expect_error "unknown choice" "model.pose.source" train_mono "${mono[@]}" "${root[@]}" --set model.pose.source=imu
expect_error "missing config file" "$work/nope.yaml" train_mono --config "$work/nope.yaml"
# Launch variables: a bad distributed backend, and NCCL on a CPU run (or in a build without it),
# are refused before any rendezvous (MASTER_PORT 1 would never answer).
FUSIONDEPTH_DIST_BACKEND=mpi expect_error "unknown distributed backend" \
  "environment variable FUSIONDEPTH_DIST_BACKEND='mpi' is not one of auto, gloo, nccl" \
  train_mono "${mono[@]}" "${root[@]}" --set "train.out_dir=$work/run_backend"
RANK=0 WORLD_SIZE=2 MASTER_PORT=1 FUSIONDEPTH_DIST_TIMEOUT=5 FUSIONDEPTH_DIST_BACKEND=nccl \
  expect_error "NCCL asked for where it cannot run" "FUSIONDEPTH_DIST_BACKEND=nccl" \
  train_mono "${mono[@]}" "${root[@]}" --set "train.out_dir=$work/run_nccl"
fusion=("--config" "$src/configs/synthetic/fusion.yaml" "${root[@]}" --set data.height=64 --set data.width=192
        --set data.train_sequences=00 --set data.num_workers=0 --set train.device=cpu --set "train.out_dir=$work/run_fusion")
expect_error "view set not among data.frame_ids" "data.frame_ids must contain frame offset -10 of fusion.view_sets" \
  train_fusion "${fusion[@]}" --set "fusion.view_sets=[[-10, 10]]" --set "fusion.depth_checkpoint=$work/none.pt" \
  --set "fusion.mvs_checkpoint=$work/none.pt"
expect_error "view set reaching outside every frame of the sequence" \
  "no frame of sequence 00 (6 frames) .* has all neighbours t-10..t+10 of data.frame_ids (fusion.view_sets" \
  train_fusion "${fusion[@]}" --set "fusion.view_sets=[[-10, 10]]" --set "data.frame_ids=[0, -1, 1, -10, 10]" \
  --set "fusion.depth_checkpoint=$work/none.pt" --set "fusion.mvs_checkpoint=$work/none.pt"

# Checkpoints: another architecture, another stage, not a checkpoint, truncated.
"$bin" train_mono "${mono[@]}" "${root[@]}" --set "train.out_dir=$work/ckpt" > /dev/null 2>&1
check "one-step train_mono for the checkpoint cases" test -f "$work/ckpt/last.pt"
ev=(--config "$src/configs/synthetic/mono.yaml" "${root[@]}" --set data.height=64 --set data.width=192
    --set data.test_sequences=09 --set train.device=cpu --out-dir "$work/ev")
expect_error "checkpoint of another architecture (ResNet-50 asked, ResNet-18 saved)" \
  "checkpoint $work/ckpt/last.pt does not match the 'depth' network" evaluate "${ev[@]}" --mode mono \
  --checkpoint "$work/ckpt/last.pt" --set model.depth.num_layers=50
expect_error "checkpoint of another stage (DepthNet given to the MVSNet)" "checkpoint $work/ckpt/last.pt has no 'mvs' network" \
  evaluate --config "$src/configs/synthetic/mvs.yaml" "${root[@]}" --set data.height=64 --set data.width=192 \
  --set data.test_sequences=09 --set train.device=cpu --out-dir "$work/ev" --mode mvs --checkpoint "$work/ckpt/last.pt"
echo "not a checkpoint" > "$work/garbage.pt"
expect_error "not a checkpoint" "cannot read checkpoint $work/garbage.pt" evaluate "${ev[@]}" --mode mono --checkpoint "$work/garbage.pt"
head -c 1000000 "$work/ckpt/last.pt" > "$work/truncated.pt"
expect_error "truncated checkpoint" "cannot read checkpoint $work/truncated.pt" evaluate "${ev[@]}" --mode mono \
  --checkpoint "$work/truncated.pt"
expect_error "missing checkpoint" "checkpoint not found: $work/none.pt" evaluate "${ev[@]}" --mode mono --checkpoint "$work/none.pt"
# evaluate's flags are applied or refused, never ignored.
expect_error "evaluate --config with --gt-dir" "--gt-dir is for --pred-dir" evaluate "${ev[@]}" --mode mono \
  --checkpoint "$work/ckpt/last.pt" --gt-dir "$work"
expect_error "evaluate --config with --csv" "--csv is for --pred-dir" evaluate "${ev[@]}" --mode mono \
  --checkpoint "$work/ckpt/last.pt" --csv "$work/frames.csv"
expect_error "evaluate --pred-dir with --checkpoint" "--checkpoint and --out-dir need --config" evaluate \
  --pred-dir "$work/good/sequences/09/depth_2" --gt-dir "$work/good/sequences/09/depth_2" --checkpoint "$work/ckpt/last.pt"
ev_flags=(--config "$src/configs/synthetic/mono.yaml" "${root[@]}" --set data.height=64 --set data.width=192
          --set data.test_sequences=09 --set train.device=cpu --mode mono --checkpoint "$work/ckpt/last.pt")
"$bin" evaluate "${ev_flags[@]}" --out-dir "$work/ev_default" --json "$work/ev_default.json" > /dev/null 2>&1
"$bin" evaluate "${ev_flags[@]}" --out-dir "$work/ev_flags" --json "$work/ev_flags.json" --max-depth 8 --median-scaling \
  > /dev/null 2>&1
check "evaluate --config applies --median-scaling" grep -q '"median_scaling":true' "$work/ev_flags.json"
check "evaluate --config applies --max-depth" test "$(sed -E 's/.*"rmse":([^,]*),.*/\1/' "$work/ev_default.json")" != \
  "$(sed -E 's/.*"rmse":([^,]*),.*/\1/' "$work/ev_flags.json")"
expect_error "resume from a checkpoint of another architecture" "does not match the 'depth' network" train_mono "${mono[@]}" \
  "${root[@]}" --set "train.out_dir=$work/ckpt" --set train.resume=true --set train.num_steps=2 --set model.depth.num_layers=34

echo "$cases bad inputs tried"
exit $fail
