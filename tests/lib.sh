# Shared by the shell tests: `source "$(dirname "$0")/lib.sh" WORK_DIR` empties WORK_DIR into
# $work, sets fail=0 and defines check NAME CONDITION... (prints ok/FAILED, sets fail=1) and
# expect_error NAME PATTERN ARGS... (runs "$bin" ARGS: exit 1 and exactly one error line on stderr,
# progress lines aside, that matches PATTERN; counts $cases).
work="$1"
rm -rf "$work"
mkdir -p "$work"
fail=0
check() {
  local name="$1"; shift
  if "$@"; then echo "ok: $name"; else echo "FAILED: $name"; fail=1; fi
}
cases=0
expect_error() {  # expect_error NAME PATTERN ARGS...
  local name="$1" pattern="$2"; shift 2
  cases=$((cases + 1))
  "$bin" "$@" > "$work/err.out" 2> "$work/err.txt"
  local rc=$?
  if [ $rc -eq 1 ] && [ "$(grep -c -i error "$work/err.txt")" -eq 1 ] &&
     grep "^fusiondepth: error: " "$work/err.txt" | grep -q -- "$pattern"; then
    echo "ok: $name: $(grep "^fusiondepth: error: " "$work/err.txt")"
  else
    echo "FAILED: $name: exit $rc, expected 1 and one line matching '$pattern', got:"
    head -5 "$work/err.txt"
    fail=1
  fi
}
