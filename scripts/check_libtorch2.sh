#!/usr/bin/env bash
# Builds FusionDepth against LibTorch 2.x and runs its test suite there: Debian 13 (trixie) ships
# LibTorch 2.6 (CPU) and GCC 14, Debian 12 LibTorch 1.13 and GCC 12, so this checks the code paths
# that differ between the two (the optimizer's state keys, the autocast API, headers 2.x no longer
# pulls in) with another compiler too. It builds a trixie chroot with debootstrap (once; about
# 1 GB), installs the build and test packages there, mounts this checkout at /src/fusiondepth and
# builds into the chroot's /build, so the checkout's own build/ is untouched.
#
#   scripts/check_libtorch2.sh [--root DIR] [--no-tests] [--jobs N] [extra ctest arguments...]
#
# With CUDA headers and nccl.h under CUDA_HOME (default /usr/local/cuda) it also compiles the
# ProcessGroupNCCL branch against the headers of Debian 13's CUDA LibTorch 2.6.
# Needs root (debootstrap, chroot, mounts) and Debian's archive (deb.debian.org, or MIRROR=...).
# Not part of CI: the chroot and a full build take 20-30 minutes on two cores.
set -euo pipefail
repo="$(cd "$(dirname "$0")/.." && pwd)"

root=/var/tmp/fusiondepth-trixie
tests=1
jobs="${FD_JOBS:-2}"
mirror="${MIRROR:-http://deb.debian.org/debian}"
while [ $# -gt 0 ]; do
  case "$1" in
    --root) root="$(realpath -m "$2")"; shift 2 ;;
    --no-tests) tests=0; shift ;;
    --jobs) jobs="$2"; shift 2 ;;
    -h|--help) sed -n '2,14p' "$0"; exit 0 ;;
    *) break ;;
  esac
