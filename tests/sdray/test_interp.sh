#!/bin/sh
# test_interp.sh: the sd-tree modes on the command line: every mode renders, --stats accounts for
# every ray, --compare and --reference report errors within bounds, --save-tree + --load-tree
# re-renders the same image without sampling, --dump writes a tree, --frames writes a sequence,
# the eye inside the media box is interpolated from the part of the box ahead of it.
#
# Run from the repository root as  SDRAY=<binary> TMPDIR=build/tmp sh tests/sdray/test_interp.sh
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_interp.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
SMALL=tests/sdray/cli/small.sds
fails=0

fail() {
  echo "FAIL: $*"
  fails=$((fails + 1))
}

# json FIELD FILE: the first numeric value of FIELD
json() { sed -n "s/^ *\"$1\": \([0-9.e+-]*\),*$/\1/p" "$2" | head -n 1; }

# run ARGS...: sdray on the small scene at 16x12, 1 ray, a coarse threshold (the compatible
# closure is costly, and the ASan build runs this too); stderr in $T/err
run() {
  "$SDRAY" -q -s 16x12 -r 1 -t 2 --threshold 0.04 "$@" "$SMALL" 2>"$T/err"
  rc=$?
}

run -m march -o "$T/march.exr"
[ "$rc" -eq 0 ] || fail "march: exit $rc: $(cat "$T/err")"

for m in compatible on-demand none; do
  run --mode "$m" --compare --reference "$T/march.exr" --stats="$T/$m.json" -o "$T/$m.exr"
  if [ "$rc" -ne 0 ]; then fail "$m: exit $rc: $(cat "$T/err")"; continue; fi
  grep -q "against $T/march.exr (per pixel): colour error avg" "$T/err" ||
    fail "$m: no --reference line: $(cat "$T/err")"
  f=$T/$m.json
  rays=$(json rays_meeting_box "$f")
  sum=$(($(json interpolated "$f") + $(json marched_depth "$f") + $(json marched_not_final "$f") + \
    $(json marched_eye_inside "$f") + $(json marched_clipped "$f") + \
    $(json marched_resolution "$f")))
  [ "$rays" -gt 0 ] && [ "$sum" -eq "$rays" ] || fail "$m: $sum of $rays rays accounted for"
  [ "$(json eye_rays "$f")" -eq 192 ] || fail "$m: eye rays $(json eye_rays "$f")"
  awk -v a="$(json err_color_avg "$f")" -v m="$(json err_color_max "$f")" \
    'BEGIN { exit !(a < 0.01 && m < 0.1) }' ||
    fail "$m: per-ray colour error avg $(json err_color_avg "$f") max $(json err_color_max "$f")"
  [ "$(json samples "$f")" -gt 16 ] || fail "$m: samples $(json samples "$f")"
done
[ "$(json cracked_leaves "$T/compatible.json")" = 0 ] || fail "compatible: cracked leaves"

# save, load, re-render: compatible (unbounded: its default budget may prune) is stable, so the
# same image and no new sample
run --mode compatible --cache-mb 0 --save-tree "$T/tree" -o "$T/c1.exr"
[ "$rc" -eq 0 ] && [ -s "$T/tree.pz" ] || fail "--save-tree: exit $rc, files: $(ls "$T")"
run --mode compatible --cache-mb 0 --load-tree "$T/tree" --stats="$T/load.json" -o "$T/c2.exr"
[ "$rc" -eq 0 ] || fail "--load-tree: exit $rc: $(cat "$T/err")"
cmp -s "$T/c1.exr" "$T/c2.exr" || fail "--load-tree: a different image"
[ "$(json new_samples "$T/load.json")" = 0 ] || fail "--load-tree: $(json new_samples "$T/load.json") new samples"
run --mode compatible --load-tree "$T/none" -o "$T/c3.exr"
[ "$rc" -eq 1 ] && grep -q "no file $T/none.px .. $T/none.nz exists" "$T/err" && [ ! -e "$T/c3.exr" ] ||
  fail "--load-tree of nothing: exit $rc: $(cat "$T/err")"

