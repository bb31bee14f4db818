#!/usr/bin/env bash
# Builds and runs the benchmarks under bench/ and prints their figures (medians of repetitions).
#   scripts/bench.sh [--benchmark_filter=REGEX]
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
for b in bench_render bench_loader; do
  echo "== $b"
  "build/bench/$b" --benchmark_repetitions=3 --benchmark_report_aggregates_only=true "$@"
done
