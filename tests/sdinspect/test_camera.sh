#!/bin/sh
# test_camera.sh: the view from the camera (run under xvfb-run -a). gen_camera writes a dump and
# its pixel map with pixmap.c (every kind of pixel in known regions) and prints the figures that
# it computed itself from the tree in memory; sdinspect --camera must print the same, and its
# pictures must show them pixel for pixel: a 64x48 map is drawn at 10x10 screen pixels per map
# pixel, so each colour covers 100 x (its pixels) + 196 (its 14x14 legend swatch) pixels. The
# crack overlay (magenta) is there for a none-mode tree and absent for a compatible one. Damaged,
# foreign and missing maps are errors (exit 1, no picture), bad options usage errors (exit 2).
# Given SDINSPECT, SDI_TOOLS (gen_camera, check_output), TMPDIR; run from the repository root.
set -u
. tests/sdinspect/lib.sh
sdi_begin camera
C=$SDI_TOOLS/check_output
# the fixed colours of camera_view.cpp
MAGENTA=255,0,255 INTERP=70,150,230 STOP=240,160,40 EYE=60,190,90 CLIP=170,110,70
NONE=48,50,58 OTHER=128,128,128
# gen_says NAME M: from gen_camera's output: the numbers after "expect NAME"
gen_says() { sed -n "s/^expect $1 //p" "$d/$2.gen"; }
# the same figures from sdinspect's summary
summary() {
  f=$d/$1.sum
  case $2 in
  # (the generator's tree has no resolution stops: their count must be 0)
  kinds) sed -n 's/^pixels: interpolated \([0-9]*\), resolution limit 0, depth stop \([0-9]*\), not final \([0-9]*\), eye inside \([0-9]*\), clipped \([0-9]*\), no media \([0-9]*\), other tree \([0-9]*\)$/\1 \2 \3 \4 \5 \6 \7/p' "$f" ;;
  leaves) sed -n 's/^leaves: \([0-9]*\) answered.*/\1/p' "$f" ;;
  cracked) sed -n 's/^cracked pixels: \([0-9]*\) (rays from a leaf with a hanging vertex \([0-9]*\), leaf bisected since \([0-9]*\), leaf cracked now \([0-9]*\))$/\1 \2 \3 \4/p' "$f" ;;
  rays) sed -n 's/^rays: \([0-9]*\) interpolated (\([0-9]*\) by a leaf with a hanging vertex), \([0-9]*\) marched$/\1 \2 \3/p' "$f" ;;
  error) sed -n 's/^error .*: \([0-9]*\) pixels of this tree measured, mean \([^,]*\), max \(.*\)$/\1 \2 \3/p' "$f" ;;
  esac
}
area() { echo $(($1 * 100 + 196)); } # screen pixels of N map pixels plus the legend swatch

for m in none compatible on-demand; do
  "$SDI_TOOLS/gen_camera" $m 64 48 "$d/$m.dump" >"$d/$m.gen" || no "gen_camera $m"
  # --info alone: the summary, no picture, no X server needed
  # (no VTK rendering, so the ASan build checks leaks here: Mesa's are not in the way)
  env -u DISPLAY ASAN_OPTIONS=detect_leaks=1 "$SDINSPECT" --camera --info "$d/$m.dump" \
    >"$d/$m.sum" 2>"$d/err" ||
    no "--camera --info $m: $(cat "$d/err")"
  [ -s "$d/err" ] && no "--camera --info $m said on stderr: $(cat "$d/err")"
  cat "$d/$m.sum"
  for what in kinds leaves cracked rays error; do
    want=$(gen_says $what $m) got=$(summary $m $what)
    [ -n "$want" ] && [ "$want" = "$got" ] || no "$m: $what: sdinspect says '$got', gen_camera '$want'"
  done
done

# kinds, with the crack overlay: the legend's colours cover what the summary counts
for m in none compatible; do
  set -- $(gen_says kinds $m)
  ni=$1 ns=$2 ne=$4 nc=$5 nn=$6 no_=$7
  cracked=$(gen_says cracked $m | cut -d' ' -f1)
  "$SDINSPECT" --camera --color kind -o "$d/k-$m.png" "$d/$m.dump" >/dev/null || no "kind $m"
  "$C" png "$d/k-$m.png" 820 526 8 || no "kind picture $m"
  got=$("$C" count "$d/k-$m.png" $MAGENTA)
  echo "$m: $cracked cracked pixels, $got magenta screen pixels"
  [ "$got" -eq "$(area "$cracked")" ] || no "$m: $got magenta pixels for $cracked cracked ones"
  if [ $m = none ]; then
    [ "$cracked" -gt 100 ] || no "the none-mode tree has only $cracked cracked pixels"
  else
    [ "$cracked" -eq 0 ] || no "the compatible tree has $cracked cracked pixels"
  fi
  # without the overlay: no magenta, and every kind's colour covers its pixels exactly
  "$SDINSPECT" --camera --color kind --no-overlay -o "$d/k-$m.png" "$d/$m.dump" >/dev/null ||
    no "kind --no-overlay $m"
  got=$("$C" count "$d/k-$m.png" $MAGENTA $INTERP $STOP $EYE $CLIP $NONE $OTHER)
  want="0 $(area $ni) $(area $ns) $(area $ne) $(area $nc) $(area $nn) $(area $no_)"
  [ "$got" = "$want" ] || no "$m: kind colours cover '$got' screen pixels, want '$want'"
