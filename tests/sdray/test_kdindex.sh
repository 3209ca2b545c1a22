#!/bin/sh
# test_kdindex.sh: sdray --index on the command line: kdtree renders and its --stats say so,
# with the crack counts; the options a kd-tree cannot take (mode compatible, from the command
# line or from the scene, --cache-mb, --dump, --save-tree, --load-tree) and an unknown index are
# usage errors (exit 2, a message, no image written).
#
# Run from the repository root as  SDRAY=<binary> TMPDIR=build/tmp sh tests/sdray/test_kdindex.sh
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_kdindex.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
SMALL=tests/sdray/cli/small.sds
. tests/sdray/lib.sh

# json FIELD FILE: the first numeric value of FIELD
json() { sed -n "s/^ *\"$1\": \([0-9.e+-]*\),*$/\1/p" "$2" | head -n 1; }

# run ARGS...: sdray on the small scene at 16x12, 1 ray; stderr in $T/err, exit code in $rc
run() {
  "$SDRAY" -q -s 16x12 -r 1 -t 2 --threshold 0.04 "$@" 2>"$T/err"
  rc=$?
}

run --mode on_demand --index kdtree --compare --stats="$T/kd.json" -o "$T/kd.exr" "$SMALL"
if [ "$rc" -ne 0 ] || [ ! -s "$T/kd.exr" ]; then
  fail "kdtree render: exit $rc: $(cat "$T/err")"
else
  ok
  f=$T/kd.json
  grep -q '"index": "kdtree"' "$f" && ok || fail "--stats has no \"index\": \"kdtree\": $(cat "$f")"
  rays=$(json rays_meeting_box "$f")
  sum=$(($(json interpolated "$f") + $(json marched_depth "$f") + $(json marched_not_final "$f") + \
    $(json marched_eye_inside "$f") + $(json marched_clipped "$f")))
  [ "$rays" -gt 0 ] && [ "$sum" -eq "$rays" ] && ok || fail "kdtree: $sum of $rays rays accounted for"
  for k in hanging_answers cracked_answers cracked_leaves discarded_samples samples; do
    [ -n "$(json "$k" "$f")" ] && ok || fail "--stats lacks $k"
  done
  awk -v a="$(json err_color_avg "$f")" -v m="$(json err_color_max "$f")" \
    'BEGIN { exit !(a < 0.01 && m < 0.1) }' && ok ||
    fail "kdtree: per-ray colour error avg $(json err_color_avg "$f") max $(json err_color_max "$f")"
fi
run --mode on_demand --stats="$T/sd.json" -o "$T/sd.exr" "$SMALL"
[ "$rc" -eq 0 ] && grep -q '"index": "sdtree"' "$T/sd.json" && ok ||
  fail "the default index is not sdtree: exit $rc: $(cat "$T/err")"
run --mode none --index kdtree --passes 2 --stats="$T/kd2.json" -o "$T/kd2.exr" "$SMALL"
[ "$rc" -eq 0 ] && [ "$(json passes_run "$T/kd2.json")" = 2 ] && ok ||
  fail "kdtree, mode none, --passes 2: exit $rc, passes $(json passes_run "$T/kd2.json")"

# refused: exit 2, the reason in the message, no image
refused() {
  what=$1; pattern=$2; shift 2
  run -o "$T/no.exr" "$@"
  if [ "$rc" -eq 2 ] && grep -qF -e "$pattern" "$T/err" && [ ! -e "$T/no.exr" ]; then ok; else
    fail "$what: exit $rc (expected 2), message: $(cat "$T/err")"; fi
  rm -f "$T/no.exr"
}
refused "kdtree + compatible" "index kdtree: mode compatible does not apply: a kd-tree cannot be made conforming" \
  --index kdtree --mode compatible "$SMALL"
refused "an unknown index" "--index: unknown index 'bogus' (sdtree, kdtree)" --index bogus "$SMALL"
refused "--index without a value" "--index needs a value" "$SMALL" --index
refused "kdtree + --dump" "--dump does not apply: there is no kd-tree dump format" \
  --index kdtree --mode on_demand --dump "$T/d" "$SMALL"
refused "kdtree + --save-tree" "--save-tree does not apply" \
  --index kdtree --mode on_demand --save-tree "$T/s" "$SMALL"
refused "kdtree + --load-tree" "--load-tree does not apply" \
  --index kdtree --mode on_demand --load-tree "$T/s" "$SMALL"
refused "kdtree + --cache-mb" "--cache-mb (or the scene's cache_mb) does not apply" \
  --index kdtree --mode on_demand --cache-mb 4 "$SMALL"
# the mode may come from the scene file
sed 's/^render *{.*}//' "$SMALL" >"$T/comp.sds"
echo 'render { mode compatible }' >>"$T/comp.sds"
refused "kdtree + the scene's compatible mode" "mode compatible does not apply" --index kdtree "$T/comp.sds"
# march ignores the index, as it ignores the other sd-tree options
run --index kdtree -o "$T/m.exr" "$SMALL"
[ "$rc" -eq 0 ] && [ -s "$T/m.exr" ] && ok || fail "march with --index kdtree: exit $rc: $(cat "$T/err")"

echo "test_kdindex.sh: $checks checks passed, $fails failed"
[ "$fails" -eq 0 ]
