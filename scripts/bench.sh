#!/usr/bin/env bash
# Builds and runs the benchmarks under bench/ and prints their figures side by side in one run
# (these machines vary +-20 % between runs: compare only within a run).
#   scripts/bench.sh [--quick]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
quick=0
[ "${1:-}" = "--quick" ] && quick=1
reps=3
[ $quick -eq 1 ] && reps=1

echo "== synthetic renderer (one thread)"
build/bench/bench_render --benchmark_repetitions=$reps --benchmark_report_aggregates_only=true
echo "== fusion: consistency check + filter per frame, MVSNet forward (time, peak memory), fused inference"
if [ $quick -eq 1 ]; then
  build/bench/bench_fusion --reps 1 --no-full
else
  build/bench/bench_fusion --reps 5
fi
echo "== loader"
build/bench/bench_loader --benchmark_repetitions=$reps --benchmark_report_aggregates_only=true

echo "== photometric error forward + backward: fused CPU kernel against the tensor-op composition"
build/bench/bench_photometric --benchmark_repetitions=$reps --benchmark_report_aggregates_only=true

echo "== PoseNet stem convolution forward + backward: two three-channel convolutions against one six-channel"
build/bench/bench_ops --benchmark_repetitions=$reps --benchmark_report_aggregates_only=true

# Monodepth2's training step: C++ (this library) against the Python reference on the same
# LibTorch (Debian's python3-torch), both with tcmalloc and all cores.
echo "== training step, C++ vs Python (same LibTorch)"
if ! /usr/bin/python3 -c "import torch, torchvision" 2>/dev/null; then
  echo "bench: installing python3-torch and python3-torchvision for the reference step"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends python3-torch python3-torchvision
fi
tcmalloc=$(ls /usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4)
steps=8
[ $quick -eq 1 ] && steps=3
# C++ rows: the fused photometric kernel (default), the tensor-op composition it replaced
# (FUSIONDEPTH_PHOTOMETRIC=composite: the "before" of that lever), and bf16 autocast (an option).
rate() { echo "$1" | sed -E 's/.*: ([0-9.]+) img\/s.*/\1/'; }
for cfg in "96 320 4" "192 640 2"; do
  set -- $cfg
  args=(--height "$1" --width "$2" --batch "$3" --steps $steps)
  py=$(LD_PRELOAD="$tcmalloc" /usr/bin/python3 bench/monodepth2_step.py "${args[@]}")
  composite=$(FUSIONDEPTH_PHOTOMETRIC=composite build/bench/bench_train_step "${args[@]}")
  zero=$(build/bench/bench_train_step "${args[@]}" --zero-grad 1)
  cpp=$(build/bench/bench_train_step "${args[@]}")
  bf16=$(build/bench/bench_train_step "${args[@]}" --bf16 1)
  echo "$py"
  echo "$composite  [photometric: tensor-op composition]"
  echo "$zero  [photometric: fused kernel; gradients zero-filled]"
  echo "$cpp  [photometric: fused kernel; gradients dropped (default)]"
  echo "$bf16  [photometric: fused kernel]"
  p=$(rate "$py")
  awk -v c="$(rate "$cpp")" -v o="$(rate "$composite")" -v z="$(rate "$zero")" -v b="$(rate "$bf16")" -v p="$p" -v s="$1x$2" 'BEGIN {
    printf "ratio C++/Python at %s: %.2fx float32 (target >= 1.5x), %.2fx bf16 autocast; fused photometric kernel %.2fx the composition; dropped gradients %.2fx zero-filled\n",
           s, c / p, b / p, c / o, c / z }'
done

echo "== where the training step's time goes (LibTorch profiler, self time per operator)"
build/bench/bench_train_step --height 96 --width 320 --batch 4 --steps 1 --profile 1 | head -16

echo "== data-parallel train_mono: 1 process against 2 on the same cores (c10d / Gloo)"
ddp_steps=12
[ $quick -eq 1 ] && ddp_steps=5
bash bench/ddp_scaling.sh build/fusiondepth runs/bench_ddp --steps $ddp_steps --nproc 2
