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
if ! /usr/bin/python3 -c "import torch, torchvision" 2>/dev/null; then
  echo "bench: installing python3-torch and python3-torchvision for the reference implementations"
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends python3-torch python3-torchvision
fi
tcmalloc=$(ls /usr/lib/x86_64-linux-gnu/libtcmalloc_minimal.so.4)

echo "== fusion: consistency check + filter per frame, MVSNet forward (time, peak memory), fused inference"
if [ $quick -eq 1 ]; then
  build/bench/bench_fusion --reps 1 --no-full
else
  build/bench/bench_fusion --reps 5 --profile 12
fi
# CasMVSNet's forward in Python on the same LibTorch, weights and inputs as the C++ forward, timed
# right after it (the machine drifts within minutes).
echo "== MVSNet forward, C++ vs Python (same LibTorch, same weights and inputs)"
mvs_reference=$(mktemp --suffix=.pt)
build/bench/bench_fusion --reps $((quick ? 1 : 5)) --no-full --export-mvs "$mvs_reference" | grep "^MVSNet forward"
LD_PRELOAD="$tcmalloc" /usr/bin/python3 bench/casmvsnet_forward.py "$mvs_reference" --reps $((quick ? 1 : 5))
rm -f "$mvs_reference"
echo "== loader"
build/bench/bench_loader --benchmark_repetitions=$reps --benchmark_report_aggregates_only=true

echo "== photometric error forward + backward: fused CPU kernel against the tensor-op composition"
build/bench/bench_photometric --benchmark_repetitions=$reps --benchmark_report_aggregates_only=true

echo "== operators the library computes its own way, against what they replace: PoseNet stem convolution"
echo "   (two three-channel against one six-channel), the mono loss's eight warps (warp_rays + fused"
echo "   warp_grid against warp_to_target per warp), one Adam step (FusedAdam against torch::optim::Adam),"
echo "   the step's poolings, reflection pads and one-channel heads (fd::nets::layers against ATen / oneDNN),"
echo "   an MVSNet forward's three cost volumes in inference (fused kernel against warps + sums)"
build/bench/bench_ops --benchmark_repetitions=$reps --benchmark_report_aggregates_only=true

# Monodepth2's training step: C++ (this library) against the Python reference on the same
# LibTorch (Debian's python3-torch), both with tcmalloc and all cores.
echo "== training step, C++ vs Python (same LibTorch)"
steps=8
[ $quick -eq 1 ] && steps=3
# Python rows: Monodepth2's step as its trainer computes it (the target's reference) and the
# leaner variant this script computed before (identity loss once, no per-warp K^-1 products).
# C++ rows: the default, the "before" of two levers that have a switch (the tensor-op composition
# of the photometric error, zero-filled gradients), and bf16 autocast (an option); two levers of a
# few percent are timed step by step against their "before" in one process (--ab: FusedAdam
# against LibTorch's Adam, the uncertainty heads skipped against run).
rate() { echo "$1" | sed -E 's/.*: ([0-9.]+) img\/s.*/\1/'; }
for cfg in "96 320 4" "192 640 2"; do
  set -- $cfg
  args=(--height "$1" --width "$2" --batch "$3" --steps $steps)
  py=$(LD_PRELOAD="$tcmalloc" /usr/bin/python3 bench/monodepth2_step.py "${args[@]}" --variant monodepth2)
  lean=$(LD_PRELOAD="$tcmalloc" /usr/bin/python3 bench/monodepth2_step.py "${args[@]}" --variant lean)
  composite=$(build/bench/bench_train_step "${args[@]}" --photometric composite)
  zero=$(build/bench/bench_train_step "${args[@]}" --zero-grad 1)
  cpp=$(build/bench/bench_train_step "${args[@]}")
  bf16=$(build/bench/bench_train_step "${args[@]}" --bf16 1)
  echo "$py"
  echo "$lean"
  echo "$composite  [photometric: tensor-op composition]"
  echo "$zero  [gradients zero-filled]"
  echo "$cpp  [default]"
  echo "$bf16"
  ab_args=(--height "$1" --width "$2" --batch "$3" --steps $((2 * steps)))
  build/bench/bench_train_step "${ab_args[@]}" --ab 1
  build/bench/bench_train_step "${ab_args[@]}" --ab 2
  build/bench/bench_train_step "${ab_args[@]}" --ab 3
  awk -v c="$(rate "$cpp")" -v o="$(rate "$composite")" -v z="$(rate "$zero")" \
      -v b="$(rate "$bf16")" -v p="$(rate "$py")" -v l="$(rate "$lean")" -v s="$1x$2" 'BEGIN {
    printf "ratio C++/Python at %s: %.2fx float32 against Monodepth2'"'"'s step (target >= 1.5x), %.2fx against the lean variant; %.2fx bf16 autocast\n", s, c / p, c / l, b / p
    printf "levers at %s (default / before): fused photometric %.2fx, dropped gradients %.2fx\n", s, c / o, c / z }'
done

echo "== where the training step's time goes (LibTorch profiler, self time per operator)"
build/bench/bench_train_step --height 96 --width 320 --batch 4 --steps 1 --profile 1 | head -16

echo "== data-parallel train_mono: 1 process against 2 on the same cores (c10d / Gloo)"
ddp_steps=12
[ $quick -eq 1 ] && ddp_steps=5
bash bench/ddp_scaling.sh build/fusiondepth runs/bench_ddp --steps $ddp_steps --nproc 2
