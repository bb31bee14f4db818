#!/usr/bin/env bash
# Faults during training, end to end through the command line:
#  - SIGKILL at several points of a train_mono run, one of them in the middle of a checkpoint write
#    (FUSIONDEPTH_FAULT_KILL_IN_CHECKPOINT): every restart resumes from the last complete checkpoint
#    and the finished run has exactly the losses and weights of an uninterrupted run with the same
#    seed (which is also the determinism check: two processes, same seed, same curve).
#  - SIGTERM: the step finishes, a checkpoint is written even with checkpoint_every=0, exit 143,
#    and the resumed run matches too.
#  - A file-size limit (ulimit -f, SIGXFSZ ignored) and, where this user may mount one, a tiny
#    tmpfs: the failed write is an error naming the path, never a truncated file taken for success.
#   fault_test.sh FUSIONDEPTH_BINARY WORK_DIR SOURCE_DIR
set -u
bin="$1"
work="$2"
src="$3"
source "$(dirname "$0")/lib.sh" "$work"

"$bin" make_synthetic --out "$work/data" --sequences 00,09 --frames 10 --height 64 --width 192 \
  --seed 4 > "$work/make.log" 2>&1
check "make_synthetic exits 0" test $? -eq 0

# train OUT_DIR [extra --set ...]. A plain command (no function or subshell around the binary), so
# that "train ... &" makes $! the training process itself, which the kills below must hit.
train_cmd=("$bin" train_mono --config "$src/configs/synthetic/mono.yaml" --set "data.root=$work/data"
  --set data.height=64 --set data.width=192 --set data.train_sequences=00 --set data.test_sequences=09
  --set data.num_workers=1 --set train.num_steps=10 --set train.batch_size=2
  --set train.checkpoint_every=2 --set train.val_every=0 --set train.threads=2 --set train.device=cpu
  --set train.seed=7)
# log.csv without the wall-clock column (images_per_s, third from last).
curve() { awk -F, -v OFS=, '{ $(NF-2) = ""; print }' "$1"; }
abs_rel() { sed -E 's/.*"abs_rel":([^,]*),.*/\1/' "$1"; }
evaluate() {  # evaluate CHECKPOINT JSON
  "$bin" evaluate --config "$src/configs/synthetic/mono.yaml" --mode mono --checkpoint "$1" \
    --set "data.root=$work/data" --set data.height=64 --set data.width=192 --set data.test_sequences=09 \
    --set train.threads=2 --set train.device=cpu --out-dir "$work/eval_$(basename "$(dirname "$1")")" \
    --json "$2" > /dev/null 2>&1
}

# The uninterrupted reference.
"${train_cmd[@]}" --set "train.out_dir=$work/ref" > "$work/ref.log" 2>&1
check "reference run exits 0" test $? -eq 0

# 1. Killed in the middle of its second checkpoint write (step 4).
FUSIONDEPTH_FAULT_KILL_IN_CHECKPOINT=2 "${train_cmd[@]}" --set "train.out_dir=$work/killed" > "$work/killed_0.log" 2>&1
rc=$?
check "killed during a checkpoint write: exit 137 (SIGKILL)" test $rc -eq 137
check "the torn write is only a temporary file" test -f "$work/killed/ckpt_4.pt.tmp.fault" -a ! -f "$work/killed/ckpt_4.pt"
check "last.pt is the previous complete checkpoint (step 2)" test "$work/killed/last.pt" -ef "$work/killed/ckpt_2.pt"

# 2. SIGKILL at growing delays after start, then a run left to finish. Each restart must resume
#    (exit 137 from the kill, or 0) and never fail on a torn file.
restarts=0
for delay in 2 3 4 5 6 8; do
  "${train_cmd[@]}" --set "train.out_dir=$work/killed" --set train.resume=true >> "$work/killed.log" 2>&1 &
  pid=$!
  sleep "$delay"
  kill -KILL "$pid" 2> /dev/null
  wait "$pid" 2> /dev/null
  rc=$?
  restarts=$((restarts + 1))
  if [ $rc -ne 137 ] && [ $rc -ne 0 ]; then
    echo "restart $restarts exited $rc:"; tail -3 "$work/killed.log"; fail=1
  fi
  [ $rc -eq 0 ] && break
done
"${train_cmd[@]}" --set "train.out_dir=$work/killed" --set train.resume=true >> "$work/killed.log" 2>&1
check "the last resume finishes (after $restarts SIGKILL restarts)" test $? -eq 0
echo "resumed at: $(grep -a -o "at step [0-9]*" "$work/killed.log" | tr "\n" " ")"
check "killed-and-resumed run has the uninterrupted run's loss curve" \
  cmp -s <(curve "$work/ref/log.csv") <(curve "$work/killed/log.csv")
check "no temporary files left behind" test -z "$(find "$work/killed" -name '*.tmp*')"

