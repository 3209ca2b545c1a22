#!/bin/sh
# bench/paper/run.sh: the paper's Tables 1 and 2 and Figure 4 on scenes/warehouse.sds, all modes
# in one run on this machine and thread count (make bench-paper; docs/results.md has the
# figures). Prints Markdown tables on stdout, writes $OUT/results.json and side-by-side images
# (marched | interpolated | heat map of the difference) to $IMG.
#
# Every sd-tree row is rendered twice: once timed ($THREADS threads), once with --compare (every
# interpolated ray marched too, for the per-ray errors of the paper) on $CTHREADS threads to save
# time (compatible trees do not depend on it; on-demand ones differ by a few samples: the
# samples and cracks printed are the timed run's). Speed-up = march CPU time / mode CPU time
# (the paper's definition; the machine is shared, and CPU time is less disturbed by the other
# load than wall time), both measured here; wall times are printed too.
#
# Environment: SDRAY       the sdray binary (make bench-paper sets it)
#              SIDEBYSIDE  the side-by-side tool (make bench-paper builds it)
#              LABEL       the labelling tool for the pictures (make bench-paper builds it)
#              BENCH_SIZE  image size, default 800x600 (e.g. 200x150 for a quick run)
#              BENCH_RAYS  rays per pixel, default 9
#              THREADS     default 1 (the paper's timings are single-threaded); the 2-thread
#                          table is always run as well
#              CTHREADS    threads of the --compare runs, default 2
#              TUNE        sd-tree options of the tuned rows, default
#                          "--depth 44 --weight-color 0.5 --weight-opacity 0.5"
#              OUT         default build/bench/paper;  IMG  default docs/img
#              SKIP_COMPARE=1 with CMP_OUT=DIR: time only, and take the --compare results
#                          (errors) from an earlier run's DIR (same size, options, CTHREADS)
# The machine is shared: the load average is printed with every row; report it.
set -eu
SDRAY=${SDRAY:?set SDRAY to the sdray binary}
SIDEBYSIDE=${SIDEBYSIDE:?set SIDEBYSIDE to the sidebyside tool}
LABEL=${LABEL:?set LABEL to the label tool}
HEAT="colour difference (white: 0.03 or more)"
SIZE=${BENCH_SIZE:-800x600}
[ -n "$SIZE" ] || SIZE=800x600
RAYS=${BENCH_RAYS:-9}
THREADS=${THREADS:-1}
CTHREADS=${CTHREADS:-2}
TUNE=${TUNE:-"--paper --depth 44 --weight-color 0.5 --weight-opacity 0.5"}
OUT=${OUT:-build/bench/paper}
IMG=${IMG:-docs/img}
SCENE=scenes/warehouse.sds
SKIP_COMPARE=${SKIP_COMPARE:-0}
CMP_OUT=${CMP_OUT:-$OUT}
mkdir -p "$OUT" "$IMG"

load() { cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo "?"; }
# json FIELD FILE: the first numeric value of "FIELD" (sdray writes one field per line)
json() { sed -n "s/^ *\"$1\": \([0-9.e+-]*\),*$/\1/p" "$2" | head -n 1; }
# jsonall FIELD FILE: every value, one per line
jsonall() { sed -n "s/^ *\"$1\": \([0-9.e+-]*\),*$/\1/p" "$2"; }
calc() { awk "BEGIN { printf \"$1\", $2 }"; }

# render NAME THREADS ARGS...: one sdray run; stats in $OUT/NAME.json, image $OUT/NAME.exr
# render NAME THREADS ARGS...: one sdray run; stats in $OUT/NAME.json, image $OUT/NAME.exr, the
# process's CPU seconds (user + sys) in $OUT/NAME.cpu and $CPU
render() {
  rn=$1; rt=$2; shift 2
  LOAD_BEFORE=$(load)
  /usr/bin/time -f "%U %S" -o "$OUT/$rn.time" \
    "$SDRAY" -q -s "$SIZE" -r "$RAYS" -t "$rt" --stats="$OUT/$rn.json" -o "$OUT/$rn.exr" \
    "$@" "$SCENE" 2>"$OUT/$rn.log" || {
    echo "run.sh: error: sdray $* failed:" >&2; cat "$OUT/$rn.log" >&2; exit 1; }
  CPU=$(awk '{ printf "%.2f", $1 + $2 }' "$OUT/$rn.time")
  echo "$CPU" >"$OUT/$rn.cpu"
}
cpu() { cat "$OUT/$1.cpu"; }

