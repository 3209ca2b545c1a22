#!/bin/sh
# bench/fig2/run.sh: the paper's Figure 2 argument measured (make bench-fig2; docs/results.md,
# "Figure 2: kd-tree against sd-tree"): each scene rendered with the sd-tree (on-demand, one
# pass, the tuned settings of Table 1) and with the kd-tree (sdray --index kdtree) at EQUAL
# SAMPLE COUNTS and at EQUAL CPU TIME, against the marched image: samples, CPU time, per-ray
# colour and opacity errors (--compare), crack-affected rays, and enlarged details as in the
# paper's Figure 2 (c, d).
#
# The kd-tree's threshold is found by a geometric bisection with full-size renders (no
# --compare): equal samples within $TOL % of the sd-tree's, equal CPU time (user + sys of the
# process) within $TOL %. Every render runs on 1 thread, so that CPU times compare fairly and the
# trees (samples, cracks) of the timed and the --compare run are the same.
#
# Crack-affected rays = rays answered by a leaf that has a finer neighbour across a face, now or
# when it answered, or that was split after it answered (the "cracked_answers" of
# sd_tree_cracks / sd_kdtree_cracks, both indexes alike); "at the answer" = the leaf was cracked
# when it answered ("hanging_answers": a kd-tree cell with a finer face neighbour; for the
# on-demand sd-tree always 0, as its test bisects such leaves before they answer).
#
# Environment: SDRAY       the sdray binary (make bench-fig2 sets it)
#              DETAIL      the detail tool (make bench-fig2 builds it)
#              BENCH_SIZE  image size, default 400x300 (800x600 is the paper's)
#              BENCH_RAYS  rays per pixel, default 4 (the paper: 9)
#              SCENES      default "warehouse cathedral" (scenes/*.sds)
#              TUNE        sd-tree options of both indexes, default
#                          "--depth 44 --weight-color 0.5 --weight-opacity 0.5"
#              THRESHOLD   the sd-tree's threshold, default 0.015
#              TOL         the match tolerance in percent, default 5
#              TIMES       time every render without --compare this many times and keep the
#                          fastest (default 1; 3 makes the CPU-time match robust to the load)
#              CROP        detail size WxH in pixels, default a quarter of the width and height
#              OUT         default build/bench/fig2;  IMG  default docs/img
# The machine is shared: the load average is printed with every row; report it.
set -eu
SDRAY=${SDRAY:?set SDRAY to the sdray binary}
DETAIL=${DETAIL:?set DETAIL to the detail tool}
LABEL=${LABEL:?set LABEL to the label tool}
ROWS="rows: the whole image (the detail framed in red); the detail, enlarged; its colour difference against the march (white: 0.03 or more)"
SIZE=${BENCH_SIZE:-400x300}
[ -n "$SIZE" ] || SIZE=400x300
RAYS=${BENCH_RAYS:-4}
SCENES=${SCENES:-"warehouse cathedral"}
TUNE=${TUNE:-"--paper --depth 44 --weight-color 0.5 --weight-opacity 0.5"}
THR=${THRESHOLD:-0.015}
TOL=${TOL:-5}
TIMES=${TIMES:-1}
OUT=${OUT:-build/bench/fig2}
IMG=${IMG:-docs/img}
W=${SIZE%x*}; H=${SIZE#*x}
CROP=${CROP:-$((W / 4))x$((H / 4))}
CW=${CROP%x*}; CH=${CROP#*x}
mkdir -p "$OUT" "$IMG"

load() { cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo "?"; }
# json FIELD FILE: the first numeric value of "FIELD" (sdray writes one field per line)
json() { sed -n "s/^ *\"$1\": \([0-9.e+-]*\),*$/\1/p" "$2" | head -n 1; }
calc() { awk "BEGIN { printf \"$1\", $2 }"; }

# render NAME ARGS...: one sdray run of $SCENE on 1 thread ($TIMES runs unless NAME ends in
# -cmp: the fastest counts; single-threaded runs give the same image and stats); stats in
# $D/NAME.json, image $D/NAME.exr, the process's CPU seconds (user + sys) in $D/NAME.cpu and
# $CPU, load in $D/NAME.load
render() {
  rn=$1; shift
  load >"$D/$rn.load"
  n=1
  case $rn in *-cmp) ;; *) n=$TIMES ;; esac
  CPU=""
  while [ "$n" -gt 0 ]; do
    /usr/bin/time -f "%U %S" -o "$D/$rn.time" \
      "$SDRAY" -q -s "$SIZE" -r "$RAYS" -t 1 --stats="$D/$rn.json" -o "$D/$rn.exr" \
      "$@" "$SCENE" 2>"$D/$rn.log" || {
      echo "run.sh: error: sdray $* $SCENE failed:" >&2; cat "$D/$rn.log" >&2; exit 1; }
    c=$(awk '{ printf "%.2f", $1 + $2 }' "$D/$rn.time")
    if [ -z "$CPU" ] || awk -v a="$c" -v b="$CPU" 'BEGIN { exit !(a < b) }'; then CPU=$c; fi
    n=$((n - 1))
  done
  echo "$CPU" >"$D/$rn.cpu"
}

