#!/usr/bin/env bash
# Builds the libFuzzer target (clang++, ASan + UBSan) against build/ and fuzzes every parser for a
# bounded time, starting from the committed corpus fuzz/corpus/TARGET. A crash, sanitizer report,
# unexpected exception type or an error message without the file's path fails the run; its input
# is saved as build-fuzz/crashes/TARGET-*. After the fix, copy it into fuzz/corpus/TARGET/, where
# the fuzz.replay_TARGET ctest replays it in every build.
#   scripts/fuzz.sh [--seconds N] [TARGET...]      (default 20 s per target, all targets)
set -euo pipefail
cd "$(dirname "$0")/.."
seconds=20
if [ "${1:-}" = "--seconds" ]; then seconds="$2"; shift 2; fi
targets=("$@")
[ ${#targets[@]} -gt 0 ] || targets=(calib poses times pfm npy png dtu_cam dtu_pair state_dict config)
[ -f build/libfusiondepth.so ] || { echo "fuzz: build/ first (scripts/setup.sh)"; exit 1; }
command -v clang++ > /dev/null || { echo "fuzz: clang++ not found (scripts/setup.sh installs clang)"; exit 1; }
if [ ! -f build-fuzz/build.ninja ]; then
  mkdir -p build-fuzz
  cmake -S fuzz -B build-fuzz -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
    -DFD_BUILD_DIR="$PWD/build" > build-fuzz/configure.log 2>&1 || { cat build-fuzz/configure.log; exit 1; }
fi
start=$(date +%s)
cmake --build build-fuzz -j "${FD_JOBS:-2}"
echo "fuzz: built in $(( $(date +%s) - start )) s"
mkdir -p build-fuzz/crashes
# LibTorch and OpenCV are not instrumented: their allocations at exit are not our leaks.
export ASAN_OPTIONS="detect_leaks=0:abort_on_error=1:${ASAN_OPTIONS:-}"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
status=0
for t in "${targets[@]}"; do
  work="build-fuzz/corpus/$t"
  mkdir -p "$work"
  if FD_FUZZ_TARGET="$t" build-fuzz/fd_fuzz -max_total_time="$seconds" -timeout=10 -rss_limit_mb=4096 \
      -max_len=4096 -print_final_stats=1 -artifact_prefix="build-fuzz/crashes/$t-" \
      "$work" "fuzz/corpus/$t" > "build-fuzz/$t.log" 2>&1; then
    runs=$(grep -m1 -o 'stat::number_of_executed_units: *[0-9]*' "build-fuzz/$t.log" | grep -o '[0-9]*$' || echo "?")
    echo "fuzz: $t: clean, $runs inputs in $seconds s, corpus $(ls "$work" | wc -l) files"
  else
    echo "fuzz: $t: FINDING (log build-fuzz/$t.log):"
    grep -m5 -E "fuzz_parsers|ERROR|SUMMARY|terminate|what\(\)" "build-fuzz/$t.log" || tail -20 "build-fuzz/$t.log"
    status=1
  fi
done
exit $status
