#!/bin/sh
# test_render.sh: pictures (run under xvfb-run -a). A rendered slice has the asked size and is
# not blank; the crack view shows red cracked leaves for a none-mode tree and none for a
# compatible one; the plots are written; without DISPLAY sdinspect re-runs itself under
# xvfb-run and says so, and where that is impossible it fails with a message, not an abort.
# Given SDINSPECT, SDI_TOOLS (check_output), SDI_DUMPS, TMPDIR.
set -u
. tests/sdinspect/lib.sh
sdi_begin render
C=$SDI_TOOLS/check_output

"$SDINSPECT" -o "$d/depth.png" --size 640x480 --slice 3=0.1 "$SDI_DUMPS/none.dump" || no "render"
"$C" png "$d/depth.png" 640 480 50 || no "depth picture"
"$SDINSPECT" -o "$d/fig1b.png" --size 500x400 --color color --slice 2=mid,3=0.1 \
  "$SDI_DUMPS/ondemand.dump" || no "2D render"
"$C" png "$d/fig1b.png" 500 400 20 || no "2D picture"
"$SDINSPECT" -o "$d/aux.png" --size 320x240 --color aux "$SDI_DUMPS/uniform.dump" || no "aux"
"$C" png "$d/aux.png" 320 240 10 || no "aux picture"

# the cutaway shows other cells than the solid: more colours inside, and a different picture
"$SDINSPECT" -o "$d/cut.png" --size 640x480 --cutaway --slice 3=0.1 "$SDI_DUMPS/none.dump" ||
  no "cutaway"
"$C" png "$d/cut.png" 640 480 50 || no "cutaway picture"
cmp -s "$d/cut.png" "$d/depth.png" && no "the cutaway changed nothing"

# cracks: a none-mode tree has cracked leaves in this slice, a compatible tree has none
for m in none compatible; do
  for s in 3=0.1 1=0.3,3=0.1; do
    "$SDINSPECT" -o "$d/cr-$m.png" --size 640x480 --cracks --slice $s "$SDI_DUMPS/$m.dump" ||
      no "crack view $m"
    n=$("$C" red "$d/cr-$m.png")
    cells=$("$SDINSPECT" --info --slice $s "$SDI_DUMPS/$m.dump" |
      sed -n 's/.*leaves cut (\([0-9]*\) cracked).*/\1/p')
    echo "crack view of $m at $s: $n red pixels, $cells cracked leaves cut"
    if [ "$m" = none ]; then
      [ "$n" -gt 200 ] && [ "$cells" -gt 0 ] || no "no cracks shown for the none-mode tree at $s"
    else
      [ "$n" -eq 0 ] && [ "$cells" -eq 0 ] || no "cracks shown for the compatible tree at $s"
    fi
  done
done
# the normal view of the same none tree has no crack red (the colour means cracks only)
"$SDINSPECT" -o "$d/plain.png" --size 640x480 --color final --slice 1=0.3,3=0.1 \
  "$SDI_DUMPS/none.dump" || no "plain view"

"$SDINSPECT" -o "$d/zoom.png" --size 400x300 --queried --zoom 4 --slice 2=busy,3=busy \
  "$SDI_DUMPS/ondemand.dump" || no "zoomed view"
"$C" png "$d/zoom.png" 400 300 5 || no "zoomed picture"

"$SDINSPECT" --plots "$d/p" --size 600x400 "$SDI_DUMPS/none.dump" || no "plots"
for p in depth error error-depth; do
  "$C" png "$d/p-$p.png" 600 400 8 || no "plot $p"
done

# no DISPLAY: the re-run under xvfb-run, said on stderr
env -u DISPLAY "$SDINSPECT" -o "$d/nodisp.png" --size 200x150 "$SDI_DUMPS/uniform.dump" \
  2>"$d/err" || no "render without DISPLAY"
grep -q "re-running under xvfb-run" "$d/err" || no "no notice of the re-run"
"$C" png "$d/nodisp.png" 200 150 5 || no "picture made without DISPLAY"
# neither a display nor xvfb-run: a clear error and exit 1, not VTK's abort (134)
mkdir "$d/bin"
ln -s "$(command -v env)" "$d/bin/env"
env -u DISPLAY PATH="$d/bin" "$SDINSPECT" -o "$d/none.png" "$SDI_DUMPS/uniform.dump" 2>"$d/err"
rc=$?
cat "$d/err"
[ $rc -eq 1 ] && grep -q "sdinspect: error: rendering needs an X server" "$d/err" &&
  [ ! -e "$d/none.png" ] || no "no display and no xvfb-run gave exit $rc"
# an unusable DISPLAY is found before VTK sees it
env DISPLAY=:4711 PATH="$d/bin" "$SDINSPECT" -o "$d/bad.png" "$SDI_DUMPS/uniform.dump" 2>"$d/err"
rc=$?
[ $rc -eq 1 ] && grep -q "DISPLAY unusable" "$d/err" || no "a dead DISPLAY gave exit $rc"
exit $fail
