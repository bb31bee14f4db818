#!/usr/bin/env bash
# Data-parallel training on c10d/Gloo over loopback, two processes on this machine:
#  - the collectives: gradient mean in several buckets, broadcast, sum;
#  - identical data: two ranks end with exactly the parameters of one process (and of each other);
#  - two halves of each batch (BatchNorm in eval mode): within 1e-5 of one process on whole batches;
#  - rank 0 killed in the middle of a checkpoint write: rank 1 exits with an error instead of
#    hanging, and both resume to exactly the uninterrupted run's parameters;
#  - a rank that fails: the other exits with a distributed error within seconds;
#  - the program itself: scripts/ddp_example.sh --quick (two-rank train_mono, rank 0 writes),
#    launched by hand, by torchrun and by mpirun (scripts/setup.sh installs both).
#   dist_test.sh DIST_WORKER FUSIONDEPTH WORK_DIR SOURCE_DIR
set -u
worker="$1"
bin="$2"
work="$3"
src="$4"
source "$(dirname "$0")/lib.sh" "$work"
port=$((20000 + RANDOM % 30000))
# two NAME ARGS...: ranks 0 and 1 of "worker train ARGS" with the launch variables; sets rc0, rc1.
two() {
  local name="$1"; shift
  port=$((port + 1))
  local cmd=(train "$@")
  [ "$name" = collectives ] && cmd=(collectives)
  RANK=0 WORLD_SIZE=2 LOCAL_RANK=0 MASTER_ADDR=127.0.0.1 MASTER_PORT=$port FUSIONDEPTH_DIST_TIMEOUT=60 \
    "$worker" "${cmd[@]}" > "$work/$name.0.log" 2>&1 &
  local p0=$!
  RANK=1 WORLD_SIZE=2 LOCAL_RANK=1 MASTER_ADDR=127.0.0.1 MASTER_PORT=$port FUSIONDEPTH_DIST_TIMEOUT=60 \
    "$worker" "${cmd[@]}" > "$work/$name.1.log" 2>&1 &
  local p1=$!
  wait $p0; rc0=$?
  wait $p1; rc1=$?
}
same() { "$worker" compare "$1" "$2" "$3"; }

two collectives
check "collectives: mean of gradients in 64-byte buckets, broadcast, sum (both ranks)" test $rc0 -eq 0 -a $rc1 -eq 0
cat "$work/collectives.0.log" "$work/collectives.1.log"

"$worker" train identical "$work/single_id" "$work/single_id.pt" 2 12 > "$work/single_id.log" 2>&1
check "one process, identical data" test $? -eq 0
two id identical "$work/id" "$work/id_{rank}.pt" 2 12
check "two processes, identical data: both exit 0" test $rc0 -eq 0 -a $rc1 -eq 0
check "two processes on identical data = one process, exactly" same "$work/id_0.pt" "$work/single_id.pt" 0
check "the ranks agree exactly" same "$work/id_1.pt" "$work/id_0.pt" 0

"$worker" train halves "$work/single_h" "$work/single_h.pt" 4 12 > "$work/single_h.log" 2>&1
check "one process, batch 4" test $? -eq 0
two h halves "$work/h" "$work/h_{rank}.pt" 2 12
check "two processes, batch 2 each: both exit 0" test $rc0 -eq 0 -a $rc1 -eq 0
check "two halves of each batch = one process on the whole batch (1e-5)" same "$work/h_0.pt" "$work/single_h.pt" 1e-5
check "the ranks agree exactly (halves)" same "$work/h_1.pt" "$work/h_0.pt" 0
check "only rank 0 logs: one log.csv with 12 rows" test "$(wc -l < "$work/h/log.csv")" -eq 13
check "log.csv: step 12 is in epoch 2 (4 batches per rank and epoch)" grep -q "^12,2," "$work/h/log.csv"

# Rank 0 dies writing its 2nd checkpoint (step 8); then both resume.
FUSIONDEPTH_FAULT_KILL_IN_CHECKPOINT=2 two hk halves "$work/hk" "$work/hk_{rank}.pt" 2 12
check "rank 0 killed mid-checkpoint: exit 137" test $rc0 -eq 137
check "rank 1 then exits with an error, not a hang" test $rc1 -eq 1
check "rank 1 says the collective failed" grep -q "distributed .* failed (did another rank fail or stop?)" "$work/hk.1.log"
two hk2 halves "$work/hk" "$work/hk_{rank}.pt" 2 12
check "both resume and finish" test $rc0 -eq 0 -a $rc1 -eq 0
check "resumed at step 4" grep -q "resumed from .* at step 4" "$work/hk2.0.log"
check "killed-and-resumed distributed run = uninterrupted one, exactly" same "$work/hk_0.pt" "$work/h_0.pt" 0

