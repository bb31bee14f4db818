#!/usr/bin/env bash
# The main job at tiny scale: scripts/demo.sh --quick, as a user runs it, then what it promises:
# report.json written by the program with every row, the learning curves, previews and plots.
#   demo_test.sh FUSIONDEPTH_BINARY WORK_DIR SOURCE_DIR
set -u
bin="$1"
work="$2"
src="$3"
source "$(dirname "$0")/lib.sh" "$work"

"$src/scripts/demo.sh" --quick --bin "$bin" --root "$work" > "$work/demo.log" 2>&1
rc=$?
check "demo.sh --quick exits 0" test $rc -eq 0
[ $rc -eq 0 ] || tail -20 "$work/demo.log"
out="$work/runs/demo_quick"
check "report.json: every row, labelled, with finite metrics, and the scene" python3 -c "
import json, math, sys
j = json.load(open(sys.argv[1]))
rows = ['mono', 'mvs', 'fused', 'mono_after_fusion', 'fused_pd', 'fused_pd_stage1', 'mvs_pd', 'constant_baseline',
        'dense_gt_vs_velodyne']
ok = all(isinstance(j[r]['label'], str) and math.isfinite(j[r]['abs_rel']) and j[r]['frames'] > 0 for r in rows)
ok = ok and j['low_texture_grain'] == 0.4 and 'ause_after' in j['fused'] and 'groups' in j['mono']
sys.exit(not ok)" "$out/report.json"
check "the table printed from report.json: a row per evaluation" \
  test "$(grep -cE '^(mono \(pretrained\)|MVS only|fused|mono after online fusion|constant|dense GT).* +[0-9]+\.[0-9]{3} ' \
  "$work/demo.log")" -ge 9
for stage in mono mvs mvs_pd fusion fusion_pd; do
  check "learning curve of $stage" test -s "$out/$stage/learning_curve.png"
done
check "previews of the fused evaluation" test -n "$(ls "$out"/fusion/eval_fused/previews/*.png 2> /dev/null)"
check "sparsification plots and their numbers" test -s "$out/fusion/eval_fused/sparsification_abs_rel.png" -a \
  -s "$out/fusion/eval_fused/sparsification_abs_rel.csv"
check "streaming inference: previews and the 3D map" test -s "$out/infer_09/fused_points.ply" -a \
  -n "$(ls "$out"/infer_09/*_preview.png 2> /dev/null)"
exit $fail
