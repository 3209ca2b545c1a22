#!/bin/sh
# bench/scenes/run.sh: does rendering by interpolation pay on scenes nobody tuned it for?
# (make bench-scenes; docs/results.md, "Scenes nobody tuned for")
#
# Every scene of scenes/bench/ (and the warehouse as a control) is rendered on one thread by the
# march and by interpolation with sdray's DEFAULT settings (no tuning options), in the same run,
# back to back. Printed per scene and mode: the speed-up in CPU time (user + sys of the whole
# process, against the march of the same run), the pixel errors in 8-bit sRGB steps (fraction of
# pixels within 2 steps, largest step, pixels beyond 8 steps: bench/scenes/compare.c), how the
# rays meeting the media were answered (interpolated, marched at the resolution limit, marched for
# other reasons) and the samples per such ray. At the end: the median and smallest speed-up per
# mode. An image strip per scene (march, interpolated, difference x32) goes to $IMG.
#
# Environment: SDRAY, COMPARE  the binaries (make bench-scenes sets them)
#              BENCH_SIZE      WxH, default 400x300;  BENCH_RAYS  rays per pixel, default 4
#              SCENES          scene files, default scenes/bench/*.sds scenes/warehouse.sds
#              MODES           default "on_demand compatible"; each is `--mode M`, and
#                              on_demand2 / on_demand3 mean `--mode on_demand --passes 2 / 3`,
#                              spread means `--mode on_demand --error spread` (the paper's
#                              vertex spread within the tolerance instead of the surplus)
#              EXTRA           more sdray options for the interpolated runs (default none)
#              OUT             work folder, default build/bench/scenes
#              IMG             strip folder, default docs/img (IMG= to skip the strips)
#              TIMES           timed runs per render, the fastest counts (default 1)
# The machine may be shared: the load average is printed with every row; report it.
set -eu
SDRAY=${SDRAY:?set SDRAY to the sdray binary}
COMPARE=${COMPARE:?set COMPARE to the compare tool}
SIZE=${BENCH_SIZE:-400x300}
[ -n "$SIZE" ] || SIZE=400x300
RAYS=${BENCH_RAYS:-4}
[ -n "$RAYS" ] || RAYS=4
SCENES=${SCENES:-"$(ls scenes/bench/*.sds) scenes/warehouse.sds"}
MODES=${MODES:-"on_demand compatible"}
EXTRA=${EXTRA:-}
OUT=${OUT:-build/bench/scenes}
IMG=${IMG-docs/img}
TIMES=${TIMES:-1}
mkdir -p "$OUT"
[ -z "$IMG" ] || mkdir -p "$IMG"

load() { cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo "?"; }
# json FIELD FILE: the first numeric value of "FIELD" (sdray writes one field per line)
json() {
  v=$(sed -n "s/^ *\"$1\": \([0-9.e+-]*\),*$/\1/p" "$2" | head -n 1)
  echo "${v:-0}"
}

# render NAME ARGS...: sdray on $SCENE, one thread, fastest CPU time of $TIMES runs in $CPU;
# stats in $D/NAME.json, image $D/NAME.exr
render() {
  rn=$1; shift
  n=$TIMES; CPU=""
  while [ "$n" -gt 0 ]; do
    /usr/bin/time -f "%U %S" -o "$D/$rn.time" \
      "$SDRAY" -q -s "$SIZE" -r "$RAYS" -t 1 --stats="$D/$rn.json" -o "$D/$rn.exr" \
      "$@" "$SCENE" 2>"$D/$rn.log" || {
      echo "run.sh: error: sdray $* $SCENE failed:" >&2; cat "$D/$rn.log" >&2; exit 1; }
    c=$(awk '{ printf "%.3f", $1 + $2 }' "$D/$rn.time")
    if [ -z "$CPU" ] || awk -v a="$c" -v b="$CPU" 'BEGIN { exit !(a < b) }'; then CPU=$c; fi
    n=$((n - 1))
  done
}

echo "bench-scenes: $SIZE, $RAYS rays per pixel, 1 thread, default settings${EXTRA:+, $EXTRA}"
echo "$(uname -n), $(nproc) cores, $(date -u '+%Y-%m-%d %H:%M UTC')"
printf '\n| scene | mode | march CPU s | CPU s | speed-up | within 2/255 | max /255 | > 8/255 | interpolated | marched: resolution / eye / other | samples per ray | load |\n'
printf '|---|---|---|---|---|---|---|---|---|---|---|---|\n'
: >"$OUT/speedups"
for SCENE in $SCENES; do
  name=$(basename "$SCENE" .sds)
  D=$OUT/$name
  mkdir -p "$D"
  render march --mode march
  mcpu=$CPU
  for m in $MODES; do
    case $m in
      on_demand2) args="--mode on_demand --passes 2" ;;
      on_demand3) args="--mode on_demand --passes 3" ;;
      spread) args="--mode on_demand --error spread" ;;
      *) args="--mode $m" ;;
    esac
    l=$(load)
    # shellcheck disable=SC2086
    render "$m" $args $EXTRA
    strip=""
    [ -z "$IMG" ] || [ "$m" != on_demand ] || strip="$IMG/scenes-$name.png"
    # shellcheck disable=SC2086
    set -- $("$COMPARE" "$D/march.exr" "$D/$m.exr" $strip)
    within2=$6; worst=$8; over8=${10}
    j=$D/$m.json
    box=$(json rays_meeting_box "$j")
    interp=$(json interpolated "$j")
    res=$(json marched_resolution "$j")
    eye=$(json marched_eye_inside "$j")
    other=$(( $(json marched_depth "$j") + $(json marched_not_final "$j") + \
      $(json marched_clipped "$j") + $(json marched_cost "$j") ))
    samples=$(json new_samples "$j")
    sp=$(awk -v a="$mcpu" -v b="$CPU" 'BEGIN { printf "%.2f", a / b }')
    echo "$m $sp" >>"$OUT/speedups"
    awk -v s="$name" -v m="$m" -v mc="$mcpu" -v c="$CPU" -v sp="$sp" -v w2="$within2" \
      -v w="$worst" -v o8="$over8" -v box="$box" -v i="$interp" -v r="$res" -v e="$eye" \
      -v ot="$other" -v n="$samples" -v l="$l" 'BEGIN {
        pb = box > 0 ? 100 / box : 0
        printf "| %s | %s | %.2f | %.2f | %.2fx | %.2f%% | %d | %d | %.1f%% | %.1f%% / %.1f%% / %.1f%% | %.3f | %s |\n", s, m, mc, c, sp, 100 * w2, w, o8, i * pb, r * pb, e * pb, ot * pb,
          (box > 0 ? n / box : 0), l }'
  done
done
echo
for m in $MODES; do
  sort -k2 -g "$OUT/speedups" | awk -v m="$m" '$1 == m { v[n++] = $2 } END {
    if (n == 0) exit
    med = n % 2 ? v[int(n / 2)] : (v[n / 2 - 1] + v[n / 2]) / 2
    printf "%s: median speed-up %.2fx, smallest %.2fx, largest %.2fx over %d scenes\n", m, med, v[0], v[n - 1], n }'
done
