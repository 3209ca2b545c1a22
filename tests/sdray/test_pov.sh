#!/bin/sh
# test_pov.sh: POV-Ray media as POV-Ray renders them. Each scene of scenes/pov/ is rendered by
# sdray at 100x75, one ray per pixel, and compared with the image POV-Ray 3.7.0.10 rendered of
# the same .pov file, stored in tests/sdray/pov/ under the scene's name so that no POV-Ray runs
# here (made once with  povray +Iscenes/pov/NAME.pov +W100 +H75 -A -D +FN  and the output
# option +O naming that file); df3.png is bench/pov/df3.pov, rendered with the density files
# GEN_GRIDS writes, as bench/pov/run.sh makes them (+L naming their folder). The goal: a mean
# absolute difference of at most 2/255 per channel in 8-bit sRGB and a PSNR of at least 35 dB on
# every scene.
#
# Run from the repository root as
#   SDRAY=<binary> IMGDIFF=<imgdiff> GEN_GRIDS=<gen_grids> TMPDIR=build/tmp sh ...
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${IMGDIFF:?set IMGDIFF to the imgdiff binary}"
: "${GEN_GRIDS:?set GEN_GRIDS to the gen_grids binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_pov.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
. tests/sdray/lib.sh

# the density files of df3.pov, next to it
mkdir -p "$T/df3"
cp bench/pov/df3.pov bench/pov/df3.sds "$T/df3/"
"$GEN_GRIDS" smoke 48 "$T/df3/df3-smoke.df3" --frequency 4 || fail "gen_grids failed"
"$GEN_GRIDS" sphere 32 "$T/df3/df3-sphere.df3" || fail "gen_grids failed"

