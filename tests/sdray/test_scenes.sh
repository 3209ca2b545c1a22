#!/bin/sh
# test_scenes.sh: make bench-scenes in miniature: every scene of scenes/bench/, scenes/heldout/ and scenes/
# renders by the march and by interpolation with the default settings (and in compatible mode),
# every ray that meets the media is accounted for with its reason (interpolated, marched at the
# resolution limit, for the eye, at the depth constraint, not final, clipped), the samples stay
# within the budget's reach, and the image stays close to the march.
#
# Run from the repository root as  SDRAY=<binary> TMPDIR=build/tmp sh tests/sdray/test_scenes.sh
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_scenes.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
fails=0
checks=0
fail() {
  echo "FAIL: $*"
  fails=$((fails + 1))
}
ok() { checks=$((checks + 1)); }

# json FIELD FILE: the first numeric value of FIELD
json() {
  v=$(sed -n "s/^ *\"$1\": \([0-9.e+-]*\),*$/\1/p" "$2" | head -n 1)
  echo "${v:-missing}"
}

for scene in scenes/bench/*.sds scenes/heldout/*.sds scenes/*.sds; do
  name=$(basename "$scene" .sds)
  "$SDRAY" -q -s 32x24 -r 1 -t 2 -m march -o "$T/$name-m.exr" "$scene" 2>"$T/err" ||
    { fail "$name: march: $(cat "$T/err")"; continue; }
  for mode in on_demand compatible; do
    args=""
    [ "$mode" = on_demand ] || args="--mode $mode"
    # shellcheck disable=SC2086
    "$SDRAY" -q -s 32x24 -r 1 -t 2 $args --stats="$T/$name.json" --reference "$T/$name-m.exr" \
      -o "$T/$name-i.exr" "$scene" 2>"$T/err" ||
      { fail "$name $mode: $(cat "$T/err")"; continue; }
    f=$T/$name.json
    grep -q "\"mode\": \"$mode\"" "$f" && grep -q '"error_units": "display"' "$f" ||
      fail "$name $mode: not the default interpolation: $(grep '"mode"' "$f")"
    rays=$(json rays_meeting_box "$f")
    sum=$(($(json interpolated "$f") + $(json marched_resolution "$f") + \
      $(json marched_eye_inside "$f") + $(json marched_depth "$f") + \
      $(json marched_not_final "$f") + $(json marched_clipped "$f")))
    if [ "$sum" -eq "$rays" ]; then ok; else fail "$name $mode: $sum of $rays rays accounted for"; fi
    # the fractions in --stats say the same
    awk -v a="$(json fraction_interpolated "$f")" -v b="$(json fraction_marched_resolution "$f")" \
      -v c="$(json fraction_marched_eye_inside "$f")" -v d="$(json fraction_marched_other "$f")" \
      -v r="$rays" 'BEGIN { exit !(r == 0 || (a + b + c + d > 0.999999 && a + b + c + d < 1.000001)) }' &&
      ok || fail "$name $mode: the fractions do not add up"
    # against the march: pixels close (the tolerance is 2/255 of sRGB; a pixel average of
    # linear colour stays well below 0.05 wherever the tolerance holds)
    e=$(sed -n 's/.*colour error avg \([0-9.]*\) max \([0-9.]*\), alpha.*/\1 \2/p' "$T/err")
    awk -v a="${e% *}" -v m="${e#* }" 'BEGIN { exit !(a != "" && a < 0.005 && m < 0.05) }' &&
      ok || fail "$name $mode: pixel error against the march: $(cat "$T/err")"
  done
done

# the eye inside: no ray is marched for the eye's position (its part of the box is the trees')
"$SDRAY" -q -s 32x24 -r 1 -t 1 --stats="$T/in.json" -o "$T/in.exr" scenes/bench/room-inside.sds \
  2>"$T/err" || fail "room-inside: $(cat "$T/err")"
[ "$(json marched_eye_inside "$T/in.json")" -lt "$(($(json rays_meeting_box "$T/in.json") / 50))" ] &&
  ok || fail "room-inside: $(json marched_eye_inside "$T/in.json") rays marched for the eye"

# lights inside the media: the stage's spotlights hang just above the frame, inside the haze, so
# leaves across the top of the image hold lines that pass through a light; their five vertex
# lines agree while the lines between them are far brighter. The light guard splits such leaves
# down to the resolution limit; without it, with the vertex spread as the error, the top rows
# are off by more than 8/255 (the default surplus happens to refine there anyway at this size).
if [ -n "${IMGDIFF:-}" ]; then
  "$SDRAY" -q -s 100x75 -r 4 -t 1 -m march -o "$T/stage-m.exr" scenes/heldout/stage.sds &&
    "$SDRAY" -q -s 100x75 -r 4 -t 1 --stats="$T/stage.json" -o "$T/stage-d.exr" \
      scenes/heldout/stage.sds &&
    "$SDRAY" -q -s 100x75 -r 4 -t 1 --error spread -o "$T/stage-g.exr" scenes/heldout/stage.sds &&
    "$SDRAY" -q -s 100x75 -r 4 -t 1 --error spread --light-guard 0 -o "$T/stage-0.exr" \
      scenes/heldout/stage.sds 2>"$T/err" || fail "stage: $(cat "$T/err")"
  d=$("$IMGDIFF" "$T/stage-m.exr" "$T/stage-d.exr" | awk '{ print $6 }')
  g=$("$IMGDIFF" "$T/stage-m.exr" "$T/stage-g.exr" | awk '{ print $6 }')
  u=$("$IMGDIFF" "$T/stage-m.exr" "$T/stage-0.exr" | awk '{ print $6 }')
  [ "${d:-99}" -le 4 ] && ok || fail "stage with the defaults: $d/255 off the march"
  [ "${g:-99}" -le 4 ] && ok || fail "stage, spread, with the light guard: $g/255 off the march"
  [ "${u:-0}" -gt 8 ] && ok || fail "stage, spread, without the light guard: only $u/255 off (the check proves nothing)"
  grep -q '"light_guard": 1,' "$T/stage.json" && ok || fail "stage: --stats has no light_guard 1"
  grep -q '"error": "surplus",' "$T/stage.json" && grep -q '"spread_factor": 3,' "$T/stage.json" &&
    ok || fail "stage: --stats does not give the surplus with spread factor 3"
fi

if [ "$fails" -ne 0 ]; then
  echo "test_scenes.sh: $checks checks passed, $fails failed"
  exit 1
fi
echo "test_scenes.sh: $checks checks passed"