# A rank that fails at its 4th step.
start=$(date +%s)
two f halves "$work/f" "$work/f_{rank}.pt" 2 12 3
took=$(( $(date +%s) - start ))
check "the failing rank exits 1" test $rc1 -eq 1
check "the other rank exits 1 too, in ${took} s (< 60)" test $rc0 -eq 1 -a $took -lt 60
check "with a message naming the failed collective" grep -q "rank 0 of 2: distributed .* failed" "$work/f.0.log"
tail -1 "$work/f.0.log"

# SIGTERM to rank 1 only: the ranks agree to stop after the same step, rank 0 checkpoints.
port=$((port + 1))
RANK=0 WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=$port "$worker" train halves "$work/t" "$work/t_{rank}.pt" 2 100000 \
  > "$work/t.0.log" 2>&1 &
p0=$!
RANK=1 WORLD_SIZE=2 MASTER_ADDR=127.0.0.1 MASTER_PORT=$port "$worker" train halves "$work/t" "$work/t_{rank}.pt" 2 100000 \
  > "$work/t.1.log" 2>&1 &
p1=$!
for _ in $(seq 1 600); do
  [ -f "$work/t/log.csv" ] && [ "$(wc -l < "$work/t/log.csv")" -ge 20 ] && break
  sleep 0.1
done
kill -TERM $p1
wait $p0; rc0=$?
wait $p1; rc1=$?
check "SIGTERM to one rank: both stop with 143" test $rc0 -eq 143 -a $rc1 -eq 143
s0=$(grep -o "stopped after step [0-9]*" "$work/t.0.log"); s1=$(grep -o "stopped after step [0-9]*" "$work/t.1.log")
check "SIGTERM to one rank: both stopped after the same step (${s0#stopped after })" test -n "$s0" -a "$s0" = "$s1"
check "SIGTERM to one rank: rank 0 wrote the checkpoint" test -f "$work/t/last.pt"

# The program: two ranks of train_mono through scripts/ddp_example.sh.
FUSIONDEPTH_BIN="$bin" bash "$src/scripts/ddp_example.sh" --quick --out "$work/ddp" > "$work/ddp.log" 2>&1
check "scripts/ddp_example.sh --quick exits 0" test $? -eq 0 || tail -5 "$work/ddp.log"
check "two-rank train_mono: log.csv by rank 0" test "$(wc -l < "$work/ddp/run/log.csv")" -eq 5
check "two-rank train_mono: checkpoint" test -f "$work/ddp/run/last.pt"
# The same run launched by torchrun and by mpirun: the same ranks, so the same losses, exactly.
losses() { cut -d, -f1-5 "$1"; }
for launch in torchrun mpirun; do
  FUSIONDEPTH_BIN="$bin" bash "$src/scripts/ddp_example.sh" --quick --launch $launch --out "$work/ddp_$launch" \
    > "$work/ddp_$launch.log" 2>&1
  rc=$?
  # Debian 13's torch 2.6 was built without libuv, which its torchrun's own rendezvous store asks
  # for: that torchrun fails in its agent before it starts any rank (scripts/check_libtorch2.sh
  # meets it). Skipped only then: a failure, no rank ever joined, and torchrun's traceback.
  if [ $launch = torchrun ] && [ $rc -ne 0 ] && ! grep -q "distributed: rank" "$work/ddp_$launch.log" &&
     grep -q "elastic/rendezvous" "$work/ddp_$launch.log" &&
     grep -q "use_libuv was requested but PyTorch was build without libuv" "$work/ddp_$launch.log"; then
    echo "skipped: torchrun: this torch's torchrun cannot start its rendezvous (built without libuv)"
    continue
  fi
  check "$launch: two-rank train_mono exits 0" test $rc -eq 0 || tail -5 "$work/ddp_$launch.log"
  check "$launch: rank 0 of 2 and rank 1 of 2 ran" grep -q "rank 1 of 2" "$work/ddp_$launch.log"
  check "$launch: the losses of the hand launch, exactly" \
    test "$(losses "$work/ddp_$launch/run/log.csv")" = "$(losses "$work/ddp/run/log.csv")"
done

exit $fail
