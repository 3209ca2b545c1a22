#!/bin/sh
# test_farm.sh: the work a render farm splits: crops (--region, --region-frac) and their
# assembly (sdray-merge), frames of an animation (--frames, the clock), trees kept in a range.
#  - crops of march and compatible renders are the same pixels as the whole render; EXR crops
#    keep the whole image as the display window and the crop as the data window (exrheader);
#    PNG crops hold the crop; merged crops give the whole image back (EXR and PNG);
#  - on-demand crops differ from the whole render by less than the stated bound;
#  - sdray-merge refuses overlaps, gaps and crops of other renders, writing nothing;
#  - frames: POV-Ray's names, the clock's values, a range's frames identical to the same frames
#    of the whole sequence (march, compatible), trees kept across a range unless the smoke moves,
#    --save-tree / --load-tree between ranges.
#
# Run from the repository root as
#   SDRAY=<sdray> SDRAY_MERGE=<sdray-merge> CROPDIFF=<cropdiff> TMPDIR=build/tmp sh tests/sdray/test_farm.sh
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${SDRAY_MERGE:?set SDRAY_MERGE to the sdray-merge binary}"
: "${CROPDIFF:?set CROPDIFF to build/tests/sdray/rel/tools/cropdiff}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_farm.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
. tests/sdray/lib.sh
SMALL=tests/sdray/cli/small.sds
ANIM=tests/sdray/farm/anim.sds
DRIFT=tests/sdray/farm/drift.sds
# march at 40x30, 4 rays; compatible smaller and with a coarse threshold: the compatible closure
# of the small scene is costly (and the ASan build runs this too)
R="-q -s 40x30 -r 4 -t 2 -m march"
C="-q -s 24x18 -r 1 -t 2 --threshold 0.15"

# same WHOLE PART: PART's pixels equal WHOLE's (bit-identical values)
same() {
  if out=$("$CROPDIFF" "$1" "$2" 2>&1); then ok; else fail "$3: $out"; fi
}
# window FILE WHICH "(X0 Y0) - (X1 Y1)": an EXR window as exrheader prints it
window() {
  got=$(exrheader "$1" | sed -n "s/^$2 (type box2i): //p")
  [ "$got" = "$3" ] && ok || fail "$1: $2 is '$got', want '$3'"
}
# json FIELD FILE: every numeric value of FIELD, one per line
jsonall() { grep -o "\"$1\": [0-9.e+-]*" "$2" | sed 's/.*: //'; }

# ---- crops --------------------------------------------------------------------------------
# crops MODE OPTIONS W H CROP CROP CROP: three crops that tile the W x H image (on no tile grid)
# are the whole render's pixels, and merge back into it
crops() {
  m=$1 o=$2 w=$3 h=$4
  shift 4
  # shellcheck disable=SC2086
  "$SDRAY" $o -m $m -o "$T/$m.exr" "$SMALL" || fail "$m: whole render"
  i=0
  for r in "$@"; do
    # shellcheck disable=SC2086
    "$SDRAY" $o -m $m --region $r -o "$T/$m-c$i.exr" "$SMALL" 2>"$T/err" ||
      fail "$m --region $r: $(cat "$T/err")"
    same "$T/$m.exr" "$T/$m-c$i.exr" "$m crop $r against the whole render"
    i=$((i + 1))
  done
  window "$T/$m-c2.exr" displayWindow "(0 0) - ($((w - 1)) $((h - 1)))"
  "$SDRAY_MERGE" -q -o "$T/$m-merged.exr" "$T/$m-c0.exr" "$T/$m-c2.exr" "$T/$m-c1.exr" 2>"$T/err" ||
    fail "$m: sdray-merge: $(cat "$T/err")"
  same "$T/$m.exr" "$T/$m-merged.exr" "$m: the merged crops against the whole render"
  same "$T/$m-merged.exr" "$T/$m.exr" "$m: the whole render against the merged crops"
  window "$T/$m-merged.exr" dataWindow "(0 0) - ($((w - 1)) $((h - 1)))"
}
crops march "$R" 40 30 0,0,40,11 0,11,17,30 17,11,40,30
window "$T/march-c2.exr" dataWindow "(17 11) - (39 29)"
# compatible: the conforming mesh depends on every ray, so a crop refines for the whole image
crops compatible "$C" 24 18 0,0,24,7 0,7,10,18 10,7,24,18
window "$T/compatible-c1.exr" dataWindow "(0 7) - (9 17)"
exrheader "$T/march-c1.exr" | grep -q 'sdrayJob (type string): "sdray .*; scene tests/sdray/cli/small.sds; size 40x30; rays 4; mode march"' &&
  ok || fail "a crop's sdrayJob attribute: $(exrheader "$T/march-c1.exr" | grep sdrayJob)"

