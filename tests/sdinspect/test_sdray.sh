#!/bin/sh
# test_sdray.sh: what sdray writes, sdinspect reads: a tiny warehouse render's --dump (with
# --compare, so the aux holds per-leaf errors against the marched truth) slices exactly, carries
# aux values, renders; a --save-tree PREFIX opens as its plane-pair dumps; the pixel map that
# --dump writes beside the dump (FILE.pixels) opens in the camera view, whose ray counts are
# sdray's own (--stats), and whose pictures cover the pixels the summary counts.
# Given SDINSPECT, SDRAY, SDI_TOOLS (check_output), TMPDIR.
set -u
. tests/sdinspect/lib.sh
sdi_begin sdray
"$SDRAY" -m on_demand --compare --dump "$d/w.dump" --save-tree "$d/w" -s 40x30 -o "$d/w.png" \
  --stats="$d/w.json" scenes/warehouse.sds || no "sdray"
"$SDINSPECT" --info --slice 3=busy "$d/w.dump" || no "--info"
# x3 at the busy centre as --info prints it, given to both as the same number
at=$("$SDINSPECT" --info "$d/w.dump" | sed -n 's/.*busy centre [^ ]* [^ ]* [^ ]* \([^ ]*\)$/\1/p')
"$SDINSPECT" --vtu "$d/w.vtu" --slice "3=$at" "$d/w.dump" || no "--vtu at x3 = '$at'"
out=$("$SDI_TOOLS/check_output" vtu "$d/w.vtu" "$d/w.dump" 3 "$at") || no "check_output: $out"
echo "$out"
n=$(echo "$out" | sed -n 's/.*aux known in \([0-9]*\)$/\1/p')
[ "${n:-0}" -gt 0 ] || no "no cell carries sdray's aux error"
"$SDINSPECT" -o "$d/q.png" --size 320x240 --queried --color aux --slice 3=busy "$d/w.dump" ||
  no "render"
"$SDI_TOOLS/check_output" png "$d/q.png" 320 240 10 || no "picture"
ls "$d"/w.?? >/dev/null 2>&1 || no "sdray --save-tree wrote no plane-pair dump"
"$SDINSPECT" --info "$d/w" | grep -q "^tree $d/w\.[pn][xyz]: " || no "the --save-tree prefix"

# the view from the camera
[ -e "$d/w.dump.pixels" ] || no "sdray --dump wrote no pixel map $d/w.dump.pixels"
"$SDINSPECT" --camera --info "$d/w.dump" >"$d/cam" || no "--camera --info"
cat "$d/cam"
stat() { sed -n "s/^ *\"$1\": \([0-9]*\),*$/\1/p" "$d/w.json" | head -n 1; }
marched=$(($(stat marched_depth) + $(stat marched_not_final) + $(stat marched_eye_inside) +
  $(stat marched_clipped) + $(stat marched_resolution)))
want="$(stat interpolated) $(stat hanging_answers) $marched"
got=$(sed -n 's/^rays: \([0-9]*\) interpolated (\([0-9]*\) by a leaf with a hanging vertex), \([0-9]*\) marched$/\1 \2 \3/p' "$d/cam")
echo "rays interpolated, hanging, marched: camera view $got, sdray --stats $want"
[ "$got" = "$want" ] || no "the pixel map's rays ($got) are not sdray's ($want)"
set -- $(sed -n 's/^pixels: interpolated \([0-9]*\), resolution limit \([0-9]*\), depth stop \([0-9]*\), not final \([0-9]*\), eye inside \([0-9]*\), clipped \([0-9]*\), no media \([0-9]*\), other tree \([0-9]*\)$/\1 \2 \3 \4 \5 \6 \7 \8/p' "$d/cam")
[ $# -eq 8 ] && [ $(($1 + $2 + $3 + $4 + $5 + $6 + $7 + $8)) -eq 1200 ] ||
  no "the kinds do not sum to 40x30 pixels"
known=$(sed -n 's/^error .*: \([0-9]*\) pixels of this tree measured.*/\1/p' "$d/cam")
[ "${known:-0}" -gt 0 ] || no "no pixel has an error with --compare"
for c in leaf depth error kind; do
  "$SDINSPECT" --camera --color $c -o "$d/cam-$c.png" "$d/w.dump" >/dev/null || no "camera $c"
  "$SDI_TOOLS/check_output" png "$d/cam-$c.png" 820 526 6 || no "camera $c picture"
done
# 16x16 screen pixels per map pixel, plus the legend swatch
"$SDINSPECT" --camera --color kind --no-overlay -o "$d/cam-kind.png" "$d/w.dump" >/dev/null ||
  no "camera kind --no-overlay"
got=$("$SDI_TOOLS/check_output" count "$d/cam-kind.png" 70,150,230)
[ "$got" -eq $(($1 * 256 + 196)) ] || no "$got interpolated-blue pixels for $1 interpolated ones"
exit $fail
