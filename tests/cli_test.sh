#!/usr/bin/env bash
# End-to-end test of the command line: make_synthetic -> evaluate against itself (zeros and ones),
# velodyne_to_depth, and bad input -> one line naming the problem, exit code 1.
#   cli_test.sh FUSIONDEPTH_BINARY WORK_DIR
set -u
bin="$1"
work="$2"
source "$(dirname "$0")/lib.sh" "$work"

"$bin" make_synthetic --out "$work/data" --sequences 00,09 --frames 6 --height 64 --width 192 \
  --seed 3 > "$work/make.log" 2>&1
check "make_synthetic exits 0" test $? -eq 0
check "KITTI layout written" test -f "$work/data/sequences/09/calib.txt" -a -f "$work/data/poses/00.txt" \
  -a -f "$work/data/sequences/00/image_2/000005.png" -a -f "$work/data/sequences/00/depth_2/000005.png" \
  -a -f "$work/data/sequences/00/velodyne/000005.bin" -a -f "$work/data/sequences/00/times.txt"

gt="$work/data/sequences/09/depth_2"
"$bin" evaluate --pred-dir "$gt" --gt-dir "$gt" --json "$work/self.json" > "$work/eval.log" 2>&1
check "evaluate GT against itself exits 0" test $? -eq 0
cat "$work/eval.log"
check "self-evaluation: abs_rel 0 and a1 1" python3 -c "import json,sys; j=json.load(open(sys.argv[1]))
sys.exit(not (j['abs_rel'] == 0 and j['a1'] == j['a2'] == j['a3'] == 1 and j['frames'] == 6))" "$work/self.json"
check "table printed" grep -q "abs_rel" "$work/eval.log"

"$bin" velodyne_to_depth --data "$work/data" --sequences 09 --out-dir depth_velo > "$work/velo.log" 2>&1
check "velodyne_to_depth exits 0" test $? -eq 0
"$bin" evaluate --pred-dir "$gt" --gt-dir "$work/data/sequences/09/depth_velo" --json "$work/velo.json" > /dev/null 2>&1
check "evaluate against the velodyne GT exits 0" test $? -eq 0
check "velodyne comparison JSON has abs_rel" grep -q '"abs_rel":[0-9]' "$work/velo.json"
check "dense GT agrees with the projected scan (abs_rel < 0.05)" \
  awk -v v="$(sed -E 's/.*"abs_rel":([^,]*),.*/\1/' "$work/velo.json")" 'BEGIN { exit !(v + 0 < 0.05) }'

# report: the evaluations' JSON under their names, their rows printed, nothing overwritten.
"$bin" report --out "$work/report.json" self="$work/self.json" velo="$work/velo.json" --meta grain=0.4 --meta note=abc \
  > "$work/report.txt" 2>&1
check "report exits 0" test $? -eq 0
check "report.json holds both entries and the meta values" python3 -c "import json,sys; j=json.load(open(sys.argv[1]))
sys.exit(not (j['self']['abs_rel'] == 0 and j['velo']['label'] == 'predictions' and j['grain'] == 0.4 and j['note'] == 'abc'))" \
  "$work/report.json"
check "report prints a row per entry" test "$(grep -c '^predictions \[metric\] ' "$work/report.txt")" -eq 2
expect_error "report over an existing file" "report.json already holds a file.*--overwrite" report --out "$work/report.json" \
  self="$work/self.json"
expect_error "report of a file that is not JSON" "$work/make.log: not valid JSON" report --out "$work/r2.json" x="$work/make.log"
expect_error "report entry without a name" "NAME=VALUE" report --out "$work/r2.json" "$work/self.json"
# config: every key with its default and doc, parsing back; a config resolved with --set.
"$bin" config --defaults > "$work/defaults.yaml" 2>&1
check "config --defaults exits 0" test $? -eq 0
check "config --defaults documents the keys" grep -q '^  root: ".*"  # dataset folder' "$work/defaults.yaml"
"$bin" config --config "$work/defaults.yaml" --set train.batch_size=3 > "$work/resolved.yaml" 2>&1
check "the defaults parse back as a config" grep -q '^  batch_size: 3$' "$work/resolved.yaml"
# docs/config.md's examples, as written there.
"$bin" config --config "$(dirname "$0")/../configs/kitti_odometry/mono.yaml" --set train.batch_size=4 > "$work/kitti.yaml" 2>&1
check "config --config resolves a shipped config with --set" grep -q '^  batch_size: 4$' "$work/kitti.yaml"
"$bin" config --defaults --markdown > "$work/config.md" 2>&1
check "config --defaults --markdown: a table row per key" test "$(grep -c '^| `' "$work/config.md")" -gt 80
expect_error "config without a source" "config needs --defaults or --config" config
expect_error "config --set without --config" "config --set needs --config" config --defaults --set train.lr=1

# Bad input: exit code 1 and one line naming the problem.
expect_error "missing pred dir" "$work/nope" evaluate --pred-dir "$work/nope" --gt-dir "$gt"
expect_error "bad preset" "preset" make_synthetic --out "$work/x" --preset moon
# Command-line parse errors: one line, exit 1, like every other bad input.
expect_error "unknown option" "not expected.*--nope.*fusiondepth make_synthetic --help" make_synthetic --out "$work/x" --nope
expect_error "missing required option" "--config is required" train_mono
expect_error "non-integer option value" "--frames" make_synthetic --out "$work/x" --frames abc
expect_error "unknown subcommand" "moonwalk" moonwalk
expect_error "evaluate --set without --config" "evaluate --set needs --config" evaluate --pred-dir "$gt" --gt-dir "$gt" \
  --set train.threads=1
expect_error "bad sequence id" "sequence" make_synthetic --out "$work/x" --sequences 7
expect_error "low-texture grain out of range" "low_texture_grain = 1.5: must be in \[0, 1\]" make_synthetic --out "$work/x" \
  --low-texture-grain 1.5
mkdir -p "$work/bad"
printf 'garbage' > "$work/bad/000000.png"
expect_error "corrupt GT png" "$work/bad/000000.png" evaluate --pred-dir "$gt" --gt-dir "$work/bad"
# The fusion stage's inputs.
fusion_cfg="$(dirname "$0")/../configs/synthetic/fusion.yaml"
expect_error "fused evaluation, missing DepthNet checkpoint" "$work/nope_depth.pt" evaluate --config "$fusion_cfg" \
  --mode fused --checkpoint "$work/nope_depth.pt" --set "data.root=$work/data" --set data.test_sequences=09
expect_error "train_fusion without stage-1 checkpoint" "fusion.depth_checkpoint" train_fusion --config "$fusion_cfg" \
  --set "data.root=$work/data" --set fusion.depth_checkpoint=
expect_error "bad view set" "fusion.view_sets\[0\]" train_fusion --config "$fusion_cfg" --set "fusion.view_sets=[[0, 1]]"
expect_error "infer fused on a folder without calib" "needs intrinsics" infer --config "$fusion_cfg" --mode fused \
  --input "$work/bad" --out "$work/inf"
"$bin" evaluate > /dev/null 2>&1
check "evaluate without arguments fails" test $? -ne 0
"$bin" --help > /dev/null 2>&1
check "--help exits 0" test $? -eq 0

exit $fail
