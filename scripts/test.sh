#!/usr/bin/env bash
# Sets up (packages + build), then runs the whole test suite with ctest.
#   scripts/test.sh [ctest arguments...]   e.g. scripts/test.sh -R Config
set -euo pipefail
cd "$(dirname "$0")/.."
scripts/setup.sh
start=$(date +%s)
ctest --test-dir build --output-on-failure -j "${FD_TEST_JOBS:-2}" --timeout 1200 "$@"
echo "test: ctest finished in $(( $(date +%s) - start )) s"
# The whole suite (no ctest filter) also fuzzes every parser for a bounded time.
if [ $# -eq 0 ] && [ "${FD_FUZZ_SECONDS:-20}" != 0 ]; then
  scripts/fuzz.sh --seconds "${FD_FUZZ_SECONDS:-20}"
fi
