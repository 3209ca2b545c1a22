# lib.sh: what sdinspect's shell tests share (sourced, not run: it is no test_*.sh).
#   sdi_begin NAME     a temporary directory $d (removed at exit), fail=0
#   no TEXT            report a failure
#   expect_fail CODE TEXT ARGS...
#                      sdinspect ARGS must exit CODE with TEXT (a grep pattern) on stderr and
#                      leave no $d/o.png or $d/o.vtu behind
# Given SDINSPECT and TMPDIR.
sdi_begin() {
  d=$(mktemp -d "${TMPDIR:-/tmp}/sdi-$1.XXXXXX") || exit 1
  trap 'rm -rf "$d"' EXIT
  fail=0
}
no() { echo "FAIL: $*"; fail=1; }
expect_fail() {
  code=$1 text=$2; shift 2
  "$SDINSPECT" "$@" >"$d/out" 2>"$d/err"
  rc=$?
  if [ $rc -ne "$code" ] || ! grep -q -- "$text" "$d/err"; then
    echo "FAIL ($rc, want $code and '$text'): sdinspect $*"; cat "$d/err"; fail=1
  else
    echo "ok   ($rc): $(head -n 1 "$d/err")"
  fi
  for o in "$d/o.png" "$d/o.vtu"; do
    if [ -e "$o" ]; then
      echo "FAIL: $o was left by: sdinspect $*"; fail=1; rm -f "$o"
    fi
  done
}
