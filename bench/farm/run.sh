#!/bin/sh
# bench/farm/run.sh: what splitting a render across processes costs and gains (make bench-farm;
# docs/results.md, "Beyond one machine"). Prints three Markdown tables on stdout:
#  1. sdray-mpi with 1 and 2 ranks (1 thread each) against sdray: wall and CPU time of the march
#     and of on-demand one-pass, and the images against sdray's;
#  2. the price of splitting line space: on-demand one-pass with the image cut into 1, 4, 16 and
#     64 tiles, each rendered by its own process with its own tree (as a farm would), against
#     one whole-image tree: samples and CPU time; and the same 16 tiles all starting from the
#     tree of one coarse pass over the whole image (--save-tree / --load-tree);
#  3. frame ranges against the whole sequence: a 24-frame pan and a 24-frame dolly rendered in
#     ranges of 24, 4 and 1 frames (one process per range), compatible and on-demand: samples
#     taken, CPU time, and every frame against the same frame of the whole sequence.
#
# Environment: SDRAY, SDRAY_MPI, SDRAY_MERGE, CROPDIFF (make bench-farm sets them)
#              FARM_SIZE   table 1 and 2 image size, default 800x600 (the issue's)
#              FARM_RAYS   rays per pixel, default 9
#              FRAME_SIZE  table 3 image size (on-demand), default 160x120; FRAME_RAYS default 1
#              CFRAME_SIZE table 3 image size of compatible mode, default 48x36 (its 4D closure
#                          takes ~40,000 samples a frame even there on the warehouse)
#              FRAMES      frames of the sequences, default 24
#              PRE_SIZE    the coarse pass of table 2, default a quarter of FARM_SIZE per side,
#                          1 ray per pixel
#              TUNE        on-demand options, default "--depth 44 --weight-color 0.5
#                          --weight-opacity 0.5" (as bench-paper's tuned rows)
#              OUT         default build/bench/farm
#              SKIP=1,2,3  tables to leave out
# Times: wall seconds from --stats; CPU = user + sys of the process tree (/usr/bin/time). The
# machine may be shared: the load average before each row is printed; report it.
set -eu
SDRAY=${SDRAY:?set SDRAY}
SDRAY_MPI=${SDRAY_MPI:?set SDRAY_MPI}
SDRAY_MERGE=${SDRAY_MERGE:?set SDRAY_MERGE}
CROPDIFF=${CROPDIFF:?set CROPDIFF}
SIZE=${FARM_SIZE:-800x600}
[ -n "$SIZE" ] || SIZE=800x600
RAYS=${FARM_RAYS:-9}
[ -n "$RAYS" ] || RAYS=9
FSIZE=${FRAME_SIZE:-160x120}
[ -n "$FSIZE" ] || FSIZE=160x120
FRAYS=${FRAME_RAYS:-1}
CFSIZE=${CFRAME_SIZE:-48x36}
[ -n "$CFSIZE" ] || CFSIZE=48x36
FRAMES=${FRAMES:-24}
TUNE=${TUNE:-"--depth 44 --weight-color 0.5 --weight-opacity 0.5"}
OUT=${OUT:-build/bench/farm}
SKIP=${SKIP:-}
SCENE=scenes/warehouse.sds
W=${SIZE%x*} H=${SIZE#*x}
PRE=${PRE_SIZE:-$((W / 4))x$((H / 4))}
OD="--mode on-demand --passes 1 $TUNE"
export OMPI_MCA_btl_vader_single_copy_mechanism=none
MPIRUN="mpirun --allow-run-as-root --oversubscribe"
mkdir -p "$OUT"

load() { cut -d' ' -f1 /proc/loadavg 2>/dev/null || echo "?"; }
json() { grep -o "\"$1\": [0-9.e+-]*" "$2" | head -n 1 | sed 's/.*: //'; }
jsonsum() { grep -o "\"$1\": [0-9.e+-]*" "$2" | sed 's/.*: //' | awk '{ s += $1 } END { printf "%.0f", s }'; }
calc() { awk "BEGIN { printf \"$1\", $2 }"; }
cpu() { awk '{ printf "%.2f", $1 + $2 }' "$1"; }
diffmax() { "$CROPDIFF" "$1" "$2" | sed 's/^max_abs_diff \([^ ]*\) mean_abs_diff \([^ ]*\).*/\1 (mean \2)/'; }
skip() { case ",$SKIP," in *",$1,"*) return 0 ;; esac; return 1; }
# timed NAME CMD...: run, CPU seconds in $OUT/NAME.time
timed() {
  n=$1
  shift
  /usr/bin/time -f "%U %S" -o "$OUT/$n.time" "$@" 2>"$OUT/$n.log" || {
    echo "run.sh: error: $* failed:" >&2; cat "$OUT/$n.log" >&2; exit 1; }
}

