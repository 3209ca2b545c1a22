#!/bin/sh
# test_sdray.sh: what sdray writes, sdinspect reads: a tiny warehouse render's --dump (with
# --compare, so the aux holds per-leaf errors against the marched truth) slices exactly, carries
# aux values, renders; a --save-tree PREFIX opens as its plane-pair dumps.
# Given SDINSPECT, SDRAY, SDI_TOOLS (check_output), TMPDIR.
set -u
d=$(mktemp -d "${TMPDIR:-/tmp}/sdi-sdray.XXXXXX") || exit 1
trap 'rm -rf "$d"' EXIT
fail=0
no() { echo "FAIL: $*"; fail=1; }
"$SDRAY" -m on_demand --compare --dump "$d/w.dump" --save-tree "$d/w" -s 40x30 -o "$d/w.png" \
  scenes/warehouse.sds || no "sdray"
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
exit $fail