echo "machine: $(uname -m), $(nproc) cores, $(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -n 1)"
echo "sdray $($SDRAY --version | cut -d' ' -f2); $SCENE at ${SIZE}x$RAYS; threads $THREADS; tuned rows: $TUNE"
echo

# ---- march --------------------------------------------------------------------------------
render march "$THREADS" --mode march
T_MARCH=$(cpu march)
W_MARCH=$(json seconds "$OUT/march.json")
RAYS_SHOT=$(json rays "$OUT/march.json")
L_MARCH=$LOAD_BEFORE

# row LABEL NAME ARGS...: timed run + compare run, one Markdown row; fields saved for JSON
JSON_ROWS=""
row() {
  label=$1; name=$2; shift 2
  render "$name" "$THREADS" "$@"
  secs=$(cpu "$name"); wall=$(json seconds "$OUT/$name.json"); l1=$LOAD_BEFORE
  [ "$SKIP_COMPARE" = 1 ] || render "$name-cmp" "$CTHREADS" --compare "$@"
  f=$CMP_OUT/$name-cmp.json
  ft=$OUT/$name.json
  speed=$(calc "%.2f" "$T_MARCH / $secs")
  samples=$(json samples "$ft"); rps=$(calc "%.1f" "$RAYS_SHOT / $samples")
  eca=$(json err_color_avg "$f"); ecm=$(json err_color_max "$f")
  eoa=$(json err_opacity_avg "$f"); eom=$(json err_opacity_max "$f")
  pl=$(json pct_cracked_leaves "$ft"); pr=$(json pct_cracked_rays "$ft")
  interp=$(json interpolated "$ft"); dep=$(json marched_depth "$ft")
  li=$(json locate_interpolate_us_per_ray "$ft"); ss=$(json sample_seconds "$ft")
  lis=$(json locate_interpolate_seconds "$ft")
  peak=$(json tree_peak_bytes "$ft"); rss=$(json peak_rss_kb "$ft")
  printf "| %s | %s | %.5f | %.5f | %.5f | %.5f | %s | %.3f | %.3f | %s | %s | %s | %.2f | %.2f | %.2f | %.2f | %.3f | %.1f | %s | %s |\n" \
    "$label" "$speed" "$eca" "$ecm" "$eoa" "$eom" "$samples" "$pl" "$pr" "$rps" "$interp" "$dep" \
    "$secs" "$wall" "$ss" "$lis" "$li" "$(calc "%.1f" "$peak / 1048576")" "$(calc "%.0f" "$rss / 1024")" "$l1"
  JSON_ROWS="$JSON_ROWS${JSON_ROWS:+,
}    {\"row\": \"$label\", \"name\": \"$name\", \"cpu_seconds\": $secs, \"wall_seconds\": $wall, \"speedup\": $speed, \"err_color_avg\": $eca, \"err_color_max\": $ecm, \"err_opacity_avg\": $eoa, \"err_opacity_max\": $eom, \"samples\": $samples, \"pct_cracked_leaves\": $pl, \"pct_cracked_rays\": $pr, \"rays_per_sample\": $rps, \"interpolated\": $interp, \"marched_depth\": $dep, \"locate_interpolate_us_per_ray\": $li, \"sample_seconds\": $ss, \"tree_peak_bytes\": $peak, \"peak_rss_kb\": $rss}"
}