# the fractional form: pixel floor(f * size), as POV-Ray's +SC0.25 +EC0.5 +SR0.1 +ER1.0
# shellcheck disable=SC2086
"$SDRAY" $R --region-frac 0.25,0.1,0.5,1 -o "$T/frac.exr" "$SMALL" || fail "--region-frac"
window "$T/frac.exr" dataWindow "(10 3) - (19 29)"
same "$T/march.exr" "$T/frac.exr" "--region-frac crop against the whole render"

# PNG: the file holds the crop; merging PNG crops gives the whole PNG's pixels
# shellcheck disable=SC2086
"$SDRAY" $R -o "$T/whole.png" "$SMALL" || fail "whole PNG"
# shellcheck disable=SC2086
"$SDRAY" $R --region 0,0,40,20 -o "$T/p0.png" "$SMALL" &&
  # shellcheck disable=SC2086
  "$SDRAY" $R --region 0,20,40,30 -o "$T/p1.png" "$SMALL" || fail "PNG crops"
d=$("$CROPDIFF" "$T/whole.png" "$T/p1.png") && case $d in *"part 40x10+0+20 of 40x30"*) ok ;;
  *) fail "PNG crop: $d" ;; esac || fail "PNG crop against the whole PNG: $d"
"$SDRAY_MERGE" -q -o "$T/pm.png" "$T/p1.png" "$T/p0.png" && same "$T/whole.png" "$T/pm.png" \
  "merged PNG crops against the whole PNG" || fail "sdray-merge of PNG crops"

# on-demand: each crop has its own tree and answers in its own order. The bound stated in
# docs/sdray.md: every channel of every pixel within 2 x threshold of the whole render's
# (both are interpolants of final leaves, whose vertices differ by at most the threshold).
# shellcheck disable=SC2086
"$SDRAY" $R -m on-demand --threshold 0.015 -o "$T/od.exr" "$SMALL" || fail "on-demand render"
for r in 0,0,20,30 20,0,40,30; do
  # shellcheck disable=SC2086
  "$SDRAY" $R -m on-demand --threshold 0.015 --region $r -o "$T/od-$r.exr" "$SMALL" ||
    fail "on-demand --region $r"
  if out=$("$CROPDIFF" --tol 0.03 "$T/od.exr" "$T/od-$r.exr" 2>&1); then ok; else
    fail "on-demand crop $r beyond the bound 2 x 0.015: $out"; fi
done

# the kd-tree: a ray's final cell depends on that cell's corners alone, so crops are exact too
# shellcheck disable=SC2086
"$SDRAY" $R -m on-demand --index kdtree -o "$T/kd.exr" "$SMALL" &&
  # shellcheck disable=SC2086
  "$SDRAY" $R -m on-demand --index kdtree --region 13,7,40,22 -o "$T/kd-c.exr" "$SMALL" ||
  fail "kd-tree renders"
same "$T/kd.exr" "$T/kd-c.exr" "a kd-tree crop against the whole kd-tree render"

