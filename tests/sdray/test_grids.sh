#!/bin/sh
# test_grids.sh: density from files (OpenVDB grids and POV-Ray df3) against the procedural
# fields they sample, and the errors of bad files.
#
# gen_grids (tests/sdray/gen_grids.cpp) writes the files: the spherical pattern and sdray's
# smoke sampled on voxel grids. A render of a sampled field must match the render of the
# procedural field within the interpolation error, and that error must shrink as the grid gets
# finer (a grid that is read wrongly, placed wrongly or sampled without interpolation does not
# converge). A linear ramp is reproduced exactly by trilinear interpolation; the grid's active
# box clips the march. Missing files and grids, a vector grid, truncated and corrupt files give
# an error naming the file, a non-zero exit and no output file. Rendering by interpolation works on a file's smoke.
#
# Run from the repository root as
#   SDRAY=<binary> IMGDIFF=<imgdiff> GEN_GRIDS=<gen_grids> TMPDIR=build/tmp sh tests/sdray/...
set -u
: "${SDRAY:?set SDRAY to the sdray binary}"
: "${IMGDIFF:?set IMGDIFF to the imgdiff binary}"
: "${GEN_GRIDS:?set GEN_GRIDS to the gen_grids binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_grids.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
. tests/sdray/lib.sh

gen() {
  if ! "$GEN_GRIDS" "$@" 2>"$T/gerr"; then
    fail "gen_grids $*: $(cat "$T/gerr")"
  fi
}

# scene NAME DENSITY [HALF]: a lit scattering box -HALF..HALF (default 0.98; the paths are
# relative to the scene file, in $T)
scene() {
  cat >"$T/$1.sds" <<EOF
global_settings { assumed_gamma 1.0 }
render { width 80 height 60 rays 1 }
camera { location <0, 0.5, -5> look_at 0 angle 40 }
background { rgb 0.1 }
light_source { <3, 5, -4> color rgb 1.5 }
box { -${3:-0.98}, ${3:-0.98} hollow pigment { rgbt 1 }
  interior { media { scattering { 1, 2 } absorption 0.5 samples 30
    density { $2 } } } }
EOF
}

render() {
  rm -f "$T/$1.png"
  if ! "$SDRAY" -q -t 2 -m march -o "$T/$1.png" "$T/$1.sds" 2>"$T/err"; then
    fail "$1: sdray failed: $(cat "$T/err")"
    return 1
  fi
}

# diff A B: sets mad and psnr (the mean absolute difference in 8-bit sRGB levels and the PSNR)
diff_img() {
  mad=999 psnr=0
  if ! d=$("$IMGDIFF" "$T/$1.png" "$T/$2.png" 2>&1); then
    fail "$1 vs $2: $d"
    return 1
  fi
  set -- $d
  mad=$4 psnr=$5
}

# near A B MAD PSNR: A matches B within MAD levels and at least PSNR dB
near() {
  diff_img "$1" "$2" || return
  echo "$1 vs $2: mean abs diff $mad, PSNR $psnr dB"
  if awk -v m="$mad" -v p="$psnr" -v mm="$3" -v pp="$4" 'BEGIN { exit !(m <= mm && p >= pp) }'
  then ok; else fail "$1 vs $2: mean abs diff $mad (max $3), PSNR $psnr dB (min $4)"; fi
}

# --- sampled fields against the procedural ones ------------------------------------------------
B=-0.98,-0.98,-0.98,0.98,0.98,0.98
gen sphere 12 "$T/sph12.vdb" --box "$B"
gen sphere 48 "$T/sph48.vdb" --box "$B"
gen sphere 12 "$T/sph12.df3"
gen sphere 48 "$T/sph48.df3"
gen ramp 8 "$T/ramp.vdb" --box -1,-1,-1,1,1,1
gen smoke 16 "$T/smk16.vdb" --box -1,-1,-1,1,1,1 --frequency 1.5 --octaves 3 --smokevary 2
gen smoke 64 "$T/smk64.vdb" --box -1,-1,-1,1,1,1 --frequency 1.5 --octaves 3 --smokevary 2

scene sph 'spherical scale 0.98'
scene sph12v 'density_file vdb "sph12.vdb"'
scene sph48v 'density_file vdb "sph48.vdb"'
# df3 fills POV-Ray's unit cube: moved onto the box as a POV-Ray user would
scene sph12d 'density_file df3 "sph12.df3" interpolate 1 translate -0.5 scale 1.96'
scene sph48d 'density_file df3 "sph48.df3" interpolate 1 translate -0.5 scale 1.96'
scene smk 'smoke frequency 1.5 octaves 3 smokevary 2'
scene smk16v 'density_file vdb "smk16.vdb"'
scene smk64v 'density_file vdb "smk64.vdb"'
for s in sph sph12v sph48v sph12d sph48d smk smk16v smk64v; do render $s; done