done
cd "$repo"
case "$root/" in
  "$repo"/*) echo "check_libtorch2: --root $root is inside the checkout; choose a directory outside it" >&2; exit 1 ;;
esac

if [ "$(id -u)" -ne 0 ]; then
  echo "check_libtorch2: needs root (debootstrap, chroot and bind mounts); run it with sudo" >&2
  exit 1
fi
if ! command -v debootstrap >/dev/null; then
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends debootstrap
fi

# The packages of scripts/setup.sh that the build and the tests need, by their trixie names
# (the fuzzers' clang is left out).
PACKAGES=(
  cmake g++ ninja-build pkg-config
  libtorch-dev libgloo-dev libopenblas0-openmp libgoogle-perftools-dev
  libopencv-dev libeigen3-dev libyaml-cpp-dev libcli11-dev
  libgtest-dev libgmock-dev libbenchmark-dev
  python3-torch openmpi-bin
)

# One run per chroot at a time (the mounts are shared).
mkdir -p "$root"
exec 9> "$root/.fd-lock"
flock -n 9 || { echo "check_libtorch2: another run uses $root" >&2; exit 1; }
# Marked done only once debootstrap succeeded (it writes etc/debian_version early on).
if [ ! -f "$root/.fd-bootstrap-done" ]; then
  echo "check_libtorch2: debootstrap trixie into $root"
  debootstrap --variant=minbase --include=ca-certificates trixie "$root" "$mirror"
  touch "$root/.fd-bootstrap-done"
fi

mounted=()
cleanup() {
  local i
  for ((i = ${#mounted[@]} - 1; i >= 0; i--)); do umount "${mounted[$i]}" 2>/dev/null || umount -l "${mounted[$i]}" || true; done
}
trap cleanup EXIT
bind() {  # bind SOURCE TARGET: mount, or keep a mount left there that shows the same directory
  mkdir -p "$2"
  if mountpoint -q "$2"; then
    [ "$(stat -c %d:%i "$1")" = "$(stat -c %d:%i "$2")" ] && return 0
    umount "$2"
  fi
  mount --bind "$1" "$2"
  mounted+=("$2")
}
if ! mountpoint -q "$root/proc"; then
  mount -t proc proc "$root/proc"
  mounted+=("$root/proc")
fi
bind /dev "$root/dev"
bind /dev/pts "$root/dev/pts"
bind /sys "$root/sys"
mkdir -p "$root/dev/shm"
if ! mountpoint -q "$root/dev/shm"; then
  mount -t tmpfs shm "$root/dev/shm"
  mounted+=("$root/dev/shm")
fi
bind "$repo" "$root/src/fusiondepth"
cp /etc/resolv.conf "$root/etc/resolv.conf"

in_root() { chroot "$root" /usr/bin/env -i HOME=/root PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
  LANG=C.UTF-8 bash -c "$1"; }

missing=$(in_root "for p in ${PACKAGES[*]}; do dpkg-query -W -f='\${Status}' \$p 2>/dev/null | grep -q 'install ok installed' || echo \$p; done")
if [ -n "$missing" ]; then
  echo "check_libtorch2: installing in the chroot:" $missing
  in_root "apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $(echo $missing)"
fi

version=$(in_root "dpkg-query -W -f='\${Version}' libtorch-dev")
compiler=$(in_root "g++ --version | head -1")
echo "check_libtorch2: LibTorch $version, $compiler"
start=$(date +%s)
in_root "cd /src/fusiondepth && { [ -f /build/build.ninja ] || cmake -S . -B /build -G Ninja -DCMAKE_BUILD_TYPE=Release; } && cmake --build /build -j $jobs"
echo "check_libtorch2: build finished in $(( $(date +%s) - start )) s"

# The ProcessGroupNCCL branch of src/train/distributed.cpp, which a CPU LibTorch never compiles:
# syntax-checked against the headers of Debian 13's CUDA LibTorch 2.6 (libtorch-cuda-dev, contrib;
# only its 2.4 MB .deb is unpacked) with a CUDA toolkit's headers and nccl.h from CUDA_HOME
# (default /usr/local/cuda), where this machine has them. Compiled, not linked or run.
cuda_home="${CUDA_HOME:-/usr/local/cuda}"
if [ -f "$cuda_home/include/cuda_runtime_api.h" ] && [ -f "$cuda_home/include/nccl.h" ]; then
  bind "$(readlink -f "$cuda_home")" "$root/opt/cuda"
  if [ ! -d "$root/opt/libtorch-cuda-dev/usr/include" ]; then
    echo "deb $mirror trixie contrib" > "$root/etc/apt/sources.list.d/contrib.list"
    in_root "apt-get update -qq && mkdir -p /var/tmp/deb && cd /var/tmp/deb && apt-get download -qq libtorch-cuda-dev &&
             dpkg-deb -x libtorch-cuda-dev_*.deb /opt/libtorch-cuda-dev"
  fi
  flags="-std=c++17 -DUSE_C10D_NCCL -DUSE_C10D_GLOO -DUSE_DISTRIBUTED -DUSE_CUDA -I/src/fusiondepth/include
         -I/opt/libtorch-cuda-dev/usr/include -I/opt/libtorch-cuda-dev/usr/include/torch/csrc/api/include -I/opt/cuda/include"
  in_root "g++ $(echo $flags) -fsyntax-only /src/fusiondepth/src/train/distributed.cpp"
  # It must have been the NCCL branch that compiled, not the Gloo-only one.
  in_root "g++ $(echo $flags) -E /src/fusiondepth/src/train/distributed.cpp | grep -q 'make_intrusive<c10d::ProcessGroupNCCL>'"
  nccl=$(grep -m2 -E '#define NCCL_(MAJOR|MINOR)' "$cuda_home/include/nccl.h" | awk '{printf "%s%s", sep, $3; sep="."}')
  cuda=$(grep -m1 '#define CUDART_VERSION' "$cuda_home/include/cuda_runtime_api.h" | awk '{print $3}')
  echo "check_libtorch2: the ProcessGroupNCCL branch compiles against CUDA LibTorch 2.6's headers," \
       "CUDART_VERSION $cuda and NCCL $nccl (not linked or run)"
else
  echo "check_libtorch2: no CUDA headers and nccl.h under $cuda_home: the NCCL branch is not checked"
fi

[ $tests -eq 1 ] || exit 0
# Debian 13's LibTorch 2.6 runs against oneDNN 3.7 (upstream 2.6 pins 3.5), and on an AVX-512 Zen 5
# its JIT float32 convolutions (AVX and up) gave wrong values for some small shapes, e.g. 33 input
# channels at 5x18 (error 10 on values of 50); ATen's own or oneDNN's SSE4.1 kernels are right.
# Our tests compare our kernels against LibTorch's convolutions, so they would report that library
# fault as ours: where the probe sees it, oneDNN is held to SSE4.1 for the tests, and said so.
probe='import torch
torch.manual_seed(0)
x = torch.randn(3, 33, 5, 18); w = torch.randn(16, 33, 3, 3)
y = torch.nn.functional.conv2d(x, w)
with torch.backends.mkldnn.flags(enabled=False):
    r = torch.nn.functional.conv2d(x, w)
print((y - r).abs().max().item())'
err=$(in_root "python3 -c '$probe'")
isa=""
if ! [[ $err =~ ^[0-9.e+-]+$ ]]; then
  echo "check_libtorch2: the oneDNN probe printed no number ('$err')" >&2
  exit 1
fi
if ! awk -v e="$err" 'BEGIN { exit !(e + 0 < 1e-3) }'; then
  echo "check_libtorch2: this LibTorch's oneDNN convolutions are wrong here (error $err against ATen's on a" \
       "[3,33,5,18] input); the tests run with ONEDNN_MAX_CPU_ISA=SSE41"
  isa="ONEDNN_MAX_CPU_ISA=SSE41"
fi
start=$(date +%s)
extra=""
[ $# -eq 0 ] || extra=$(printf '%q ' "$@")
in_root "$isa ctest --test-dir /build --output-on-failure -j $jobs --timeout 1200 $extra"
echo "check_libtorch2: ctest against LibTorch $version finished in $(( $(date +%s) - start )) s"