echo "machine: $(uname -m), $(nproc) cores, $(sed -n 's/^model name[^:]*: //p' /proc/cpuinfo | head -n 1)"
echo "sdray $($SDRAY --version | cut -d' ' -f2); $(mpirun --version 2>/dev/null | head -n 1); $SCENE"
echo

# ---- 1. MPI ---------------------------------------------------------------------------------
if ! skip 1; then
  echo "### sdray-mpi, 1 thread per rank ($SCENE, ${SIZE}x$RAYS)"
  echo
  echo "| mode | run | wall s | CPU s | speed-up (wall) over 1 rank | image against sdray | load before |"
  echo "|---|---|---|---|---|---|---|"
  for m in march od; do
    # shellcheck disable=SC2086
    case $m in march) opts="--mode march" label=march ;; od) opts=$OD label="on-demand one-pass" ;; esac
    l=$(load)
    # shellcheck disable=SC2086
    timed "$m-sdray" "$SDRAY" -q -t 1 -s "$SIZE" -r "$RAYS" $opts --stats="$OUT/$m-sdray.json" \
      -o "$OUT/$m-sdray.exr" "$SCENE"
    printf "| %s | sdray | %.2f | %s | - | - | %s |\n" "$label" "$(json seconds "$OUT/$m-sdray.json")" \
      "$(cpu "$OUT/$m-sdray.time")" "$l"
    w1=
    for np in 1 2; do
      l=$(load)
      # shellcheck disable=SC2086
      timed "$m-mpi$np" $MPIRUN -np $np "$SDRAY_MPI" -q -t 1 -s "$SIZE" -r "$RAYS" $opts \
        --stats="$OUT/$m-mpi$np.json" -o "$OUT/$m-mpi$np.exr" "$SCENE"
      w=$(json seconds "$OUT/$m-mpi$np.json")
      [ -n "$w1" ] || w1=$w
      printf "| %s | sdray-mpi, %d rank%s | %.2f | %s | %.2fx | %s | %s |\n" "$label" "$np" \
        "$([ "$np" = 1 ] || echo s)" "$w" "$(cpu "$OUT/$m-mpi$np.time")" "$(calc "%.2f" "$w1 / $w")" \
        "$(diffmax "$OUT/$m-sdray.exr" "$OUT/$m-mpi$np.exr")" "$l"
    done
  done
  echo
fi

# ---- 2. the price of splitting line space -------------------------------------------------
# tiles N: the image cut into a k x k grid, k*k = N, one sdray process per tile (own tree)
tiles() {
  n=$1 k=$2 tag=$3
  shift 3
  samples=0 cpus=0 secs=0 i=0 list=""
  y=0
  while [ $y -lt $k ]; do
    x=0
    while [ $x -lt $k ]; do
      r="$((W * x / k)),$((H * y / k)),$((W * (x + 1) / k)),$((H * (y + 1) / k))"
      # shellcheck disable=SC2086
      timed "t$tag-$i" "$SDRAY" -q -t 1 -s "$SIZE" -r "$RAYS" $OD --region "$r" "$@" \
        --stats="$OUT/t$tag-$i.json" -o "$OUT/t$tag-$i.exr" "$SCENE"
      samples=$((samples + $(json new_samples "$OUT/t$tag-$i.json")))
      cpus=$(calc "%.2f" "$cpus + $(cpu "$OUT/t$tag-$i.time")")
      list="$list $OUT/t$tag-$i.exr"
      i=$((i + 1))
      x=$((x + 1))
    done
    y=$((y + 1))
  done
  # shellcheck disable=SC2086
  "$SDRAY_MERGE" -q -o "$OUT/t$tag.exr" $list
}
if ! skip 2; then
  echo "### The price of splitting line space: on-demand one-pass, one tree per tile (${SIZE}x$RAYS)"
  echo
  [ -s "$OUT/od-sdray.exr" ] || {
    # shellcheck disable=SC2086
    timed od-sdray "$SDRAY" -q -t 1 -s "$SIZE" -r "$RAYS" $OD --stats="$OUT/od-sdray.json" \
      -o "$OUT/od-sdray.exr" "$SCENE"; }
  [ -s "$OUT/march-sdray.exr" ] || timed march-sdray "$SDRAY" -q -t 1 -s "$SIZE" -r "$RAYS" \
    --mode march -o "$OUT/march-sdray.exr" "$SCENE"
  s1=$(json new_samples "$OUT/od-sdray.json")
  c1=$(cpu "$OUT/od-sdray.time")
  echo "| tiles | trees | samples | samples / one tree | CPU s | CPU / one tree | merged image against the march | against the one-tree image | load before |"
  echo "|---|---|---|---|---|---|---|---|---|"
  printf "| 1 | 1 | %s | 1.00 | %s | 1.00 | %s | - | - |\n" "$s1" "$c1" \
    "$(diffmax "$OUT/march-sdray.exr" "$OUT/od-sdray.exr")"
  for k in 2 4 8; do
    l=$(load)
    tiles $((k * k)) $k $((k * k))
    printf "| %d | %d | %s | %.2f | %s | %.2f | %s | %s | %s |\n" $((k * k)) $((k * k)) "$samples" \
      "$(calc "%.2f" "$samples / $s1")" "$cpus" "$(calc "%.2f" "$cpus / $c1")" \
      "$(diffmax "$OUT/march-sdray.exr" "$OUT/t$((k * k)).exr")" \
      "$(diffmax "$OUT/od-sdray.exr" "$OUT/t$((k * k)).exr")" "$l"
  done
  # shared work: one coarse pass over the whole image, its tree loaded by every tile
  l=$(load)
  # shellcheck disable=SC2086
  timed pre "$SDRAY" -q -t 1 -s "$PRE" -r 1 $OD --save-tree "$OUT/pre" --stats="$OUT/pre.json" \
    -o "$OUT/pre.exr" "$SCENE"
  sp=$(json new_samples "$OUT/pre.json")
  cp=$(cpu "$OUT/pre.time")
  tiles 16 4 16s --load-tree "$OUT/pre"
  printf "| 16, after a %s x1 pass whose tree every tile loads | 16 | %s (pass %s + tiles %s) | %.2f | %s (pass %s) | %.2f | %s | %s | %s |\n" \
    "$PRE" "$((sp + samples))" "$sp" "$samples" "$(calc "%.2f" "($sp + $samples) / $s1")" \
    "$(calc "%.2f" "$cp + $cpus")" "$cp" "$(calc "%.2f" "($cp + $cpus) / $c1")" \
    "$(diffmax "$OUT/march-sdray.exr" "$OUT/t16s.exr")" "$(diffmax "$OUT/od-sdray.exr" "$OUT/t16s.exr")" "$l"
  echo