# 3. SIGTERM after the first logged step, with no periodic checkpoints.
"${train_cmd[@]}" --set "train.out_dir=$work/term" --set train.checkpoint_every=0 > "$work/term.log" 2>&1 &
pid=$!
for _ in $(seq 1 600); do
  [ -f "$work/term/log.csv" ] && [ "$(wc -l < "$work/term/log.csv")" -ge 3 ] && break
  sleep 0.1
done
kill -TERM "$pid"
wait "$pid"
rc=$?
check "SIGTERM: exit 143" test $rc -eq 143
check "SIGTERM: says where it stopped and how to resume" grep -q "SIGTERM received: stopped after step [0-9]* of 10 with checkpoint .*train.resume=true" "$work/term.log"
check "SIGTERM: stopped before the end" test -z "$(grep -F ' 10 steps' "$work/term.log")"
check "SIGTERM: a checkpoint was written" test -f "$work/term/last.pt"
"${train_cmd[@]}" --set "train.out_dir=$work/term" --set train.checkpoint_every=0 --set train.resume=true \
  >> "$work/term.log" 2>&1
check "SIGTERM: the resumed run finishes" test $? -eq 0
check "SIGTERM: stopped-and-resumed run has the reference loss curve" \
  cmp -s <(curve "$work/ref/log.csv") <(curve "$work/term/log.csv")

# 4. Two runs on one out_dir: the second is refused while the first holds out_dir/.lock (a lock
#    the kernel drops when its holder dies, even by SIGKILL).
"${train_cmd[@]}" --set "train.out_dir=$work/lock" --set train.num_steps=200 > "$work/lock.log" 2>&1 &
pid=$!
for _ in $(seq 1 600); do
  [ -f "$work/lock/log.csv" ] && [ "$(wc -l < "$work/lock/log.csv")" -ge 2 ] && break
  sleep 0.1
done
"${train_cmd[@]}" --set "train.out_dir=$work/lock" --set train.resume=true > "$work/second.log" 2>&1
rc=$?
check "a second run on a busy out_dir: exit 1" test $rc -eq 1
check "a second run on a busy out_dir: says so" grep -q "another fusiondepth run is using $work/lock" "$work/second.log"
kill -KILL "$pid"
wait "$pid" 2> /dev/null
"${train_cmd[@]}" --set "train.out_dir=$work/lock" --set train.resume=true --set train.num_steps=1 > "$work/third.log" 2>&1
check "after its holder was killed, the lock is free again" test $? -eq 0

# The same weights: evaluations of the three final checkpoints agree to the last digit.
evaluate "$work/ref/last.pt" "$work/ref.json"
check "reference evaluates" test $? -eq 0
evaluate "$work/killed/last.pt" "$work/killed.json"
evaluate "$work/term/last.pt" "$work/term.json"
check "killed run evaluates like the reference ($(abs_rel "$work/ref.json"))" \
  test "$(abs_rel "$work/ref.json")" = "$(abs_rel "$work/killed.json")"
check "terminated run evaluates like the reference" test "$(abs_rel "$work/ref.json")" = "$(abs_rel "$work/term.json")"

# 5. A file-size limit: the first checkpoint (~170 MB) cannot be written.
( trap '' XFSZ; ulimit -f 20000; exec "${train_cmd[@]}" --set "train.out_dir=$work/full" ) > "$work/full.log" 2>&1
rc=$?
check "checkpoint on a full disk: exit 1" test $rc -eq 1
check "checkpoint on a full disk: names the file" grep -q "cannot write $work/full/ckpt_2.pt: File too large" "$work/full.log"
check "checkpoint on a full disk: no checkpoint or temporary file left" \
  test ! -e "$work/full/ckpt_2.pt" -a ! -e "$work/full/last.pt" -a -z "$(find "$work/full" -name '*.tmp*')"
( trap '' XFSZ; ulimit -f 8; exec "$bin" make_synthetic --out "$work/small" --sequences 00 --frames 3 \
    --height 64 --width 192 ) > "$work/small.log" 2> "$work/small.err"
rc=$?
check "make_synthetic on a full disk: exit 1" test $rc -eq 1
check "make_synthetic on a full disk: one error line naming the file" \
  test "$(grep -c -i error "$work/small.err")" -eq 1 -a -n "$(grep "^fusiondepth: error: cannot write $work/small/.*: File too large" "$work/small.err")"

# A real full file system, where this user may mount a 1 MiB tmpfs (root outside a container).
mkdir -p "$work/tmpfs"
if mount -t tmpfs -o size=1m tmpfs "$work/tmpfs" 2> /dev/null; then
  "$bin" make_synthetic --out "$work/tmpfs/data" --sequences 00 --frames 20 --height 64 --width 192 \
    > /dev/null 2> "$work/tmpfs.err"
  rc=$?
  check "full tmpfs: exit 1" test $rc -eq 1
  check "full tmpfs: names the file" grep -q "cannot write $work/tmpfs/data/.*: No space left on device" "$work/tmpfs.err"
  umount "$work/tmpfs"
else
  echo "skipped: cannot mount a tmpfs here (the ulimit cases above cover the same write path)"
fi

exit $fail