near sph48v sph 0.5 45
near sph48d sph 0.5 45
near smk64v smk 0.5 45
# trilinear interpolation is exact on a linear field: the ramp grid covers [-1, 1] (x = -1 .. 1
# gives 0 .. 1, the gradient below) but its voxel centres only span -7/8 .. 7/8 (beyond, the
# values fall to the background), so the box stays inside them
cat >"$T/rampv.sds" <<EOF
global_settings { assumed_gamma 1.0 }
render { width 80 height 60 rays 1 }
camera { location <0, 0, -5> look_at 0 angle 20 }
background { rgb 0.1 }
light_source { <3, 5, -4> color rgb 1.5 }
box { -0.85, 0.85 hollow pigment { rgbt 1 }
  interior { media { scattering { 1, 2 } absorption 0.5 samples 30
    density { density_file vdb "ramp.vdb" } } } }
EOF
sed 's|density_file vdb "ramp.vdb"|gradient x scale 2 translate -x|' "$T/rampv.sds" >"$T/rampp.sds"
render rampv && render rampp && near rampv rampp 0.02 60

# the active voxels' box clips the march: a container far larger than the grid samples only the
# grid's box, so it renders as the container that fits the grid (not with samples spread thin)
scene clipfit 'density_file vdb "sph48.vdb"'
scene clipbig 'density_file vdb "sph48.vdb"' 3.5
render clipfit && render clipbig && near clipbig clipfit 0.3 45

# the error shrinks with the grid's resolution
converges() {
  diff_img "$1" "$3" || return
  coarse=$mad
  diff_img "$2" "$3" || return
  echo "$1 vs $3: $coarse, $2 vs $3: $mad (must shrink)"
  if awk -v c="$coarse" -v f="$mad" 'BEGIN { exit !(f < 0.5 * c) }'; then ok; else
    fail "$2 is not closer to $3 than $1 ($mad vs $coarse)"
  fi
}
converges sph12v sph48v sph
converges sph12d sph48d sph
converges smk16v smk64v smk

# an emission grid: the second grid "temperature" (1 - density) lights the media by itself
gen sphere 24 "$T/emi.vdb" --box "$B" --emission
cat >"$T/emi.sds" <<EOF
render { width 40 height 30 rays 1 }
camera { location <0, 0, -5> look_at 0 angle 40 }
box { -0.98, 0.98 hollow pigment { rgbt 1 }
  interior { media { emission 1 density { density_file vdb "emi.vdb" emission_grid "temperature" } } } }
EOF
sed 's| emission_grid "temperature"||' "$T/emi.sds" >"$T/emi0.sds"
if render emi && render emi0; then
  diff_img emi emi0
  if awk -v m="$mad" 'BEGIN { exit !(m > 2) }'; then ok; else
    fail "emission_grid changes nothing (mean abs diff $mad)"
  fi
fi

# two grids of one file in one scene: each density block gets the grid it names (the file is
# read once per grid), the same image as with two copies of the file
cp "$T/emi.vdb" "$T/emi2.vdb"
cat >"$T/twogrids.sds" <<EOF
render { width 40 height 30 rays 1 }
camera { location <0, 0, -6> look_at 0 angle 50 }
box { -0.98, 0.98 translate -x hollow pigment { rgbt 1 }
  interior { media { emission 1 density { density_file vdb "emi.vdb" translate -x } } } }
box { -0.98, 0.98 translate x hollow pigment { rgbt 1 }
  interior { media { emission 1
    density { density_file vdb "emi.vdb" grid "temperature" translate x } } } }
EOF
sed 's|"emi.vdb" grid|"emi2.vdb" grid|' "$T/twogrids.sds" >"$T/twofiles.sds"
if render twogrids && render twofiles; then
  diff_img twogrids twofiles
  if [ "$mad" = 0.0000 ]; then ok; else
    fail "two grids of one file: differs from two files (mean abs diff $mad)"
  fi
fi

# --- bad files -----------------------------------------------------------------------------------
gen sphere 16 "$T/vec.vdb" --vec3
gen sphere 16 "$T/small.df3"
printf 'ab' >"$T/short.df3"
printf '\000\000\000\000\000\000' >"$T/empty.df3"
head -c 1000 "$T/small.df3" >"$T/cut.df3"
head -c 3000 /dev/zero | tr '\000' 'x' >"$T/junk.vdb"

