#!/usr/bin/env bash
# Scaling of data-parallel train_mono from 1 to N processes on this machine, same global batch:
# one process with all cores against N processes with cores/N threads each (c10d / Gloo over
# loopback). Prints the median images/s of the steps after the first two (log.csv) and the ratio.
#   bench/ddp_scaling.sh FUSIONDEPTH WORK_DIR [--steps S] [--nproc N] [--height H --width W --batch B]
set -euo pipefail
bin="$1" work="$2"; shift 2
steps=12 nproc=2 height=96 width=320 batch=4
while [ $# -gt 0 ]; do
  case "$1" in
    --steps) steps="$2" ;; --nproc) nproc="$2" ;; --height) height="$2" ;; --width) width="$2" ;;
    --batch) batch="$2" ;; *) echo "unknown option $1"; exit 2 ;;
  esac
  shift 2
done
cores=$(nproc)
src="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$work"
[ -f "$work/data/sequences/00/times.txt" ] ||
  "$bin" make_synthetic --out "$work/data" --sequences 00,09 --frames 40 --height $height --width $width --no-velodyne > /dev/null 2>&1
run() {  # run OUT THREADS BATCH
  echo "$bin train_mono --config $src/configs/synthetic/mono.yaml --set data.root=$work/data --set data.height=$height"\
       "--set data.width=$width --set data.train_sequences=00 --set data.test_sequences=09 --set data.num_workers=1"\
       "--set train.num_steps=$steps --set train.batch_size=$3 --set train.val_every=0 --set train.checkpoint_every=0"\
       "--set train.threads=$2 --set train.device=cpu --set train.out_dir=$1"
}
median_ips() {  # images_per_s is the third column from the end; skip the first two steps
  awk -F, 'NR > 3 { print $(NF-2) }' "$1" | sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }'
}
rm -rf "$work/one" "$work/many"
$(run "$work/one" "$cores" "$batch") > /dev/null 2>&1
one=$(median_ips "$work/one/log.csv")
per=$(( batch / nproc )); [ $per -ge 1 ] || per=1
threads=$(( cores / nproc )); [ $threads -ge 1 ] || threads=1
port=$((20000 + RANDOM % 30000))
pids=()
for ((r = 0; r < nproc; r++)); do
  RANK=$r WORLD_SIZE=$nproc LOCAL_RANK=$r MASTER_ADDR=127.0.0.1 MASTER_PORT=$port $(run "$work/many" "$threads" "$per") > /dev/null 2>&1 &
  pids+=($!)
done
for p in "${pids[@]}"; do wait "$p"; done
many=$(median_ips "$work/many/log.csv")
echo "ddp ${height}x${width}, global batch $batch: 1 process x $cores threads: $one img/s; $nproc processes x $threads threads (batch $per each): $many img/s"
awk -v a="$one" -v b="$many" -v n="$nproc" 'BEGIN { printf "ddp scaling 1 -> %d processes on %d cores: %.2fx\n", n, '"$cores"', b / a }'
