#!/bin/sh
# bench/pov/run.sh: sdray --mode march against POV-Ray 3.7 on the POV-Ray media scenes of
# scenes/pov/ (each NAME.pov rendered by povray, its NAME.sds -- the same file plus sdray's
# render settings -- by sdray), on bench/pov/df3.pov (density files, generated here by
# gen_grids) and on the peer warehouse (POV-Ray: bench/peer/warehouse-peer.pov, sdray:
# scenes/warehouse-peer.sds). The same eye rays: one per pixel through its centre (POV-Ray -A).
# Prints one table row per scene: the mean absolute difference per channel in 8-bit sRGB
# levels, the PSNR, the largest difference, and the CPU time (user + system) of each renderer,
# both on one thread.
#
# Environment: SDRAY    the sdray binary (make bench-pov sets it)
#              IMGDIFF  the image comparison tool (make bench-pov sets it)
#              GEN_GRIDS  the density file generator (make bench-pov sets it)
#              BENCH_SIZE  default 200x150
#              POVRAY   default povray
#              PEER     the peer scene, default bench/peer/warehouse-peer.pov (PEER= skips it)
#              OUT      where the images go, default build/bench/pov
# The machine may be shared: the load average is printed first; CPU times are what counts.
set -eu
SDRAY=${SDRAY:?set SDRAY to the sdray binary}
IMGDIFF=${IMGDIFF:?set IMGDIFF to the imgdiff binary}
GEN_GRIDS=${GEN_GRIDS:?set GEN_GRIDS to the gen_grids binary}
SIZE=${BENCH_SIZE:-200x150}
POVRAY=${POVRAY:-povray}
PEER=${PEER-bench/peer/warehouse-peer.pov}
OUT=${OUT:-build/bench/pov}
W=${SIZE%x*}
H=${SIZE#*x}
mkdir -p "$OUT"
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo '?'), size ${W}x${H}, 1 ray per pixel, 1 thread"

cpu() { # run CMD..., print its user + system CPU seconds
  /usr/bin/time -f "%U %S" -o "$OUT/.time" "$@" >"$OUT/.log" 2>&1 || {
    echo "bench/pov: failed: $*" >&2
    cat "$OUT/.log" >&2
    exit 1
  }
  awk '{ printf "%.2f", $1 + $2 }' "$OUT/.time"
}

printf '| %-14s | %-22s | %6s | %7s | %4s | %8s | %8s |\n' scene "mean abs diff R G B" all \
  "PSNR dB" max "POV CPU" "sdray" 
printf '|%s|%s|%s|%s|%s|%s|%s|\n' ---------------- ------------------------ -------- \
  --------- ------ ---------- ----------
row() { # name pov sds
  tp=$(cpu "$POVRAY" +I"$2" +L"$(dirname "$2")" +O"$OUT/$1-pov.png" +W"$W" +H"$H" -A -D +FN +WT1)
  ts=$(cpu "$SDRAY" -q -t 1 -s "${W}x${H}" -r 1 -m march -o "$OUT/$1-sdray.png" "$3")
  set -- "$1" $("$IMGDIFF" "$OUT/$1-sdray.png" "$OUT/$1-pov.png")
  printf '| %-14s | %6s %6s %6s   | %6s | %7s | %4s | %7ss | %7ss |\n' "$1" "$2" "$3" "$4" "$5" \
    "$6" "$7" "$tp" "$ts"
}
for f in scenes/pov/*.pov; do
  b=$(basename "$f" .pov)
  row "$b" "$f" "scenes/pov/$b.sds"
done
# the density files and the scene that reads them side by side, as both renderers look for them
mkdir -p "$OUT/df3"
cp bench/pov/df3.pov bench/pov/df3.sds "$OUT/df3/"
"$GEN_GRIDS" smoke 48 "$OUT/df3/df3-smoke.df3" --frequency 4
"$GEN_GRIDS" sphere 32 "$OUT/df3/df3-sphere.df3"
row df3 "$OUT/df3/df3.pov" "$OUT/df3/df3.sds"
if [ -n "$PEER" ]; then
  row warehouse-peer "$PEER" scenes/warehouse-peer.sds
fi
echo "images: $OUT/NAME-pov.png, $OUT/NAME-sdray.png"