# kd T: a timed kd-tree render at threshold T (once per threshold); sets KD to its name and
# appends "T samples cpu" to $D/probes
kd() {
  KD=kd-$1
  if [ ! -e "$D/$KD.cpu" ]; then
    # shellcheck disable=SC2086
    render "$KD" --index kdtree --mode on_demand $TUNE --threshold "$1"
    echo "$1 $(json samples "$D/$KD.json") $(cat "$D/$KD.cpu")" >>"$D/probes"
  fi
}

# metric KIND NAME: samples or CPU seconds of a timed run
metric() {
  if [ "$1" = samples ]; then json samples "$D/$2.json"; else cat "$D/$2.cpu"; fi
}

# search KIND TARGET: the kd-tree threshold whose KIND (samples | cpu) is within TOL % of TARGET
# (both fall as the threshold grows): bracket, then bisect geometrically (at most 10 probes
# after the bracket). Sets BEST to the run closest to the target.
search() {
  kind=$1; target=$2
  lo=$THR; kd "$lo"
  i=0
  while awk -v m="$(metric "$kind" "$KD")" -v t="$target" 'BEGIN { exit !(m < t) }' && [ $i -lt 8 ]; do
    lo=$(calc "%.6g" "$lo / 2"); kd "$lo"; i=$((i + 1))
  done
  hi=$(calc "%.6g" "$lo * 2"); kd "$hi"
  i=0
  while awk -v m="$(metric "$kind" "$KD")" -v t="$target" 'BEGIN { exit !(m > t) }' && [ $i -lt 8 ]; do
    lo=$hi; hi=$(calc "%.6g" "$hi * 2"); kd "$hi"; i=$((i + 1))
  done
  BEST=""; bestd=""
  i=0
  while :; do
    for t in $lo $hi; do
      m=$(metric "$kind" "kd-$t")
      d=$(calc "%.6f" "($m > $target ? $m - $target : $target - $m) / $target * 100")
      if [ -z "$bestd" ] || awk -v a="$d" -v b="$bestd" 'BEGIN { exit !(a < b) }'; then
        BEST=kd-$t; bestd=$d; BESTT=$t
      fi
    done
    if awk -v a="$bestd" -v b="$TOL" 'BEGIN { exit !(a <= b) }' || [ $i -ge 10 ]; then break; fi
    mid=$(calc "%.6g" "sqrt($lo * $hi)")
    [ "$mid" = "$lo" ] || [ "$mid" = "$hi" ] && break
    kd "$mid"
    if awk -v m="$(metric "$kind" "$KD")" -v t="$target" 'BEGIN { exit !(m > t) }'; then lo=$mid; else hi=$mid; fi
    i=$((i + 1))
  done
  BESTD=$(calc "%.1f" "$bestd")
}

# row LABEL TIMED COMPARED THRESHOLD: one Markdown row from a timed run and its --compare run
row() {
  ft=$D/$2.json; fc=$D/$3.json
  secs=$(cat "$D/$2.cpu")
  ans=$(json interpolated "$fc")
  ca=$(json cracked_answers "$fc"); ha=$(json hanging_answers "$fc")
  printf "| %s | %s | %s | %.2f | %.2f | %.5f | %.5f | %.5f | %.5f | %s (%.2f %%) | %s | %.2f | %s |\n" \
    "$1" "$4" "$(json samples "$ft")" "$secs" "$(calc "%.2f" "$T_MARCH / $secs")" \
    "$(json err_color_avg "$fc")" "$(json err_color_max "$fc")" \
    "$(json err_opacity_avg "$fc")" "$(json err_opacity_max "$fc")" \
    "$ca" "$(json pct_cracked_rays "$fc")" "$ha" \
    "$(json pct_cracked_leaves "$fc")" "$(cat "$D/$2.load")"
  JSON_ROWS="$JSON_ROWS${JSON_ROWS:+,
}    {\"scene\": \"$NAME\", \"row\": \"$1\", \"threshold\": $4, \"samples\": $(json samples "$ft"), \"cpu_seconds\": $secs, \"err_color_avg\": $(json err_color_avg "$fc"), \"err_color_max\": $(json err_color_max "$fc"), \"err_opacity_avg\": $(json err_opacity_avg "$fc"), \"err_opacity_max\": $(json err_opacity_max "$fc"), \"cracked_answers\": $ca, \"hanging_answers\": $ha, \"interpolated\": $ans}"
}

