#!/bin/sh
# tools/calibrate.sh [-s WxH] [-r RAYS] [-t THREADS] [-o out.png] [NAME=VALUE ...] [scene.sds]
#
# Builds tools/sdr_calibrate.c against the release libsdr.a and prints the ray-marched per-ray
# smoke statistics of a scene (default scenes/warehouse.sds at its own 800x600 x 9) beside the
# paper's figures (docs/calibration.md). Run from the repository root. Overrides such as
# density=0.004 or sun=3 change a parameter without editing the scene, for sweeps.
set -eu
BUILD=${BUILD:-build}
make --no-print-directory -s "$BUILD/sdray/rel/libsdr.a" "$BUILD/libsd/d4/libsd.a" >&2
mkdir -p "$BUILD/tools"
cc -std=c99 -Wall -Wextra -Wpedantic -Werror -D_POSIX_C_SOURCE=200809L -O2 -Isdray/src \
  tools/sdr_calibrate.c "$BUILD/sdray/rel/libsdr.a" "$BUILD/libsd/d4/libsd.a" \
  -lOpenEXRCore -lpng16 -lz -lm -lpthread -o "$BUILD/tools/sdr_calibrate"
has_scene=0
for a in "$@"; do case "$a" in *.sds) has_scene=1 ;; esac; done
if [ $has_scene = 1 ]; then
  exec "$BUILD/tools/sdr_calibrate" "$@"
else
  exec "$BUILD/tools/sdr_calibrate" "$@" scenes/warehouse.sds
fi