for ref in tests/sdray/pov/*.png; do
  b=$(basename "$ref" .png)
  sds=scenes/pov/$b.sds
  [ "$b" = df3 ] && sds=$T/df3/df3.sds
  if ! "$SDRAY" -q -t 2 -s 100x75 -r 1 -m march -o "$T/$b.png" "$sds" 2>"$T/err"; then
    fail "$b: sdray failed: $(cat "$T/err")"
    continue
  fi
  if ! d=$("$IMGDIFF" "$T/$b.png" "$ref" 2>&1); then
    fail "$b: $d"
    continue
  fi
  set -- $d
  echo "$b: mean abs diff R G B $1 $2 $3, PSNR $5 dB, max $6"
  if awk -v r="$1" -v g="$2" -v b="$3" -v p="$5" \
       'BEGIN { exit !(r <= 2 && g <= 2 && b <= 2 && p >= 35) }'; then ok; else
    fail "$b: mean abs diff $1 $2 $3 (max 2 each), PSNR $5 dB (min 35)"
  fi
done
# rendering by interpolation on POV-Ray media: several containers of several shapes (rotated,
# overlapping, coloured) and density files are held to the same goal against POV-Ray
for b in containers apart df3; do
  sds=scenes/pov/$b.sds
  [ "$b" = df3 ] && sds=$T/df3/df3.sds
  if ! "$SDRAY" -q -t 2 -s 100x75 -r 1 -m on_demand -o "$T/$b-od.png" "$sds" 2>"$T/err"; then
    fail "$b: sdray --mode on_demand failed: $(cat "$T/err")"
    continue
  fi
  set -- $("$IMGDIFF" "$T/$b-od.png" "tests/sdray/pov/$b.png" 2>&1)
  echo "$b, on_demand: mean abs diff R G B $1 $2 $3, PSNR $5 dB, max $6"
  if awk -v r="$1" -v g="$2" -v b="$3" -v p="$5" \
       'BEGIN { exit !(r <= 2 && g <= 2 && b <= 2 && p >= 35) }'; then ok; else
    fail "$b, on_demand: mean abs diff $1 $2 $3 (max 2 each), PSNR $5 dB (min 35)"
  fi
done
# containers whose boxes do not meet: a line space per group (a sphere in front of a box, so that
# rays cross two groups, and a column), interpolated and composited piece by piece; the render
# by interpolation at a size where leaves hold enough rays stays within reach of the march
if "$SDRAY" -q -t 2 -s 160x120 -r 4 -m march -o "$T/apart-m.png" scenes/pov/apart.sds 2>"$T/err" &&
   "$SDRAY" -q -t 2 -s 160x120 -r 4 -m on_demand --stats="$T/apart.json" -o "$T/apart-od.png" \
     scenes/pov/apart.sds 2>>"$T/err"; then
  spaces=$(sed -n 's/^ *"line_spaces": \([0-9]*\),*$/\1/p' "$T/apart.json")
  trees=$(sed -n 's/^ *"trees": \([0-9]*\),*$/\1/p' "$T/apart.json")
  interp=$(sed -n 's/^ *"interpolated": \([0-9]*\),*$/\1/p' "$T/apart.json")
  set -- $("$IMGDIFF" "$T/apart-od.png" "$T/apart-m.png" 2>&1)
  echo "apart: $spaces line spaces, $trees trees, $interp pieces interpolated; on_demand against" \
    "the march: mean abs diff $1 $2 $3, PSNR $5 dB, max $6"
  if [ "${spaces:-0}" -eq 3 ] && [ "${trees:-0}" -ge 3 ] && [ "${interp:-0}" -gt 1000 ] &&
     awk -v a="$4" -v p="$5" 'BEGIN { exit !(a <= 0.05 && p >= 50) }'; then ok; else
    fail "apart: want 3 line spaces, a tree in each, > 1000 pieces interpolated, mean <= 0.05 and PSNR >= 50 dB"
  fi
else
  fail "apart: sdray failed: $(cat "$T/err")"
fi
# compatible mode: the same mesh and image for any thread count (several overlapping
# containers made a parent's error, read by libsd's parent_factor rule, depend on query order)
if "$SDRAY" -q -t 1 -s 160x120 -r 4 -m compatible --stats="$T/c1.json" -o "$T/c1.png" \
     scenes/pov/containers.sds 2>"$T/err" &&
   "$SDRAY" -q -t 3 -s 160x120 -r 4 -m compatible --stats="$T/c3.json" -o "$T/c3.png" \
     scenes/pov/containers.sds 2>>"$T/err"; then
  s1=$(sed -n 's/^ *"samples": \([0-9]*\),*$/\1/p' "$T/c1.json")
  s3=$(sed -n 's/^ *"samples": \([0-9]*\),*$/\1/p' "$T/c3.json")
  set -- $("$IMGDIFF" "$T/c3.png" "$T/c1.png" 2>&1)
  echo "containers, compatible: $s1 samples on 1 thread, $s3 on 3; image difference max $6"
  if [ -n "$s1" ] && [ "$s1" = "$s3" ] && [ "$6" = 0 ]; then ok; else
    fail "containers, compatible: 1 and 3 threads differ ($s1 / $s3 samples, max $6)"
  fi
else
  fail "containers, compatible: sdray failed: $(cat "$T/err")"
fi
# more containers than a ray's container set holds: a clear error, no output
{
  echo 'camera { location <0, 0, -20> look_at 0 }'
  echo '#for (I, 0, 64)'
  echo 'sphere { <I * 0.2 - 6, 0, 0>, 0.3 hollow pigment { rgbt 1 } interior { media { emission 0.1 } } }'
  echo '#end'
} >"$T/many.sds"
if "$SDRAY" -q -s 20x15 -o "$T/many.png" "$T/many.sds" 2>"$T/err"; then
  fail "65 media containers: accepted"
elif ! grep -q "too many media containers (65, max 64)" "$T/err" || [ -e "$T/many.png" ]; then
  fail "65 media containers: $(cat "$T/err")"
else
  ok
fi
[ "$checks" -ge 10 ] || fail "only $checks checks (want scenes/pov's 6+, df3, two on_demand, the limit)"
echo "test_pov: $checks checks, $fails failures"
[ "$fails" -eq 0 ]