echo "### Table 1 (and Table 2's rows): ${SIZE}x$RAYS, distance threshold 0.015, $THREADS thread(s)"
echo
echo "| algorithm | speed-up (CPU) | colour err avg | colour err max | opacity err avg | opacity err max | ray samples | % final leaves cracked | % rays by cracked leaves | rays shot / sample | interpolated | marched (depth) | CPU s | wall s | sampling s | locate+interp s | locate+interp us/ray | tree peak MiB | peak RSS MiB | load |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
printf "| ray marching | 1 | 0 | 0 | 0 | 0 | %s | - | - | 1 | 0 | %s | %.2f | %.2f | %.2f | 0 | 0 | 0 | - | %s |\n" \
  "$RAYS_SHOT" "$RAYS_SHOT" "$T_MARCH" "$W_MARCH" "$W_MARCH" "$L_MARCH"
# shellcheck disable=SC2086
row "compatible, two-pass" compatible --mode compatible $TUNE
# shellcheck disable=SC2086
row "on-demand, one-pass" od1 --mode on-demand --passes 1 $TUNE
# shellcheck disable=SC2086
row "on-demand, two-pass" od2 --mode on-demand --passes 2 $TUNE
# shellcheck disable=SC2086
row "on-demand, three-pass" od3 --mode on-demand --passes 3 $TUNE
# shellcheck disable=SC2086
row "none (no compatibility)" none --mode none $TUNE
row "on-demand, one-pass, paper's parameters (weights 1, depth 40)" od1-paper --paper --mode on-demand
# sdray's own defaults (display tolerance, resolution limit, budget, line space from the eye)
row "on-demand, one-pass, sdray's defaults (no option)" od1-default --mode on-demand
echo
OD1_SECS=$(cpu od1)
OD1_PEAK=$(json tree_peak_bytes "$OUT/od1.json")

# ---- Figure 4: the threshold sweep ----------------------------------------------------------
echo "### Figure 4: distance threshold sweep (on-demand, one-pass, tuned weights and depth)"
echo
echo "| threshold | colour err avg | colour err max | opacity err avg | opacity err max | ray samples | speed-up | image |"
echo "|---|---|---|---|---|---|---|---|"
FIG_JSON=""
for thr in 0.015 0.035 0.05; do
  if [ "$thr" = 0.015 ]; then n=od1; else
    # shellcheck disable=SC2086
    render "thr$thr" "$THREADS" --mode on-demand $TUNE --threshold "$thr"
    # shellcheck disable=SC2086
    [ "$SKIP_COMPARE" = 1 ] ||
      render "thr$thr-cmp" "$CTHREADS" --mode on-demand $TUNE --threshold "$thr" --compare
    n=thr$thr
  fi
  f=$CMP_OUT/$n-cmp.json
  png=$IMG/paper-fig4-thr$thr.png
  "$SIDEBYSIDE" "$OUT/march.exr" "$OUT/$n.exr" "$png" >/dev/null
  "$LABEL" "$png" "$png" "ray marched|on-demand one pass, threshold $thr|$HEAT"
  printf "| %s | %.5f | %.5f | %.5f | %.5f | %s | %.2f | %s |\n" "$thr" \
    "$(json err_color_avg "$f")" "$(json err_color_max "$f")" "$(json err_opacity_avg "$f")" \
    "$(json err_opacity_max "$f")" "$(json samples "$OUT/$n.json")" \
    "$(calc "%.2f" "$T_MARCH / $(cpu "$n")")" "$png"
  FIG_JSON="$FIG_JSON${FIG_JSON:+, }{\"threshold\": $thr, \"err_color_avg\": $(json err_color_avg "$f"), \"err_color_max\": $(json err_color_max "$f"), \"samples\": $(json samples "$OUT/$n.json")}"
done
"$SIDEBYSIDE" "$OUT/march.exr" "$OUT/compatible.exr" "$IMG/paper-compatible.png" >/dev/null
"$LABEL" "$IMG/paper-compatible.png" "$IMG/paper-compatible.png" \
  "ray marched|compatible two-pass, threshold 0.015|$HEAT"
echo