echo "machine: $(uname -m), $(nproc) cores, $(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -n 1)"
echo "sdray $($SDRAY --version | cut -d' ' -f2); ${SIZE}x$RAYS; 1 thread; CPU time: the fastest of $TIMES; both indexes: on_demand, one pass, $TUNE; sd-tree threshold $THR; match tolerance $TOL %"
echo
JSON_ROWS=""
for NAME in $SCENES; do
  SCENE=scenes/$NAME.sds
  D=$OUT/$NAME
  rm -rf "$D"; mkdir -p "$D"
  render march --mode march
  T_MARCH=$CPU
  # shellcheck disable=SC2086
  render sd --mode on_demand --passes 1 $TUNE --threshold "$THR"
  T_SD=$CPU; S_SD=$(json samples "$D/sd.json")
  # shellcheck disable=SC2086
  render sd-cmp --mode on_demand --passes 1 $TUNE --threshold "$THR" --compare

  search samples "$S_SD"; KS=$BEST; KST=$BESTT; KSD=$BESTD
  search cpu "$T_SD"; KT=$BEST; KTT=$BESTT; KTD=$BESTD
  for k in "$KS" "$KT" "kd-$THR"; do
    [ -e "$D/$k-cmp.json" ] && continue
    # shellcheck disable=SC2086
    render "$k-cmp" --index kdtree --mode on_demand $TUNE --threshold "${k#kd-}" --compare
  done

  echo "### $NAME (${SIZE}x$RAYS, march CPU $T_MARCH s, load $(cat "$D/march.load"))"
  echo
  echo "| index | threshold | samples | CPU s | speed-up (CPU) | colour err avg | colour err max | opacity err avg | opacity err max | crack-affected rays (% of answers) | cracked at the answer | % final leaves cracked | load |"
  echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
  printf "| ray marching | - | %s | %.2f | 1 | 0 | 0 | 0 | 0 | - | - | - | %s |\n" \
    "$(json rays "$D/march.json")" "$T_MARCH" "$(cat "$D/march.load")"
  row "sd-tree (on-demand, one pass)" sd sd-cmp "$THR"
  row "kd-tree, equal samples ($KSD % off)" "$KS" "$KS-cmp" "$KST"
  row "kd-tree, equal CPU time ($KTD % off)" "$KT" "$KT-cmp" "$KTT"
  row "kd-tree, the sd-tree's threshold" "kd-$THR" "kd-$THR-cmp" "$THR"
  echo
  echo "kd-tree probes (threshold, samples, CPU s): $(sort -g "$D/probes" | tr '\n' ';' | sed 's/;/; /g')"
  echo
  "$DETAIL" "$IMG/fig2-$NAME-samples.png" "$CW" "$CH" "$D/$KS.exr" "$D/sd.exr" "$D/march.exr" kd |
    sed "s|^|equal samples, the kd-tree's worst detail: |"
  "$DETAIL" "$IMG/fig2-$NAME-samples-sdworst.png" "$CW" "$CH" "$D/$KS.exr" "$D/sd.exr" \
    "$D/march.exr" sd | sed "s|^|equal samples, the sd-tree's worst detail: |"
  "$DETAIL" "$IMG/fig2-$NAME-time.png" "$CW" "$CH" "$D/$KT.exr" "$D/sd.exr" "$D/march.exr" kd |
    sed "s|^|equal CPU time, the kd-tree's worst detail: |"
  for v in samples samples-sdworst time; do
    case $v in time) kd="kd-tree, equal CPU time" ;; *) kd="kd-tree, equal samples" ;; esac
    "$LABEL" "$IMG/fig2-$NAME-$v.png" "$IMG/fig2-$NAME-$v.png" \
      "$kd|sd-tree (on-demand, one pass)|ray marched" "$ROWS"
  done
  echo
done

cat >"$OUT/results.json" <<EOF
{
  "size": "$SIZE", "rays_per_pixel": $RAYS, "threads": 1, "tune": "$TUNE", "threshold": $THR,
  "tolerance_pct": $TOL,
  "rows": [
$JSON_ROWS
  ]
}
EOF
echo "JSON: $OUT/results.json; images: $IMG/fig2-*.png (kd-tree | sd-tree | marched; details x scale; heat maps of |difference| at 0.03)"
