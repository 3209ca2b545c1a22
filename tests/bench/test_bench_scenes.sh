#!/bin/sh
# test_bench_scenes.sh: make bench-scenes itself (bench/scenes/run.sh), on a tiny image: every
# scene gets its row in every mode, each row's rays add up (interpolated + marched at the
# resolution limit + for the eye + for other reasons = 100% of the rays that meet the media),
# the image comparison's columns are numbers in range, and the summary gives a median per mode.
# What a row measures is tested by tests/sdray/test_scenes.sh; this checks that the benchmark
# prints it whole.
#
# Run from the repository root as
#   SDRAY=<sdray> COMPARE=<bench compare tool> TMPDIR=build/tmp sh tests/bench/test_bench_scenes.sh
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${COMPARE:?set COMPARE to build/bench/scenes/compare}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_bench_scenes.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT

modes="on_demand compatible"
if ! OUT=$T/out IMG=$T/img BENCH_SIZE=24x18 BENCH_RAYS=1 MODES=$modes \
  SDRAY=$SDRAY COMPARE=$COMPARE sh bench/scenes/run.sh >"$T/table" 2>"$T/err"; then
  echo "FAIL: bench/scenes/run.sh failed:"
  cat "$T/err"
  exit 1
fi
nscenes=$(ls scenes/bench/*.sds | wc -l)
want=$(( (nscenes + 1) * 2 ))
awk -v want="$want" -v nscenes="$nscenes" -v modes="$modes" -F'|' '
  function fail(msg) { print "FAIL: " msg; bad++ }
  function pct(s) { gsub(/[ %]/, "", s); return s + 0 }
  /^\| scene / || /^\|---/ { next }
  /^\| / {
    rows++
    scene = $2; mode = $3; gsub(/ /, "", scene); gsub(/ /, "", mode)
    seen[mode]++
    if ($4 + 0 <= 0 || $5 + 0 <= 0) fail(scene " " mode ": CPU times " $4 "/" $5)
    w2 = pct($7)
    if (w2 < 0 || w2 > 100) fail(scene " " mode ": within 2/255 is " $7)
    if ($8 + 0 < 0 || $8 + 0 > 255 || $9 + 0 < 0) fail(scene " " mode ": steps " $8 " " $9)
    split($11, m, "/")
    total = pct($10) + pct(m[1]) + pct(m[2]) + pct(m[3])
    # each share is rounded to 0.1%
    if (total > 0 && (total < 99.7 || total > 100.3))
      fail(scene " " mode ": the rays add up to " total "%: " $10 " + " $11)
    if ($12 + 0 < 0) fail(scene " " mode ": samples per ray " $12)
    next
  }
  /median speed-up/ { medians++ }
  END {
    if (rows != want) fail(rows " rows, want " want " (" nscenes " scenes and the warehouse, 2 modes)")
    n = split(modes, ms, " ")
    for (i = 1; i <= n; i++)
      if (seen[ms[i]] != nscenes + 1) fail("mode " ms[i] ": " seen[ms[i]] + 0 " rows")
    if (medians != n) fail(medians + 0 " summary lines, want " n)
    if (bad) exit 1
    print "test_bench_scenes: " rows " rows, every ray accounted for"
  }' "$T/table" || { cat "$T/table"; exit 1; }
# the image strips of the on-demand runs, one per scene
strips=$(ls "$T/img"/scenes-*.png 2>/dev/null | wc -l)
[ "$strips" -eq $((nscenes + 1)) ] || { echo "FAIL: $strips image strips, want $((nscenes + 1))"; exit 1; }
