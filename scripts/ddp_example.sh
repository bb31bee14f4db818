#!/usr/bin/env bash
# Data-parallel train_mono with N processes on this machine (c10d / Gloo over loopback): renders
# a small synthetic dataset, then starts the ranks with the standard launch variables (RANK,
# WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT), or through torchrun with --torchrun.
# train.batch_size is per process; rank 0 writes log.csv and the checkpoints.
#   scripts/ddp_example.sh [--quick] [--nproc N] [--torchrun] [--out DIR]
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${FUSIONDEPTH_BIN:-build/fusiondepth}"
quick=0 nproc=2 torchrun=0 out=runs/ddp_example
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=1 ;;
    --nproc) nproc="$2"; shift ;;
    --torchrun) torchrun=1 ;;
    --out) out="$2"; shift ;;
    *) echo "usage: $0 [--quick] [--nproc N] [--torchrun] [--out DIR]"; exit 2 ;;
  esac
  shift
done
[ -x "$bin" ] || { echo "ddp_example: $bin not built (scripts/setup.sh)"; exit 1; }
if [ $quick -eq 1 ]; then
  frames=10 height=64 width=192 steps=4 batch=1
else
  frames=100 height=96 width=320 steps=200 batch=2
fi
[ -f "$out/data/sequences/00/times.txt" ] ||
  "$bin" make_synthetic --out "$out/data" --sequences 00,09 --frames $frames --height $height --width $width --no-velodyne
threads=$(( $(nproc) / nproc )); [ $threads -ge 1 ] || threads=1
args=(train_mono --config configs/synthetic/mono.yaml --set "data.root=$out/data" --set data.height=$height
      --set data.width=$width --set data.train_sequences=00 --set data.test_sequences=09 --set data.num_workers=1
      --set train.num_steps=$steps --set train.batch_size=$batch --set train.val_every=0
      --set train.threads=$threads --set train.device=cpu --set "train.out_dir=$out/run")
if [ $torchrun -eq 1 ]; then
  command -v torchrun > /dev/null || { echo "ddp_example: torchrun not found (apt-get install python3-torch)"; exit 1; }
  exec torchrun --no-python --standalone --nproc_per_node "$nproc" "$bin" "${args[@]}"
fi
port=$((20000 + RANDOM % 30000))
pids=()
for ((r = 0; r < nproc; r++)); do
  RANK=$r WORLD_SIZE=$nproc LOCAL_RANK=$r MASTER_ADDR=127.0.0.1 MASTER_PORT=$port "$bin" "${args[@]}" &
  pids+=($!)
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
echo "ddp_example: $nproc processes, exit status $status; log $out/run/log.csv"
exit $status