fi

# ---- 3. frame ranges ------------------------------------------------------------------------
if ! skip 3; then
  echo "### Frame ranges against the whole sequence ($FRAMES frames, $FRAYS ray per pixel, one process per range)"
  echo
  echo "| path | mode, size | frames per range | processes | samples taken | samples reused | CPU s | every frame against the whole sequence's | load before |"
  echo "|---|---|---|---|---|---|---|---|---|"
  for path in pan dolly; do
    case $path in
      pan) move="--look-step 1,0,0" what="pan: look_at += <1, 0, 0> per frame" ;;
      dolly) move="--camera-step 0,0,-0.2" what="dolly out: eye and look_at += <0, 0, -0.2> per frame" ;;
    esac
    for m in compatible on-demand; do
      case $m in
        compatible) mo="--mode compatible $TUNE" fs=$CFSIZE ;;
        *) mo=$OD fs=$FSIZE ;;
      esac
      for len in $FRAMES 4 1; do
        l=$(load)
        a=1 samples=0 reused=0 cpus=0 runs=0
        while [ $a -le "$FRAMES" ]; do
          b=$((a + len - 1))
          [ $b -le "$FRAMES" ] || b=$FRAMES
          # shellcheck disable=SC2086
          timed "f-$path-$m-$len-$a" "$SDRAY" -q -t 1 -s "$fs" -r "$FRAYS" $mo $move \
            --frames "$a-$b" --final-frame "$FRAMES" --stats="$OUT/f-$path-$m-$len-$a.json" \
            -o "$OUT/f-$path-$m-$len-.exr" "$SCENE"
          samples=$((samples + $(jsonsum new_samples "$OUT/f-$path-$m-$len-$a.json")))
          reused=$((reused + $(jsonsum reused_samples "$OUT/f-$path-$m-$len-$a.json")))
          cpus=$(calc "%.2f" "$cpus + $(cpu "$OUT/f-$path-$m-$len-$a.time")")
          runs=$((runs + 1))
          a=$((b + 1))
        done
        # every frame against the whole sequence's (the 24-frame range), the largest difference
        worst=0
        if [ "$len" != "$FRAMES" ]; then
          f=1
          while [ $f -le "$FRAMES" ]; do
            fn=$(printf "%0${#FRAMES}d" $f)
            d=$("$CROPDIFF" "$OUT/f-$path-$m-$FRAMES-$fn.exr" "$OUT/f-$path-$m-$len-$fn.exr" |
              sed 's/^max_abs_diff \([^ ]*\).*/\1/')
            worst=$(calc "%.9g" "($d > $worst) ? $d : $worst")
            f=$((f + 1))
          done
          verdict=$([ "$worst" = 0 ] && echo "identical" || echo "max |diff| $worst")
        else
          verdict="-"
        fi
        printf "| %s | %s, %s | %d | %d | %s | %s | %s | %s | %s |\n" "$what" "$m" "$fs" "$len" "$runs" \
          "$samples" "$reused" "$cpus" "$verdict" "$l"
      done
    done
  done
  echo
fi