done

# leaf patches: many distinct colours, the other tree grey, pixels without a leaf dark
set -- $(gen_says kinds none)
nleaves=$(gen_says leaves none)
"$SDINSPECT" --camera --no-overlay -o "$d/leaf.png" "$d/none.dump" >/dev/null || no "leaf view"
out=$("$C" png "$d/leaf.png" 820 526 $((nleaves / 2))) || no "leaf picture: $out"
echo "leaf view: $out ($nleaves leaves)"
got=$("$C" count "$d/leaf.png" $OTHER $NONE)
[ "$got" = "$(area $7) $(area $(($4 + $5 + $6)))" ] || no "leaf view: grey and dark cover '$got'"
# depth: a scalar bar and its colours; error: pixels of unknown error dark
"$SDINSPECT" --camera --color depth -o "$d/depth.png" "$d/none.dump" >/dev/null || no "depth"
"$C" png "$d/depth.png" 820 526 20 || no "depth picture"
"$SDINSPECT" --camera --color error --no-overlay -o "$d/error.png" --size 500x400 \
  "$d/compatible.dump" >/dev/null || no "error view"
"$C" png "$d/error.png" 500 400 20 || no "error picture (--size 500x400)"
"$SDINSPECT" --camera --color error --no-overlay -o "$d/error.png" "$d/compatible.dump" \
  >/dev/null || no "error view"
set -- $(gen_says kinds compatible)
known=$(gen_says error compatible | cut -d' ' -f1)
unknown=$((64 * 48 - known - $7))
got=$("$C" count "$d/error.png" $NONE)
[ "$got" -eq "$(area $unknown)" ] || no "error view: $got dark pixels for $unknown unknown errors"
cmp -s "$d/error.png" "$d/leaf.png" && no "the colourings draw the same picture"
# a map without errors (sdray without --compare): said, and every pixel of the tree dark
"$SDI_TOOLS/gen_camera" compatible 64 48 "$d/noerr.dump" noerr >"$d/noerr.gen" || no "noerr"
[ "$(gen_says error noerr)" = "0 0 0" ] || no "gen_camera noerr measured errors"
"$SDINSPECT" --camera --color error --no-overlay -o "$d/noerr.png" "$d/noerr.dump" >"$d/noerr.sum" ||
  no "error view of a map without errors"
grep -q "^error: not measured (render with sdray --compare)$" "$d/noerr.sum" ||
  no "the summary does not say that errors were not measured"
got=$("$C" count "$d/noerr.png" $NONE)
[ "$got" -eq "$(area $((64 * 48 - $7)))" ] || no "no-error view: $got dark pixels"

# errors: nothing is drawn (expect_fail checks), the message names the map
map=$d/none.dump.pixels
size=$(wc -c <"$map")
head -c $((size - 100)) "$map" >"$d/trunc.pixels"
cp "$map" "$d/flip.pixels"
printf '\377' | dd of="$d/flip.pixels" bs=1 seek=$((size / 2)) conv=notrunc 2>/dev/null
cp "$map" "$d/header.pixels" # the width: the size no longer matches
printf '\007' | dd of="$d/header.pixels" bs=1 seek=12 conv=notrunc 2>/dev/null
: >"$d/empty.pixels"
expect_fail 1 "sdinspect: error: .*trunc.pixels: .*truncated" --camera --pixels "$d/trunc.pixels" \
  -o "$d/o.png" "$d/none.dump"
expect_fail 1 "sdinspect: error: .*flip.pixels: checksum" --camera --pixels "$d/flip.pixels" \
  -o "$d/o.png" "$d/none.dump"
expect_fail 1 "sdinspect: error: .*header.pixels" --camera --pixels "$d/header.pixels" \
  -o "$d/o.png" "$d/none.dump"
expect_fail 1 "sdinspect: error: .*empty.pixels" --camera --pixels "$d/empty.pixels" \
  -o "$d/o.png" "$d/none.dump"
expect_fail 1 "sdinspect: error: .*none.dump.pixels: the pixel map belongs to another dump" \
  --camera --pixels "$map" -o "$d/o.png" "$d/compatible.dump"
cp "$d/none.dump" "$d/alone.dump"
expect_fail 1 "sdinspect: error: cannot open the pixel map .*alone.dump.pixels: No such file.*sdray --dump" \
  --camera -o "$d/o.png" "$d/alone.dump"
expect_fail 1 "sdinspect: error: cannot open the pixel map $d/nope.pixels" --camera --pixels \
  "$d/nope.pixels" -o "$d/o.png" "$d/none.dump"
expect_fail 1 "sdinspect: error: .*is not a regular file\|sdinspect: error: .*$d" --camera \
  --pixels "$d" -o "$d/o.png" "$d/none.dump"
expect_fail 2 "unknown colouring 'aux' for --camera" --camera --color aux -o "$d/o.png" \
  "$d/none.dump"
expect_fail 2 "--vtu belongs to the slice views" --camera --vtu "$d/o.vtu" "$d/none.dump"
expect_fail 2 "--slice belongs to the slice views" --camera --slice 3=mid -o "$d/o.png" \
  "$d/none.dump"
expect_fail 2 "--no-overlay belongs to --camera" --no-overlay -o "$d/o.png" "$d/none.dump"
expect_fail 2 "leaf and kind are --camera colourings" --color leaf -o "$d/o.png" "$d/none.dump"
exit $fail
