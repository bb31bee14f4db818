#!/usr/bin/env bash
# Installs the Debian packages FusionDepth needs (apt-get update only when something is missing),
# then configures and builds the Release build in build/. Idempotent: a second run only rebuilds
# what changed.
#   scripts/setup.sh [--no-build] [extra cmake -D options...]
# With -DCMAKE_PREFIX_PATH=... or -DTorch_DIR=... (another LibTorch: pip's, conda's, a CUDA
# download) Debian's LibTorch and its Python packages are not installed; that LibTorch's own Python
# (python3 -c "import torch, torchvision") is what the tests' Python side then uses.
set -euo pipefail
cd "$(dirname "$0")/.."

own_torch=0
for arg in "$@"; do
  case "$arg" in -DCMAKE_PREFIX_PATH*|-DTorch_DIR*) own_torch=1 ;; esac
done

PACKAGES=(
  cmake g++ ninja-build pkg-config
  libgoogle-perftools-dev  # tcmalloc_minimal
  libopencv-dev libeigen3-dev libyaml-cpp-dev libcli11-dev
  nlohmann-json3-dev    # every JSON the program writes and reads
  gnuplot-nox           # the plots: learning curves, sparsification curves
  libgtest-dev libgmock-dev libbenchmark-dev
  clang libclang-rt-14-dev   # scripts/fuzz.sh: libFuzzer, ASan, UBSan
  python3               # the tests' JSON checks
  unzip                 # the KITTI dry run unpacks its zips as docs/kitti.md says
  openmpi-bin           # mpirun launches (dist test)
)
if [ $own_torch -eq 0 ]; then
  PACKAGES+=(
    libtorch-dev          # LibTorch 1.13 (CPU)
    libgloo-dev           # needed by the c10d Gloo headers
    libopenblas0-openmp   # without it Debian's libtorch uses reference BLAS (~40x slower sgemm)
    python3-torch         # torchrun launches (dist test), torch.jit.load of exports (product test)
    python3-torchvision   # the ImageNet weights' file format (KITTI dry run, weights reader test)
  )
else
  echo "setup: a LibTorch prefix is given: Debian's LibTorch and python3-torch are not installed"
fi

missing=()
for p in "${PACKAGES[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

build=1
if [ "${1:-}" = "--no-build" ]; then build=0; shift; fi
[ $build -eq 1 ] || exit 0

JOBS="${FD_JOBS:-2}"
# A CMAKE_PREFIX_PATH other than the one build/ was configured with (another LibTorch) needs a
# fresh configure: the cache keeps the old Torch_DIR and library paths otherwise.
for arg in "$@"; do
  case "$arg" in
    -DCMAKE_PREFIX_PATH=*|-DCMAKE_PREFIX_PATH:*=*)
      if [ -f build/CMakeCache.txt ]; then
        cached=$(grep -m1 '^CMAKE_PREFIX_PATH:' build/CMakeCache.txt | cut -d= -f2- || true)
        # (CMake may store a typed path made absolute: compare both ways.)
        if [ "$cached" != "${arg#*=}" ] && [ "$(realpath -m "$cached" 2> /dev/null)" != "$(realpath -m "${arg#*=}")" ]; then
          echo "setup: CMAKE_PREFIX_PATH changes ('$cached' -> '${arg#*=}'): configuring build/ afresh"
          rm -rf build
        fi
      fi ;;
  esac
done
if [ ! -f build/build.ninja ]; then
  rm -rf build
  cmake -S . -B build -G Ninja -DCMAKE_BUILD_TYPE=Release "$@"
elif [ $# -gt 0 ]; then
  cmake -S . -B build "$@"
fi
start=$(date +%s)
cmake --build build -j "$JOBS"
echo "setup: build finished in $(( $(date +%s) - start )) s"
