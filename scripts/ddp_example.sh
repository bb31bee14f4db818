#!/usr/bin/env bash
# Data-parallel train_mono with N processes on this machine (c10d / Gloo over loopback): renders
# a small synthetic dataset, then starts the ranks with the standard launch variables (RANK,
# WORLD_SIZE, LOCAL_RANK, MASTER_ADDR, MASTER_PORT), or through torchrun (Debian's python3-torch)
# or Open MPI's mpirun (openmpi-bin). train.batch_size is per process; rank 0 writes log.csv and
# the checkpoints.
#   scripts/ddp_example.sh [--quick] [--nproc N] [--launch env|torchrun|mpirun] [--device D] [--out DIR]
#   (--device: train.device, default cpu; cuda gives rank r GPU r mod the visible GPUs, NCCL where
#   built unless processes share a GPU)
#   (--torchrun = --launch torchrun)
set -euo pipefail
cd "$(dirname "$0")/.."
bin="${FUSIONDEPTH_BIN:-build/fusiondepth}"
quick=0 nproc=2 launch=env out=runs/ddp_example device=cpu
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) quick=1 ;;
    --nproc) nproc="$2"; shift ;;
    --torchrun) launch=torchrun ;;
    --launch) launch="$2"; shift ;;
    --out) out="$2"; shift ;;
    --device) device="$2"; shift ;;
    *) echo "usage: $0 [--quick] [--nproc N] [--launch env|torchrun|mpirun] [--device D] [--out DIR]"; exit 2 ;;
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
      --set train.threads=$threads --set "train.device=$device" --set "train.out_dir=$out/run" --overwrite)
port=$((20000 + RANDOM % 30000))
case "$launch" in
  env) ;;
  torchrun)
    command -v torchrun > /dev/null || { echo "ddp_example: torchrun not found (apt-get install python3-torch)"; exit 1; }
    exec torchrun --no_python --redirects 1 --tee 1 --standalone --nproc_per_node "$nproc" "$bin" "${args[@]}" ;;
  mpirun)
    command -v mpirun > /dev/null || { echo "ddp_example: mpirun not found (apt-get install openmpi-bin)"; exit 1; }
    # Open MPI sets OMPI_COMM_WORLD_RANK/SIZE/LOCAL_RANK; the c10d rendezvous needs the master.
    root=(); [ "$(id -u)" -eq 0 ] && root=(--allow-run-as-root)
    exec mpirun "${root[@]}" --oversubscribe -np "$nproc" -x MASTER_ADDR=127.0.0.1 -x MASTER_PORT=$port \
      "$bin" "${args[@]}" ;;
  *) echo "ddp_example: --launch must be env, torchrun or mpirun, got '$launch'"; exit 2 ;;
esac
pids=()
for ((r = 0; r < nproc; r++)); do
  RANK=$r WORLD_SIZE=$nproc LOCAL_RANK=$r MASTER_ADDR=127.0.0.1 MASTER_PORT=$port "$bin" "${args[@]}" &
  pids+=($!)
done
status=0
for p in "${pids[@]}"; do wait "$p" || status=1; done
echo "ddp_example: $nproc processes, exit status $status; log $out/run/log.csv"
exit $status
