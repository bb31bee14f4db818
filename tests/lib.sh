# Shared by the shell tests: `source "$(dirname "$0")/lib.sh" WORK_DIR` empties WORK_DIR into
# $work, sets fail=0 and defines check NAME CONDITION... (prints ok/FAILED, sets fail=1).
work="$1"
rm -rf "$work"
mkdir -p "$work"
fail=0
check() {
  local name="$1"; shift
  if "$@"; then echo "ok: $name"; else echo "FAILED: $name"; fail=1; fi
}
