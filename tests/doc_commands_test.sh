#!/usr/bin/env bash
# Every command of the README's and docs/'s sh blocks, as a user runs it: each command of a block
# in order, verbatim, in a scratch folder with the project's configs and a tiny rendered dataset.
# The only changes: `fusiondepth` (on the PATH and as build/fusiondepth) adds --set overrides to
# train_* that shrink the run (data root, image size, steps), and the fixed port 29500 of a hand
# launch becomes a free one. Blocks run elsewhere are named here: docs/kitti.md
# (cli.kitti_dry_run), scripts/demo.sh --quick (cli.demo_quick), scripts/test.sh (CI itself), the
# lever measurements scripts/levers.sh and scripts/stage2_levers.sh (an hour of training each:
# not run), the
# torchrun and mpirun launches (dist.data_parallel, through scripts/ddp_example.sh), and the
# Ubuntu/pip build of docs/library.md, which needs another system (not run).
#   doc_commands_test.sh FUSIONDEPTH_BINARY WORK_DIR SOURCE_DIR
set -u
bin="$(realpath "$1")"
work="$2"
src="$3"
source "$(dirname "$0")/lib.sh" "$work"

user="$work/user"
mkdir -p "$user/build" "$work/path"
cp -r "$src/configs" "$user/"
"$bin" make_synthetic --out "$user/data/tiny" --sequences 00,01,02,05,09 --frames 8 --height 64 --width 192 \
  --seed 3 > "$work/make.log" 2>&1
check "tiny dataset rendered" test $? -eq 0
port=$((20000 + RANDOM % 30000))
cat > "$work/path/fusiondepth" <<WRAPPER
#!/usr/bin/env bash
sub="\$1"; shift
extra=()
case "\$sub" in
  train_*) extra=(--set data.root=$user/data/tiny --set data.height=64 --set data.width=192 --set data.num_workers=0
                  --set train.num_steps=2 --set train.batch_size=1 --set train.val_every=1 --set train.val_batches=1) ;;
esac
if [ "\${MASTER_PORT:-}" = 29500 ]; then export MASTER_PORT=$port; fi
exec "$bin" "\$sub" "\$@" "\${extra[@]}"
WRAPPER
chmod +x "$work/path/fusiondepth"
cp "$work/path/fusiondepth" "$user/build/fusiondepth"

# The commands: one per line, continuation lines joined, comments dropped.
python3 - "$src" > "$work/commands.tsv" <<'PY'
import glob, os, sys
src = sys.argv[1]
for path in ["README.md"] + sorted(os.path.relpath(p, src) for p in glob.glob(os.path.join(src, "docs", "*.md"))):
    block, n = None, 0
    for line in open(os.path.join(src, path)):
        stripped = line.strip()
        if stripped.startswith("```"):
            if block is None and stripped == "```sh":
                block, command = n, ""
            elif block is not None:
                block, n = None, n + 1
            continue
        if block is None:
            continue
        text = stripped.split(" #")[0].rstrip() if not stripped.startswith("#") else ""
        if not text and not command:
            continue
        command += text[:-1].rstrip() + " " if text.endswith("\\") else text
        if not text.endswith("\\"):
            print(f"{path}\t{block}\t{command.strip()}")
            command = ""
PY
check "the docs have commands" test "$(wc -l < "$work/commands.tsv")" -gt 10

ran=0
while IFS=$'\t' read -r file block command; do
  where=""
  case "$file|$command" in
    docs/kitti.md\|*) where="cli.kitti_dry_run" ;;
    *\|scripts/demo.sh\ --quick) where="cli.demo_quick" ;;
    *\|scripts/demo.sh) where="not run: the two-hour main job (its --quick form is cli.demo_quick)" ;;
    *\|scripts/test.sh) where="CI" ;;
    *\|scripts/levers.sh) where="not run: about an hour of training (docs/results.md's lever table)" ;;
    *\|scripts/stage2_levers.sh*) where="not run: stage 2 from the demo's networks (docs/results.md)" ;;
    *torchrun\ *|*mpirun\ *) where="dist.data_parallel (scripts/ddp_example.sh --launch torchrun/mpirun)" ;;
    docs/library.md\|*) where="not run: the Ubuntu/pip build needs another system" ;;
    README.md\|fusiondepth\ *kitti_odometry*) where="cli.kitti_dry_run (the README's KITTI commands are docs/kitti.md's)" ;;
  esac
  if [ -n "$where" ]; then
    echo "elsewhere: $file: $command -> $where"
    continue
  fi
  rm -rf "$user/runs"
  (cd "$user" && PATH="$work/path:$PATH" bash -c "$command") < /dev/null > "$work/cmd_$ran.log" 2>&1
  rc=$?
  # (A launch loop's `wait` hides its ranks' status: a training command must leave its checkpoint.)
  case "$command" in
    *train_*) [ -n "$(find "$user/runs" -name last.pt 2> /dev/null)" ] || rc=99 ;;
  esac
  case "$command" in
    *WORLD_SIZE=2*) grep -q "distributed: rank 1 of 2" "$work/cmd_$ran.log" || rc=98 ;;
  esac
  check "$file: $command" test $rc -eq 0 || tail -5 "$work/cmd_$ran.log"
  ran=$((ran + 1))
done < "$work/commands.tsv"
check "commands run here: the config and launch examples ($ran)" test $ran -ge 5
exit $fail