# ---- 2 threads --------------------------------------------------------------------------------
echo "### The same at 2 threads (the trees shared by the threads)"
echo
echo "| algorithm | wall s, $THREADS thread(s) | wall s, 2 threads | CPU s, 2 threads | speed-up (wall), $THREADS | speed-up (wall), 2 | speed-up (CPU), 2 | wall $THREADS / wall 2 | CPU 2 / CPU $THREADS | load |"
echo "|---|---|---|---|---|---|---|---|---|---|"
render march-t2 2 --mode march
T2_MARCH=$(json seconds "$OUT/march-t2.json")
C2_MARCH=$(cpu march-t2)
printf "| ray marching | %.2f | %.2f | %.2f | 1 | 1 | 1 | %.2f | %.2f | %s |\n" "$W_MARCH" "$T2_MARCH" "$C2_MARCH" \
  "$(calc "%.2f" "$W_MARCH / $T2_MARCH")" "$(calc "%.2f" "$C2_MARCH / $(cpu march)")" "$LOAD_BEFORE"
T2_JSON=""
for n in compatible od1 od2 od3; do
  case $n in
    compatible) a="--mode compatible" ;;
    od1) a="--mode on-demand --passes 1" ;;
    od2) a="--mode on-demand --passes 2" ;;
    od3) a="--mode on-demand --passes 3" ;;
  esac
  # shellcheck disable=SC2086
  render "$n-t2" 2 $a $TUNE
  s1=$(json seconds "$OUT/$n.json"); s2=$(json seconds "$OUT/$n-t2.json"); c2=$(cpu "$n-t2")
  printf "| %s | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %.2f | %s |\n" "$n" "$s1" "$s2" "$c2" \
    "$(calc "%.2f" "$W_MARCH / $s1")" "$(calc "%.2f" "$T2_MARCH / $s2")" \
    "$(calc "%.2f" "$C2_MARCH / $c2")" "$(calc "%.2f" "$s1 / $s2")" \
    "$(calc "%.2f" "$c2 / $(cpu "$n")")" "$LOAD_BEFORE"
  T2_JSON="$T2_JSON${T2_JSON:+, }{\"name\": \"$n\", \"wall_1\": $s1, \"wall_2\": $s2, \"cpu_2\": $c2, \"speedup_wall_1\": $(calc "%.3f" "$W_MARCH / $s1"), \"speedup_wall_2\": $(calc "%.3f" "$T2_MARCH / $s2")}"
done
echo
DIFF12=$("$SIDEBYSIDE" "$OUT/od1.exr" "$OUT/od1-t2.exr" "$OUT/od1-1vs2threads.png")
DIFFC=$("$SIDEBYSIDE" "$OUT/compatible.exr" "$OUT/compatible-t2.exr" "$OUT/compatible-1vs2threads.png")
DIFFM=$("$SIDEBYSIDE" "$OUT/march.exr" "$OUT/march-t2.exr" "$OUT/march-1vs2threads.png")
echo "1 vs 2 threads, on-demand one-pass (order-dependent by design): ${DIFF12#*: }"
echo "1 vs 2 threads, compatible: ${DIFFC#*: }"
echo "1 vs 2 threads, march: ${DIFFM#*: }"
echo

# ---- cache budget -----------------------------------------------------------------------------
BUDGET_MB=$(calc "%.3f" "$OD1_PEAK / 4 / 1048576")
# shellcheck disable=SC2086
render od1-cache "$THREADS" --mode on-demand $TUNE --cache-mb "$BUDGET_MB"
# shellcheck disable=SC2086
[ "$SKIP_COMPARE" = 1 ] ||
  render od1-cache-cmp "$CTHREADS" --mode on-demand $TUNE --cache-mb "$BUDGET_MB" --compare