# --dump for sdinspect
run --mode on-demand --compare --dump "$T/tree.dump" -o "$T/d.exr"
[ "$rc" -eq 0 ] && [ -s "$T/tree.dump" ] && [ -s "$T/tree.dump.pixels" ] ||
  fail "--dump: exit $rc, the tree and its pixel map: $(cat "$T/err")"
# outputs that cannot be created are refused before the render: nothing is written
mkdir -p "$T/bad.dump.pixels"
run --mode on-demand --dump "$T/bad.dump" -o "$T/bad.exr"
[ "$rc" -eq 1 ] && grep -q "bad.dump.pixels: is a directory" "$T/err" && [ ! -e "$T/bad.exr" ] &&
  [ ! -e "$T/bad.dump" ] || fail "--dump, pixel map unwritable: exit $rc: $(cat "$T/err")"
run --mode on-demand --save-tree "$T/missing/t" -o "$T/bad.exr"
[ "$rc" -eq 1 ] && grep -q "missing/t.px: cannot create" "$T/err" && [ ! -e "$T/bad.exr" ] ||
  fail "--save-tree into a missing directory: exit $rc: $(cat "$T/err")"

# a camera path: frames named as POV-Ray names them, OUT1.exr, OUT2.exr
run --mode on-demand --frames 2 --look-step 0.2,0,0 --stats="$T/frames.json" -o "$T/f.exr"
[ "$rc" -eq 0 ] && [ -s "$T/f1.exr" ] && [ -s "$T/f2.exr" ] && [ ! -e "$T/f.exr" ] ||
  fail "--frames: exit $rc, files $(ls "$T")"
grep -q '"interp": \[{' "$T/frames.json" || fail "--frames: stats are not one object per frame"

# the eye inside the media box: each class's trees cover the part of the box ahead of the eye,
# so rays are interpolated as from outside (here at 64x48 with the resolution limit off, so
# that most are), every ray accounted for, the image close to the march
cat >"$T/inside.sds" <<'EOF'
camera { location <0, 0, 0.2> look_at <0, 0, 1> angle 40 }
light_source { <5, 5, -5> color rgb <1, 1, 1> }
box { <-3, -3, 2>, <3, 3, 2.5> pigment { color rgb <0.8, 0.7, 0.6> } }
box { <-1, -1, -1>, <1, 1, 1> pigment { color rgbt <1, 1, 1, 1> } hollow
      interior { media { density 5 stepsize 0.2 lightscale 1 } } }
render { width 64 height 48 rays 1 }
EOF
"$SDRAY" -q -t 1 -m march -o "$T/in-march.exr" "$T/inside.sds" 2>"$T/err"
"$SDRAY" -q -t 1 --mode on-demand --min-rays 0 --stats="$T/in.json" \
  --reference "$T/in-march.exr" -o "$T/in.exr" "$T/inside.sds" 2>"$T/err"
rc=$?
[ "$rc" -eq 0 ] || fail "eye inside: exit $rc: $(cat "$T/err")"
grep -q "warning" "$T/err" && fail "eye inside: a warning: $(cat "$T/err")"
f=$T/in.json
rays=$(json rays_meeting_box "$f")
sum=$(($(json interpolated "$f") + $(json marched_depth "$f") + $(json marched_not_final "$f") + \
  $(json marched_eye_inside "$f") + $(json marched_clipped "$f") + $(json marched_resolution "$f")))
[ "$rays" -eq 3072 ] && [ "$sum" -eq "$rays" ] || fail "eye inside: $sum of $rays rays accounted for"
[ "$(json interpolated "$f")" -gt 2000 ] || fail "eye inside: $(json interpolated "$f") interpolated"
e=$(sed -n 's/.*colour error avg \([0-9.]*\) max \([0-9.]*\), alpha.*/\1 \2/p' "$T/err")
awk -v a="${e% *}" -v m="${e#* }" 'BEGIN { exit !(a != "" && a < 0.002 && m < 0.03) }' ||
  fail "eye inside: pixel error against the march: $(cat "$T/err")"

if [ "$fails" -ne 0 ]; then
  echo "test_interp.sh: $fails failure(s)"
  exit 1
fi
echo "test_interp.sh: ok"
