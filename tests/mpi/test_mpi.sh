#!/bin/sh
# test_mpi.sh: sdray-mpi under mpirun.
#  - with 2 and 3 ranks (1 thread each) the march and compatible images equal sdray's, the
#    on-demand image is within the bound of docs/sdray.md; --stats covers every rank's tiles;
#  - frames are handed out and written with POV-Ray's names;
#  - a rank's failure (a bad --region) and a rank killed mid-render end the job with a clear
#    error, a non-zero exit and no image (not even a temporary file).
#
# Run from the repository root as
#   SDRAY=<sdray> SDRAY_MPI=<sdray-mpi> CROPDIFF=<cropdiff> TMPDIR=build/tmp sh tests/mpi/test_mpi.sh
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${SDRAY_MPI:?set SDRAY_MPI to the sdray-mpi binary}"
: "${CROPDIFF:?set CROPDIFF to build/tests/sdray/rel/tools/cropdiff}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_mpi.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
. tests/sdray/lib.sh
SMALL=tests/sdray/cli/small.sds
ANIM=tests/sdray/farm/anim.sds
# containers often forbid the cross-memory attach of Open MPI's shared-memory transport
export OMPI_MCA_btl_vader_single_copy_mechanism=none
MPIRUN="mpirun --allow-run-as-root --oversubscribe"

same() {
  if out=$("$CROPDIFF" "$1" "$2" 2>&1); then ok; else fail "$3: $out"; fi
}

# mode, options: compatible small and coarse (its closure is costly)
for spec in "march|-s 40x30 -r 4" "compatible|-s 24x18 -r 1 --threshold 0.15"; do
  m=${spec%%|*} o=${spec#*|}
  # shellcheck disable=SC2086
  "$SDRAY" -q -t 1 -m $m $o -o "$T/$m.exr" "$SMALL" || fail "$m: sdray"
  for np in 2 3; do
    # shellcheck disable=SC2086
    $MPIRUN -np $np "$SDRAY_MPI" -q -t 1 --tile 8x8 -m $m $o --stats="$T/$m-$np.json" \
      -o "$T/$m-$np.exr" "$SMALL" >"$T/log" 2>&1 || fail "$m, $np ranks: $(cat "$T/log")"
    same "$T/$m.exr" "$T/$m-$np.exr" "$m, $np ranks against one process"
    [ "$(grep -c '"rank": ' "$T/$m-$np.json")" -eq "$np" ] && ok ||
      fail "$m, $np ranks: --stats per rank: $(cat "$T/$m-$np.json")"
  done
done
# every rank rendered tiles, and the tiles' rays add up to the image's
grep -q '"rays": 4800,' "$T/march-3.json" && ok || fail "march, 3 ranks: rays $(grep '"rays"' "$T/march-3.json")"
[ "$(grep -c '"tiles": [1-9]' "$T/march-3.json")" -ge 3 ] && ok ||
  fail "march, 3 ranks: a rank without tiles: $(grep '"rank"' "$T/march-3.json")"

# on-demand: every rank's trees answer in their own order: within 2 x threshold
"$SDRAY" -q -t 1 -m on-demand -s 40x30 -r 1 -o "$T/od.exr" "$SMALL" || fail "on-demand: sdray"
$MPIRUN -np 2 "$SDRAY_MPI" -q -t 1 --tile 16x16 -m on-demand -s 40x30 -r 1 -o "$T/od-2.exr" \
  "$SMALL" >"$T/log" 2>&1 || fail "on-demand, 2 ranks: $(cat "$T/log")"
if out=$("$CROPDIFF" --tol 0.03 "$T/od.exr" "$T/od-2.exr" 2>&1); then ok; else
  fail "on-demand, 2 ranks, beyond 2 x threshold: $out"; fi

# frames across ranks, named as sdray names them, equal to sdray's frames; a crop of each
$MPIRUN -np 2 "$SDRAY_MPI" -q -t 1 -m march --tile 12x6 --frames 1-3 -r 1 -o "$T/f.exr" "$ANIM" \
  >"$T/log" 2>&1 || fail "frames: $(cat "$T/log")"
"$SDRAY" -q -t 1 -m march --frames 1-3 -r 1 -o "$T/g.exr" "$ANIM" || fail "frames: sdray"
for f in 1 2 3; do same "$T/g$f.exr" "$T/f$f.exr" "frame $f, 2 ranks against sdray"; done
$MPIRUN -np 2 "$SDRAY_MPI" -q -t 1 -m march --tile 5x5 --region 3,2,20,15 -r 1 -o "$T/crop.exr" \
  "$ANIM" >"$T/log" 2>&1 || fail "--region: $(cat "$T/log")"
"$SDRAY" -q -t 1 -m march -r 1 -o "$T/whole.exr" "$ANIM" || fail "sdray whole"
same "$T/whole.exr" "$T/crop.exr" "a --region across 2 ranks"

# a failure on a rank: the job ends with the rank's message, nothing written
$MPIRUN -np 2 "$SDRAY_MPI" -q -t 1 --region 0,0,50,10 -o "$T/bad.exr" "$SMALL" >"$T/log" 2>&1
rc=$?
[ "$rc" -ne 0 ] && grep -q "sdray-mpi: error: rank 0: .*not inside the 32x24 image" "$T/log" &&
  [ -z "$(ls -A "$T" | grep bad)" ] && ok || fail "bad region: exit $rc, $(cat "$T/log")"
$MPIRUN -np 2 "$SDRAY_MPI" -q --no-such-option "$SMALL" >"$T/log" 2>&1
rc=$?
[ "$rc" -eq 2 ] && grep -q "unknown option '--no-such-option'" "$T/log" && ok ||
  fail "a usage error: exit $rc, $(cat "$T/log")"

# a rank killed mid-render: mpirun ends the job, no image, no temporary file
mkdir "$T/kill"
$MPIRUN -np 2 "$SDRAY_MPI" -q -t 1 -m march -s 800x600 -r 16 -o "$T/kill/out.exr" "$SMALL" \
  >"$T/kill.log" 2>&1 &
job=$!
victim=""
i=0
while [ -z "$victim" ] && [ $i -lt 300 ]; do # up to 30 s for mpirun to start the ranks
  sleep 0.1
  i=$((i + 1))
  for p in $(pgrep -P "$job" 2>/dev/null); do
    tr '\0' '\n' <"/proc/$p/environ" 2>/dev/null | grep -q '^OMPI_COMM_WORLD_RANK=1$' &&
      victim=$p
  done
done
if [ -n "$victim" ]; then
  sleep 1 # mid-render: the ranks have their tiles
  kill -9 "$victim"
  wait "$job"
  rc=$?
  [ "$rc" -ne 0 ] && [ -z "$(ls -A "$T/kill")" ] && ok ||
    fail "a killed rank: exit $rc, files: $(ls -A "$T/kill"), $(cat "$T/kill.log")"
  grep -q "exited on signal 9" "$T/kill.log" && ok || fail "a killed rank: no message: $(cat "$T/kill.log")"
else
  kill "$job" 2>/dev/null
  wait "$job"
  fail "could not find rank 1 of the job to kill"
fi

echo "test_mpi: $checks checks passed, $fails failed"
[ "$fails" -eq 0 ]
