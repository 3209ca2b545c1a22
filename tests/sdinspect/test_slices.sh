#!/bin/sh
# test_slices.sh: the .vtu / .vtp files are exact and carry their leaves' fields (read back with
# VTK by check_output, against the dump loaded by libsd), for uniform and adaptive trees in
# every refinement mode, at generic and at dyadic (lattice-plane) positions; binary and
# compressed, or ASCII with --ascii.
# Given SDINSPECT, SDI_TOOLS (check_output), SDI_DUMPS (the test trees), TMPDIR.
set -u
d=$(mktemp -d "${TMPDIR:-/tmp}/sdi-slices.XXXXXX") || exit 1
trap 'rm -rf "$d"' EXIT
fail=0
check() { # what, then the command
  what=$1; shift
  if out=$("$@" 2>&1); then echo "ok   $what: $out"; else echo "FAIL $what: $out"; fail=1; fi
}
for t in uniform flat compatible none ondemand; do
  dump=$SDI_DUMPS/$t.dump
  # 3D: x3 generic, x0 on a lattice plane (the middle), x2 at its lower end
  for s in "3 0.123456789" "0 0" "2 0" "1 -0.7"; do
    set -- $s
    check "$t x$1=$2 run" "$SDINSPECT" --vtu "$d/s.vtu" --slice "$1=$2" "$dump"
    check "$t x$1=$2 vtu" "$SDI_TOOLS/check_output" vtu "$d/s.vtu" "$dump" "$1" "$2"
  done
  # 2D, like the paper's Figure 1(b): two coordinates fixed
  for s in "2 1 3 0" "0 0.3 1 -0.41" "3 0.5 0 1"; do
    set -- $s
    check "$t x$1=$2,x$3=$4 run" "$SDINSPECT" --vtp "$d/s.vtp" --slice "$1=$2,$3=$4" "$dump"
    check "$t x$1=$2,x$3=$4 vtp" \
      "$SDI_TOOLS/check_output" vtp "$d/s.vtp" "$dump" "$1" "$2" "$3" "$4"
  done
done
# binary and compressed by default; --ascii gives text with the same content (check_output reads
# both back the same); the same file twice over
grep -q 'format="appended"' "$d/s.vtu" && grep -q 'vtkZLibDataCompressor' "$d/s.vtu" ||
  { echo "FAIL: the .vtu is not binary and compressed"; fail=1; }
grep -q 'format="appended"' "$d/s.vtp" && grep -q 'vtkZLibDataCompressor' "$d/s.vtp" ||
  { echo "FAIL: the .vtp is not binary and compressed"; fail=1; }
check "ascii vtu run" "$SDINSPECT" --ascii --vtu "$d/t.vtu" --slice 3=0.123456789 "$SDI_DUMPS/ondemand.dump"
check "ascii vtu" "$SDI_TOOLS/check_output" vtu "$d/t.vtu" "$SDI_DUMPS/ondemand.dump" 3 0.123456789
grep -q 'format="ascii"' "$d/t.vtu" || { echo "FAIL: --ascii did not write ASCII"; fail=1; }
"$SDINSPECT" --vtu "$d/c.vtu" --slice 3=0.123456789 "$SDI_DUMPS/ondemand.dump" || fail=1
bs=$(wc -c <"$d/c.vtu"); as=$(wc -c <"$d/t.vtu")
echo "ondemand x3=0.123456789: binary compressed $bs bytes, ASCII $as bytes"
[ "$bs" -lt "$as" ] || { echo "FAIL: the binary file is not smaller"; fail=1; }
"$SDINSPECT" --ascii --vtu "$d/a.vtu" --slice 3=25% "$SDI_DUMPS/none.dump" &&
  "$SDINSPECT" --ascii --vtu "$d/b.vtu" --slice 3=-0.25 "$SDI_DUMPS/none.dump" &&
  cmp -s "$d/a.vtu" "$d/b.vtu" || { echo "FAIL: 3=25% and 3=-0.25 differ"; fail=1; }
# --info reports the same tiling
info=$("$SDINSPECT" --info --slice 1=0.2 "$SDI_DUMPS/ondemand.dump")
echo "$info"
echo "$info" | grep -q "measure .* of 4 " || { echo "FAIL: --info measure"; fail=1; }
# a --save-tree PREFIX stands for its plane-pair dumps, in the order px nx py ny pz nz
cp "$SDI_DUMPS/none.dump" "$d/trees.nz"
cp "$SDI_DUMPS/uniform.dump" "$d/trees.px"
"$SDINSPECT" --info --pair 1 "$d/trees" | grep -q "^tree $d/trees.nz: .* 4250 leaves" &&
  "$SDINSPECT" --info "$d/trees" | grep -q "^tree $d/trees.px: .* 768 leaves" ||
  { echo "FAIL: a --save-tree prefix"; fail=1; }
# the slice kind must match the file kind
"$SDINSPECT" --vtu "$d/x.vtu" --slice 1=0,2=1 "$SDI_DUMPS/none.dump" 2>"$d/err"
[ $? -eq 2 ] && grep -q "error: --vtu writes 3D slices" "$d/err" && [ ! -e "$d/x.vtu" ] ||
  { echo "FAIL: --vtu of a 2D slice"; fail=1; }
exit $fail