# bad NAME DENSITY MESSAGE: sdray refuses the scene, names the file, writes nothing
bad() {
  scene "$1" "$2"
  rm -f "$T/$1.png"
  if "$SDRAY" -q -s 20x15 -o "$T/$1.png" "$T/$1.sds" 2>"$T/err"; then
    fail "$1: accepted"
  elif ! grep -q "$3" "$T/err"; then
    fail "$1: message does not say '$3': $(cat "$T/err")"
  elif [ -e "$T/$1.png" ]; then
    fail "$1: an output file was written"
  else
    ok
  fi
}
bad nofile 'density_file vdb "none.vdb"' 'none.vdb: cannot open'
bad nodf3 'density_file df3 "none.df3"' 'none.df3: cannot open'
bad nogrid 'density_file vdb "sph12.vdb" grid "smoke"' "sph12.vdb: no grid named 'smoke'"
bad noemi 'density_file vdb "sph12.vdb" emission_grid "heat"' "sph12.vdb: no grid named 'heat'"
bad vec3 'density_file vdb "vec.vdb"' 'vec.vdb: grid .density. holds vec3s values, not float'
bad junk 'density_file vdb "junk.vdb"' 'junk.vdb: not a VDB file'
bad short 'density_file df3 "short.df3"' 'short.df3: not a df3 density file'
bad empty 'density_file df3 "empty.df3"' 'empty.df3: df3 size 0x0x0 is empty'
bad cut 'density_file df3 "cut.df3"' 'cut.df3: df3 data is 994 bytes'
bad notvdb 'density_file vdb "small.df3"' 'small.df3: not a VDB file'
# a VDB file cut anywhere: an error naming the file, never a crash or a partial grid
size=$(wc -c <"$T/sph48.vdb")
for frac in 1 5 20 40 60 80 95 99; do
  head -c $((size * frac / 100)) "$T/sph48.vdb" >"$T/cut$frac.vdb"
  bad "cut$frac" "density_file vdb \"cut$frac.vdb\"" "cut$frac.vdb: "
done

# bytes overwritten inside a VDB file: an error naming the file and no output, or (where the
# damage hits plain voxel values) a render; never a crash
for frac in 2 50; do
  cp "$T/sph48.vdb" "$T/dmg$frac.vdb"
  printf '\377\377\377\377\377\377\377\377\377\377\377\377\377\377\377\377' |
    dd of="$T/dmg$frac.vdb" bs=1 seek=$((size * frac / 100)) conv=notrunc 2>/dev/null
  scene "dmg$frac" "density_file vdb \"dmg$frac.vdb\""
  rm -f "$T/dmg$frac.png"
  "$SDRAY" -q -s 20x15 -o "$T/dmg$frac.png" "$T/dmg$frac.sds" 2>"$T/err"
  rc=$?
  if [ $rc -eq 0 ] && [ -s "$T/dmg$frac.png" ] && [ ! -s "$T/err" ]; then ok
  elif [ $rc -eq 3 ] && grep -q "dmg$frac.vdb: " "$T/err" && [ ! -e "$T/dmg$frac.png" ]; then ok
  else fail "damaged VDB file ($frac%): exit $rc: $(head -c 300 "$T/err")"; fi
done

# --- rendering by interpolation on a file's smoke ------------------------------------------------
cat >"$T/od.sds" <<EOF
render { width 48 height 36 rays 1 }
camera { location <0, 0.5, -5> look_at 0 angle 40 }
background { rgb 0.1 }
light_source { <3, 5, -4> color rgb 1.5 }
box { -0.98, 0.98 hollow pigment { rgbt 1 }
  interior { media { scattering { 1, 2 } absorption 0.5 samples 10
    density { density_file vdb "smk16.vdb" } } } }
EOF
if "$SDRAY" -q -t 2 -m on_demand --compare --stats="$T/od.json" -o "$T/od.png" "$T/od.sds" \
     2>"$T/err"; then
  e=$(sed -n 's/.*"err_color_avg": *\([0-9.e+-]*\).*/\1/p' "$T/od.json")
  echo "on_demand on a VDB file: err_color_avg $e"
  if [ -n "$e" ] && awk -v e="$e" 'BEGIN { exit !(e < 0.01) }'; then ok; else
    fail "on_demand on a VDB file: err_color_avg '$e' (max 0.01)"
  fi
else
  fail "on_demand on a VDB file: $(cat "$T/err")"
fi

echo "test_grids: $checks checks, $fails failures"
[ "$fails" -eq 0 ]
