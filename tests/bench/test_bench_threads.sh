#!/bin/sh
# test_bench_threads.sh: make bench-threads itself (bench/threads/run.sh), on a tiny image with
# 1, 2 and 3 threads and two trials: every mode gets a row per thread count, the ratios are
# numbers, the base rows are 1.00x, and the march's and compatible mode's images are
# bit-identical files across every thread count and trial (the guarantee the benchmark checks
# on the real scene; here it is checked across processes as well).
#
# Run from the repository root as
#   SDRAY=<sdray> TMPDIR=build/tmp sh tests/bench/test_bench_threads.sh
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_bench_threads.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT

if ! OUT=$T/out BENCH_SIZE=24x18 BENCH_RAYS=1 MARCH_SIZE=24x18 MARCH_RAYS=1 TRIALS=2 \
  THREADS="1 2 3" MODES="march od1 compatible" TUNE="--paper --depth 24" \
  SDRAY=$SDRAY sh bench/threads/run.sh >"$T/table" 2>"$T/err"; then
  echo "FAIL: bench/threads/run.sh failed:"
  cat "$T/err"
  exit 1
fi
awk -F'|' '
  function fail(msg) { print "FAIL: " msg; bad++ }
  /^\| mode / || /^\|---/ { next }
  /^\| / {
    rows++
    mode = $2; n = $3; img = $8; gsub(/ /, "", mode); gsub(/ /, "", n); gsub(/ /, "", img)
    sub(/\(.*/, "", mode)
    if ($4 + 0 <= 0 || $5 + 0 < 0) fail(mode " " n ": times " $4 " " $5)
    r = $6; sub(/x.*/, "", r)
    if (r + 0 <= 0) fail(mode " " n ": ratio " $6)
    if (n == 1 && r + 0 != 1) fail(mode ": the base row is " $6)
    if ((mode == "march" || mode == "compatible") && img != "identical")
      fail(mode " " n ": images " img)
    next
  }
  END {
    if (rows != 9) fail(rows " rows, want 9 (3 modes x 3 thread counts)")
    exit bad > 0
  }' "$T/table" || { cat "$T/table"; exit 1; }
echo "bench-threads: 9 rows, the march and compatible images identical across 1-3 threads"
