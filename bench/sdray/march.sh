#!/bin/sh
# bench/sdray/march.sh: the brute-force ray marcher on the warehouse (scenes/warehouse.sds)
# against POV-Ray 3.7 rendering bench/peer/warehouse-peer.pov with the same eye rays
# (+A0.0 +AM1 +R3: 9 supersamples per pixel), both on 2 threads, in the same run.
# Prints one table row per render: wall and CPU time, time per eye ray and per march step.
#
# Environment: SDRAY    the sdray binary (make bench sets it)
#              SIZES    image sizes, default "200x150 800x600"
#              THREADS  default 2
#              POVRAY   default povray; SKIP_POV=1 skips POV-Ray entirely
#              SKIP_POV_800=1  skips POV-Ray at 800x600 (it takes about 15 minutes)
#              PEER     the peer scene, default bench/peer/warehouse-peer.pov
#              OUT      where the images go, default build/bench
# The machine is shared: the load average is printed before every render; report it.
set -eu
SDRAY=${SDRAY:?set SDRAY to the sdray binary}
SIZES=${SIZES:-"200x150 800x600"}
THREADS=${THREADS:-2}
POVRAY=${POVRAY:-povray}
PEER=${PEER:-bench/peer/warehouse-peer.pov}
OUT=${OUT:-build/bench}
SCENE=scenes/warehouse.sds
mkdir -p "$OUT"

load() { cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo "?"; }

# run CMD..., print "wall user+sys" seconds (POSIX sh has no float arithmetic: awk does it)
timed() {
  t0=$(date +%s.%N)
  /usr/bin/time -f "%U %S" -o "$OUT/.time" "$@" >"$OUT/.log" 2>&1 || {
    echo "march.sh: error: command failed: $*" >&2; tail -n 20 "$OUT/.log" >&2; exit 1; }
  t1=$(date +%s.%N)
  awk -v a="$t0" -v b="$t1" '{ printf "%.2f %.2f\n", b - a, $1 + $2 }' "$OUT/.time"
}

json() { sed -n "s/^ *\"$1\": \([0-9.e+-]*\),*$/\1/p" "$2"; }

echo "machine: $(uname -m), $(nproc) cores, $(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -n 1)"
echo "sdray: $($SDRAY --version 2>&1 | head -n 1); scene $SCENE; threads $THREADS"
echo
echo "| renderer | size | rays/px | wall s | CPU s | eye rays | ns/ray (wall) | march steps | ns/step (wall x threads) | ns/step (CPU) | load before |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for size in $SIZES; do
  w=${size%x*}; h=${size#*x}
  l=$(load)
  set -- $(timed "$SDRAY" -q -m march -s "$size" -r 9 -t "$THREADS" --stats="$OUT/sdray-$size.json" \
    -o "$OUT/sdray-$size.png" "$SCENE")
  wall=$1; cpu=$2
  rays=$(json rays "$OUT/sdray-$size.json"); steps=$(json steps "$OUT/sdray-$size.json")
  secs=$(json seconds "$OUT/sdray-$size.json")
  awk -v s="$size" -v wall="$wall" -v cpu="$cpu" -v r="$rays" -v st="$steps" -v sec="$secs" \
    -v t="$THREADS" -v l="$l" 'BEGIN { printf "| sdray march | %s | 9 | %s | %s | %d | %.0f | %d | %.1f | %.1f | %s |\n",
      s, wall, cpu, r, 1e9 * sec / r, st, 1e9 * sec * t / st, 1e9 * cpu / st, l }'
  echo "$wall $cpu" >"$OUT/.sdray-$size"
  if [ "${SKIP_POV:-0}" = 1 ] || { [ "$size" = 800x600 ] && [ "${SKIP_POV_800:-0}" = 1 ]; }; then
    continue
  fi
  if ! command -v "$POVRAY" >/dev/null 2>&1; then
    echo "march.sh: $POVRAY not found (tools/deps.sh peer); skipping POV-Ray" >&2
    continue
  fi
  l=$(load)
  set -- $(timed "$POVRAY" "+I$PEER" "+O$OUT/pov-$size.png" "+W$w" "+H$h" +A0.0 +AM1 +R3 \
    "+WT$THREADS" -D +FN)
  # POV-Ray shoots one first-pass ray per pixel (and an extra row and column) plus 9
  # supersamples: count the 9 x pixels that match sdray's rays
  read -r sdwall sdcpu <"$OUT/.sdray-$size"
  awk -v s="$size" -v wall="$1" -v cpu="$2" -v r="$((w * h * 9))" -v l="$l" \
    -v sw="$sdwall" -v sc="$sdcpu" 'BEGIN {
      printf "| POV-Ray 3.7 | %s | 9 (+1) | %s | %s | %d | %.0f | - | - | - | %s |\n", s, wall, cpu, r, 1e9 * wall / r, l
      printf "| speed-up sdray vs POV | %s | | %.1fx | %.1fx | | | | | | |\n", s, wall / sw, cpu / sc }'
done
echo
echo "images: $OUT/sdray-*.png, $OUT/pov-*.png"