CS=$(cpu od1-cache)
echo "### Cache budget: a quarter of the unbounded tree's peak ($BUDGET_MB MiB of $(calc "%.2f" "$OD1_PEAK / 1048576") MiB), on-demand one-pass"
echo
echo "| budget | CPU s | speed-up | fraction of the unbounded speed-up | samples | resamples | prunes | marched (not final) | colour err avg / max | tree peak MiB |"
echo "|---|---|---|---|---|---|---|---|---|---|"
printf "| unbounded | %.2f | %.2f | 1 | %s | 0 | 0 | 0 | %.5f / %.5f | %.2f |\n" "$OD1_SECS" \
  "$(calc "%.2f" "$T_MARCH / $OD1_SECS")" "$(json samples "$OUT/od1.json")" \
  "$(json err_color_avg "$CMP_OUT/od1-cmp.json")" "$(json err_color_max "$CMP_OUT/od1-cmp.json")" \
  "$(calc "%.2f" "$OD1_PEAK / 1048576")"
printf "| %s MiB | %.2f | %.2f | %.2f | %s | %s | %s | %s | %.5f / %.5f | %.2f |\n" "$BUDGET_MB" \
  "$CS" "$(calc "%.2f" "$T_MARCH / $CS")" "$(calc "%.3f" "$OD1_SECS / $CS")" \
  "$(json new_samples "$OUT/od1-cache.json")" "$(json resamples "$OUT/od1-cache.json")" \
  "$(json prunes "$OUT/od1-cache.json")" "$(json marched_not_final "$OUT/od1-cache.json")" \
  "$(json err_color_avg "$CMP_OUT/od1-cache-cmp.json" 2>/dev/null)" \
  "$(json err_color_max "$CMP_OUT/od1-cache-cmp.json" 2>/dev/null)" \
  "$(calc "%.2f" "$(json tree_peak_bytes "$OUT/od1-cache.json") / 1048576")"
echo

# ---- a camera path: the tree kept across frames -----------------------------------------------
# A pan (the eye fixed, look_at moving) shoots lines through the same eye point, so the tree
# holds most of them already; a moving eye shoots new lines everywhere (its row shows the cost).
camera_path() {
  cname=$1; what=$2; shift 2
  # shellcheck disable=SC2086
  render "$cname" "$THREADS" --mode on-demand $TUNE --frames 3 "$@"
  FS=$(jsonall seconds "$OUT/$cname.json" | tail -n 3 | tr '\n' ' ')
  FN=$(jsonall new_samples "$OUT/$cname.json" | tr '\n' ' ')
  f0=${FS%% *}
  i=0
  for s in $FS; do
    ns=$(echo "$FN" | cut -d' ' -f$((i + 1)))
    printf "| %s | %d | %.2f | %s | %.2fx |\n" "$what" "$i" "$s" "$ns" "$(calc "%.2f" "$f0 / $s")"
    i=$((i + 1))
  done
}
echo "### A camera path (3 frames, one tree kept across them), on-demand one-pass"
echo
echo "| path | frame | wall s | new samples | faster than frame 0 |"
echo "|---|---|---|---|---|"
camera_path pan "pan: look_at += <4, 0, 0> per frame" --look-step 4,0,0
PAN_FS=$FS
camera_path dolly "eye and look_at += <1, 0.5, 0> per frame" --camera-step 1,0.5,0
echo

cat >"$OUT/results.json" <<EOF
{
  "size": "$SIZE", "rays_per_pixel": $RAYS, "threads": $THREADS, "tune": "$TUNE",
  "march_cpu_seconds": $T_MARCH, "march_wall_seconds": $W_MARCH, "march_wall_seconds_2_threads": $T2_MARCH, "rays": $RAYS_SHOT,
  "rows": [
$JSON_ROWS
  ],
  "figure4": [$FIG_JSON],
  "two_threads": [$T2_JSON],
  "cache": {"budget_mb": $BUDGET_MB, "cpu_seconds": $CS, "unbounded_cpu_seconds": $OD1_SECS},
  "pan_frames_seconds": "$PAN_FS", "moving_eye_frames_seconds": "$FS"
}
EOF
echo "JSON: $OUT/results.json; images: $IMG/paper-*.png (marched | interpolated | heat map, scale 0.03)"
