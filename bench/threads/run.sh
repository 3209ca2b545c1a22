#!/bin/sh
# bench/threads/run.sh: does rendering by interpolation scale with the cores? (make bench-threads;
# docs/results.md, "Threads: repeated, interleaved")
#
# The warehouse (by default) at the paper's size with the paper's tuned options, rendered by each
# mode at each thread count, TRIALS times. The renders of one mode are interleaved (trial 1:
# 1, 2, ... threads; trial 2: the reverse order; ...), so that a machine whose speed drifts
# during the run (a shared or virtual machine does) slows both ends of a ratio alike, and every
# ratio is taken within a trial. Printed per mode and thread count: the median wall and CPU
# seconds, the median over the trials of wall(1 thread) / wall(n) (with the smallest and largest
# trial), the median of CPU(n) / CPU(1), and whether the images of every render of the mode are
# bit-identical (the march and compatible mode must be; on demand the refinement depends on the
# order of the queries, so its images may differ in the last bits).
#
# Environment: SDRAY       the sdray binary (make bench-threads sets it)
#              SCENE       default scenes/warehouse.sds
#              BENCH_SIZE  default 800x600;  BENCH_RAYS  default 9
#              MODES       default "march od1 od2 od3 compatible" (odN: on demand, N passes)
#              MARCH_SIZE, MARCH_RAYS  the march's image, default 400x300 and 4: the march shares
#                          nothing between its threads, so its row is what this machine's cores
#                          give a perfectly parallel render (two virtual cores that are one
#                          physical core's hyperthreads give far less than 2x); smaller than
#                          the others', as it takes minutes at the paper's size
#              THREADS     thread counts, default "1 2" (the first is the base of the ratios)
#              TRIALS      default 3
#              TUNE        default "--paper --depth 44 --weight-color 0.5 --weight-opacity 0.5"
#              OUT         default build/bench/threads
# The load average is printed with every row: report it.
set -eu
SDRAY=${SDRAY:?set SDRAY to the sdray binary}
SCENE=${SCENE:-scenes/warehouse.sds}
SIZE=${BENCH_SIZE:-800x600}
[ -n "$SIZE" ] || SIZE=800x600
RAYS=${BENCH_RAYS:-9}
[ -n "$RAYS" ] || RAYS=9
MODES=${MODES:-"march od1 od2 od3 compatible"}
MARCH_SIZE=${MARCH_SIZE:-400x300}
MARCH_RAYS=${MARCH_RAYS:-4}
THREADS=${THREADS:-"1 2"}
TRIALS=${TRIALS:-3}
TUNE=${TUNE:-"--paper --depth 44 --weight-color 0.5 --weight-opacity 0.5"}
OUT=${OUT:-build/bench/threads}
mkdir -p "$OUT"
case $TRIALS in '' | *[!0-9]* | 0)
  echo "run.sh: error: TRIALS must be a positive integer, not '$TRIALS'" >&2; exit 2 ;; esac
for n in $THREADS; do
  case $n in '' | *[!0-9]* | 0)
    echo "run.sh: error: THREADS must list positive integers, not '$n'" >&2; exit 2 ;; esac
done

load() { cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo "?"; }
# median: the median of the numbers on stdin (one per line; the mean of the middle two if even)
median() {
  sort -g | awk '{ v[NR] = $1 } END { if (NR == 0) exit 1;
    if (NR % 2) printf "%.3f", v[(NR + 1) / 2]; else printf "%.3f", (v[NR / 2] + v[NR / 2 + 1]) / 2 }'
}
minmax() { sort -g | awk 'NR == 1 { lo = $1 } { hi = $1 } END { printf "%.2f-%.2f", lo, hi }'; }
reverse() { r=""; for x in "$@"; do r="$x${r:+ $r}"; done; echo "$r"; }

BASE=${THREADS%% *}
echo "bench-threads: $SCENE at ${SIZE}x$RAYS, options: $TUNE; threads: $THREADS; $TRIALS trials"
echo "$(uname -n), $(nproc) cores ($(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -n 1)), $(date -u '+%Y-%m-%d %H:%M UTC')"
echo
printf '| mode | threads | wall s (median) | CPU s (median) | wall %s / wall n (median; trials) | CPU n / CPU %s (median) | images | load |\n' \
  "$BASE" "$BASE"
printf '|---|---|---|---|---|---|---|---|\n'
for m in $MODES; do
  size=$SIZE rays=$RAYS label=$m
  case $m in
    march) args="--mode march" size=$MARCH_SIZE rays=$MARCH_RAYS label="march (${MARCH_SIZE}x$MARCH_RAYS)" ;;
    compatible) args="--mode compatible $TUNE" ;;
    od[1-9]) args="--mode on-demand --passes ${m#od} $TUNE" ;;
    *) echo "run.sh: error: unknown mode '$m' (march, compatible, od1, od2, ...)" >&2; exit 2 ;;
  esac
  D=$OUT/$m
  rm -rf "$D"
  mkdir -p "$D"
  order=$THREADS
  t=1
  while [ "$t" -le "$TRIALS" ]; do
    for n in $order; do
      # shellcheck disable=SC2086
      /usr/bin/time -f "%e %U %S" -o "$D/$t-$n.time" \
        "$SDRAY" -q -s "$size" -r "$rays" -t "$n" -o "$D/$t-$n.exr" $args "$SCENE" \
        2>"$D/$t-$n.log" || {
        echo "run.sh: error: sdray -t $n $args $SCENE failed:" >&2; cat "$D/$t-$n.log" >&2; exit 1; }
      load >"$D/$t-$n.load"
    done
    order=$(reverse $order)
    t=$((t + 1))
  done
  for n in $THREADS; do
    wall=$(for t in $(seq "$TRIALS"); do cut -d' ' -f1 "$D/$t-$n.time"; done | median)
    cpu=$(for t in $(seq "$TRIALS"); do awk '{ print $2 + $3 }' "$D/$t-$n.time"; done | median)
    # ratios wall|cpu: per trial, wall(base) / wall(n) or CPU(n) / CPU(base)
    ratios() {
      for t in $(seq "$TRIALS"); do
        awk -v what="$1" 'NR == FNR { w = $1; c = $2 + $3; next }
          { printf "%.4f\n", what == "wall" ? w / $1 : ($2 + $3) / c }' \
          "$D/$t-$BASE.time" "$D/$t-$n.time"
      done
    }
    sw=$(ratios wall | median)
    sr=$(ratios wall | minmax)
    cr=$(ratios cpu | median)
    same=identical
    for t in $(seq "$TRIALS"); do
      for k in $THREADS; do cmp -s "$D/1-$BASE.exr" "$D/$t-$k.exr" || same=differ; done
    done
    ld=$(for t in $(seq "$TRIALS"); do cat "$D/$t-$n.load"; done | minmax)
    printf '| %s | %s | %.2f | %.2f | %.2fx (%s) | %.2f | %s | %s |\n' "$label" "$n" "$wall" "$cpu" \
      "$sw" "$sr" "$cr" "$same" "$ld"
  done
done
echo
echo "Images: whether all $TRIALS x ($THREADS) renders of the mode are bit-identical files."