# ---- sdray-merge refuses ------------------------------------------------------------------
refused() { # refused WHAT PATTERN CROPS...
  what=$1 pat=$2
  shift 2
  rm -f "$T/bad.exr"
  "$SDRAY_MERGE" -q -o "$T/bad.exr" "$@" 2>"$T/err"
  rc=$?
  if [ "$rc" -eq 1 ] && grep -q "$pat" "$T/err" && [ ! -e "$T/bad.exr" ]; then ok; else
    fail "sdray-merge, $what: exit $rc, '$(cat "$T/err")', output $(ls "$T/bad.exr" 2>&1)"; fi
}
refused "a gap" "the crops leave a gap: 437 of the 40x30 picture's pixels are in no crop, the first at 17,11" \
  "$T/march-c0.exr" "$T/march-c1.exr"
# shellcheck disable=SC2086
"$SDRAY" $R --region 10,5,30,20 -o "$T/mid.exr" "$SMALL" || fail "middle crop"
refused "an overlap" "overlap (at pixel 10,5 of the picture)" \
  "$T/march-c0.exr" "$T/march-c1.exr" "$T/march-c2.exr" "$T/mid.exr"
"$SDRAY" -q -s 40x30 -r 1 -t 2 -m march --region 17,11,40,30 -o "$T/r1.exr" "$SMALL" || fail "1-ray crop"
refused "another render" "do not belong together: they were rendered differently" \
  "$T/march-c0.exr" "$T/march-c1.exr" "$T/r1.exr"
"$SDRAY" -q -s 41x30 -r 4 -t 2 -m march --region 17,11,41,30 -o "$T/wide.exr" "$SMALL" || fail "wide crop"
refused "another size" "crops of pictures of different sizes" \
  "$T/march-c0.exr" "$T/march-c1.exr" "$T/wide.exr"
refused "EXR and PNG" "one is EXR, the other PNG" "$T/march-c0.exr" "$T/p1.png"
refused "a PNG without its place" "without its position in the picture" "$T/whole.png" "$T/p1.png"

# --region outside the image: a usage error before anything is rendered
# shellcheck disable=SC2086
"$SDRAY" $R --region 0,0,41,30 -o "$T/out.exr" "$SMALL" 2>"$T/err"
rc=$?
[ "$rc" -eq 2 ] && grep -q "not inside the 40x30 image" "$T/err" && [ ! -e "$T/out.exr" ] && ok ||
  fail "--region outside: exit $rc, $(cat "$T/err")"

# ---- frames and the clock -----------------------------------------------------------------
# POV-Ray's names: the frame number padded to the digits of the final frame
"$SDRAY" -q -t 2 -m march --frames 1-3 --final-frame 12 --stats="$T/names.json" -o "$T/n.png" "$ANIM" ||
  fail "--frames 1-3 --final-frame 12"
[ -s "$T/n01.png" ] && [ -s "$T/n02.png" ] && [ -s "$T/n03.png" ] && [ ! -e "$T/n.png" ] && ok ||
  fail "frame names: $(ls "$T" | grep '^n')"
# clock = (frame - 1) / 11 for frames 1..12 over the clock 0..1
[ "$(jsonall clock "$T/names.json" | tr '\n' ' ')" = "0 0.0909090909 0.181818182 " ] && ok ||
  fail "clocks of frames 1-3 of 1-12: $(jsonall clock "$T/names.json" | tr '\n' ' ')"
# --clock: one still image at that clock (the camera turns 30 degrees per clock unit)
"$SDRAY" --dump-scene --clock 3 "$ANIM" | grep -q "camera given location <-5, 0.5, [-0-9.e]*> look_at <0, 0, 0>" &&
  ok || fail "--clock 3: $("$SDRAY" --dump-scene --clock 3 "$ANIM" | grep camera)"
"$SDRAY" --dump-scene --frames 0-9 --initial-clock 2 --final-clock 11 --cyclic "$ANIM" >/dev/null &&
  ok || fail "--cyclic"
"$SDRAY" -q --clock 1 --frames 2 -o "$T/x.exr" "$ANIM" 2>"$T/err"
[ $? -eq 2 ] && grep -q "does not go with --frames" "$T/err" && ok || fail "--clock with --frames: $(cat "$T/err")"
"$SDRAY" -q --frames 5-8 --final-frame 6 -o "$T/x.exr" "$ANIM" 2>"$T/err"
[ $? -eq 2 ] && grep -q "is not inside the sequence 1-6" "$T/err" && ok || fail "range outside: $(cat "$T/err")"

# a range's frames are those of the whole sequence (march, compatible: the trees of a range do
# not change what a frame looks like). The camera moves: samples carry over between frames only
# in the box's line space (the default one is anchored at the eye, which moves)
for m in march compatible; do
  "$SDRAY" -q -t 2 -r 1 --threshold 0.15 --line-space box -m $m --frames 1-6 --stats="$T/$m-all.json" \
    -o "$T/$m-all.exr" "$ANIM" || fail "$m: frames 1-6"
  for range in 1-2 3-5 6-6; do
    "$SDRAY" -q -t 2 -r 1 --threshold 0.15 --line-space box -m $m --frames $range --final-frame 6 \
      -o "$T/$m-$range-.exr" "$ANIM" || fail "$m: frames $range"
  done
  for f in 1 2; do same "$T/$m-all$f.exr" "$T/$m-1-2-$f.exr" "$m: frame $f of 1-2"; done
  for f in 3 4 5; do same "$T/$m-all$f.exr" "$T/$m-3-5-$f.exr" "$m: frame $f of 3-5"; done
  same "$T/$m-all6.exr" "$T/$m-6-6-6.exr" "$m: frame 6 alone"
done
# the trees are kept across the frames (the smoke does not move): later frames take fewer samples
# than the first, and compatible reuses samples
case $(grep -o '"trees_kept": [a-z]*' "$T/compatible-all.json" | tr '\n' ' ') in
  '"trees_kept": false "trees_kept": true "trees_kept": true "trees_kept": true "trees_kept": true "trees_kept": true ') ok ;;
  *) fail "compatible frames: trees kept $(grep -o '"trees_kept": [a-z]*' "$T/compatible-all.json" | tr '\n' ' ')" ;;
esac
set -- $(jsonall reused_samples "$T/compatible-all.json")
[ "$1" = 0 ] && [ "$2" -gt 0 ] && ok || fail "compatible frames: reused samples $*"
# the smoke moves with the clock: the trees start again at every frame
"$SDRAY" -q -t 2 -m on-demand --frames 1-3 --stats="$T/drift.json" -o "$T/drift.exr" "$DRIFT" \
  2>"$T/err" || fail "drift: $(cat "$T/err")"
case $(grep -o '"trees_kept": [a-z]*' "$T/drift.json" | tr '\n' ' ') in
  '"trees_kept": false "trees_kept": false "trees_kept": false ') ok ;;
  *) fail "moving smoke: trees kept $(grep -o '"trees_kept": [a-z]*' "$T/drift.json" | tr '\n' ' ')" ;;
esac

# --save-tree at the end of one range, --load-tree at the start of the next: the compatible
# frames stay those of the whole sequence, the loaded samples are reused
"$SDRAY" -q -t 2 -r 1 --threshold 0.15 --line-space box -m compatible --frames 1-3 --final-frame 6 \
  --save-tree "$T/tree" -o "$T/s.exr" "$ANIM" || fail "save-tree range"
"$SDRAY" -q -t 2 -r 1 --threshold 0.15 --line-space box -m compatible --frames 4-6 --final-frame 6 \
  --load-tree "$T/tree" --stats="$T/load.json" -o "$T/l.exr" "$ANIM" || fail "load-tree range"
for f in 4 5 6; do same "$T/compatible-all$f.exr" "$T/l$f.exr" "compatible frame $f after --load-tree"; done
set -- $(jsonall reused_samples "$T/load.json")
[ "$1" -gt 0 ] && ok || fail "--load-tree in a range: reused samples $*"

echo "test_farm: $checks checks passed, $fails failed"
[ "$fails" -eq 0 ]
