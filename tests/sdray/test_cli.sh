#!/bin/sh
# test_cli.sh: sdray's command line: help and version, every usage error's text and exit code,
# refusing a terminal, stdout byte-identical to -o, format by extension, PNG bit depth, no
# partial file on failure, write errors (full disk, closed pipe), --stats, --dump-scene.
#
# Run from the repository root as  SDRAY=<binary> TMPDIR=build/tmp sh tests/sdray/test_cli.sh
# Scenes are tests/sdray/cli/*.sds, 32x24 with 1 ray per pixel, so the whole run takes seconds.
set -u

: "${SDRAY:?set SDRAY to the sdray binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_cli.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
# sdray's stdout and stderr go to $L, so that $T itself shows what sdray created
L=$T/log
mkdir "$T/log" "$T/o"
S=tests/sdray/cli
SMALL=$S/small.sds
. tests/sdray/lib.sh

# run ARGS...: runs sdray with stdout to $L/out, stderr to $L/err, exit code in $rc
run() {
  "$SDRAY" "$@" >"$L/out" 2>"$L/err" </dev/null
  rc=$?
}

# expect_rc CODE WHAT
expect_rc() {
  if [ "$rc" -eq "$1" ]; then ok; else fail "$2: exit $rc, want $1; stderr: $(cat "$L/err")"; fi
}

# expect_err TEXT WHAT: stderr is exactly the one line TEXT
expect_err() {
  if [ "$(cat "$L/err")" = "$1" ]; then ok; else
    fail "$2: stderr is '$(cat "$L/err")', want '$1'"
  fi
}

# expect_err_has TEXT WHAT: stderr contains TEXT
expect_err_has() {
  if grep -qF -- "$1" "$L/err"; then ok; else fail "$2: stderr lacks '$1': $(cat "$L/err")"; fi
}

# no_files DIR WHAT: DIR is empty (no output, no temporary left behind)
no_files() {
  if [ -z "$(ls -A "$1")" ]; then ok; else fail "$2: files left in $1: $(ls -A "$1")"; fi
}

# shown FILE: the printable start of a file that may hold binary data
shown() {
  tr -cd '[:print:]\n' <"$1" | head -c 300
}

# magic FILE: the first 4 bytes in hex
magic() {
  od -An -tx1 -N4 "$1" | tr -d ' \n'
}

# ---- help and version ----------------------------------------------------------------------
run --help
expect_rc 0 "--help"
for want in "usage: sdray [options] scene.sds" "--output FILE" "--bit-depth 8|16" "--stats[=FILE]" \
  "examples:" "exit codes:" "  2  usage error"; do
  if grep -qF -- "$want" "$L/out"; then ok; else fail "--help lacks '$want'"; fi
done
if [ -s "$L/err" ]; then fail "--help wrote to stderr"; else ok; fi
if awk 'length($0) > 79 { bad = 1 } END { exit bad }' "$L/out"; then ok; else
  fail "--help has lines over 79 columns"
fi
run -h
expect_rc 0 "-h"
run --help --no-such-option
expect_rc 0 "--help stops parsing"

# the one version number, in libsd's sd_version.h
major=$(sed -n 's/^#define SD_VERSION_MAJOR //p' libsd/include/sd/sd_version.h)
minor=$(sed -n 's/^#define SD_VERSION_MINOR //p' libsd/include/sd/sd_version.h)
patch=$(sed -n 's/^#define SD_VERSION_PATCH //p' libsd/include/sd/sd_version.h)
run --version
expect_rc 0 "--version"
if [ "$(cat "$L/out")" = "sdray $major.$minor.$patch" ]; then ok; else
  fail "--version printed '$(cat "$L/out")', want 'sdray $major.$minor.$patch'"
fi
run -V
expect_rc 0 "-V"

# ---- usage errors: exit 2, one exact message each -----------------------------------------
# usage 'MESSAGE' ARGS...
usage() {
  msg=$1
  shift
  run "$@"
  expect_rc 2 "sdray $*"
  expect_err "sdray: error: $msg" "sdray $*"
}
usage "no scene file given (usage: sdray [options] scene.sds; see --help)"
usage "one scene file only, got 'a.sds' and 'b.sds'" a.sds b.sds
usage "unknown option '--bogus' (see --help)" --bogus $SMALL
usage "unknown option '-x' (see --help)" -x $SMALL
usage "--width needs a value (N)" $SMALL --width
usage "-o needs a value (FILE)" $SMALL -o
usage "--quiet takes no value" --quiet=yes $SMALL
usage "-q takes no value (short options cannot be combined): '-qt2'" -qt2 $SMALL
usage "--width: expected an integer, got '12a'" --width 12a $SMALL
usage "--width: expected an integer, got ''" --width= $SMALL
usage "--width: expected an integer, got ' 5'" --width " 5" $SMALL
usage "--width: 0 is out of range (1 to 16384)" --width 0 $SMALL
usage "-H: 99999999999999999999 is out of range (1 to 16384)" -H 99999999999999999999 $SMALL
usage "-s: expected WIDTHxHEIGHT (e.g. 320x240), got '30'" -s 30 $SMALL
usage "-s: expected WIDTHxHEIGHT (e.g. 320x240), got '30x'" -s 30x $SMALL
usage "-s: expected an integer, got '3.5'" -s 3.5x2 $SMALL
usage "--rays: 8 is not a perfect square (1, 4, 9, 16, ...)" --rays 8 $SMALL
usage "--rays: 0 is out of range (1 to 1024)" --rays 0 $SMALL
usage "--threads: -1 is out of range (0 to 1024)" --threads -1 $SMALL
usage "--threshold: 0 is out of range (more than 0, at most 1e+09)" --threshold 0 $SMALL
usage "--threshold: expected a finite number, got 'nan'" --threshold nan $SMALL
usage "--threshold: expected a finite number, got '1e999'" --threshold 1e999 $SMALL
usage "--cache-mb: -1 is out of range (at least 0, at most 1e+09)" --cache-mb -1 $SMALL
usage "--depth: 52 is out of range (1 to 51)" --depth 52 $SMALL
usage "--passes: 4 is out of range (1 to 3)" --passes 4 $SMALL
usage "--mode: unknown mode 'fast' (march, compatible, on_demand, none)" --mode fast $SMALL
usage "--format: unknown format 'tif' (exr or png)" --format tif $SMALL
usage "--bit-depth: PNG bit depth must be 8 or 16, not '12'" --bit-depth 12 $SMALL
usage "--exr-compression: unknown EXR compression 'dwaa' (none, rle, zips, zip, piz)" \
  --exr-compression dwaa $SMALL
usage "-o: empty file name" -o "" $SMALL
usage "--stats: empty file name" --stats= $SMALL
usage "--quiet and --progress contradict each other" --quiet --progress $SMALL
usage "cannot tell the image format of '$T/x.tif' from its extension (use .exr or .png, or --format)" \
  -o "$T/x.tif" $SMALL
usage "--format exr contradicts the output name '$T/x.png'" --format exr -o "$T/x.png" $SMALL
usage "--bit-depth/--png16 apply to PNG output only (the output is EXR)" --png16 -o "$T/x.exr" $SMALL
usage "--exr-compression applies to EXR output only (the output is PNG)" \
  --exr-compression none -o "$T/x.png" $SMALL
usage "--frames needs -o FILE (the frames are FILE01.ext, FILE02.ext, ... as POV-Ray names them)" --frames 2 --mode compatible $SMALL
usage "--stats=- and the image both on stdout: give -o FILE or --stats" --stats=- $SMALL
no_files "$T/o" "usage errors"
if [ "$(ls -A "$T")" = "$(printf 'log\no')" ]; then ok; else
  fail "usage errors created files: $(ls -A "$T")"
fi

# ---- a terminal on stdout is refused; the progress bar follows stderr's terminal -----------
if command -v script >/dev/null 2>&1 && script -qec true /dev/null >/dev/null 2>&1; then
  # script gives the command a pty for stdin, stdout and stderr; -e passes its exit code on
  script -qec "$SDRAY $SMALL" /dev/null >"$T/tty" 2>&1
  rc=$?
  if [ "$rc" -eq 2 ]; then ok; else fail "terminal on stdout: exit $rc, want 2"; fi
  if grep -qF "sdray: error: refusing to write a binary image to a terminal" "$T/tty"; then ok
  else fail "terminal on stdout: message: $(shown "$T/tty")"; fi
  script -qec "$SDRAY -o $T/tty.exr $SMALL" /dev/null >"$T/tty" 2>&1
  rc=$?
  if [ "$rc" -eq 0 ] && grep -qF "100%" "$T/tty"; then ok; else
    fail "progress bar on a terminal: exit $rc, output: $(shown "$T/tty")"
  fi
  script -qec "$SDRAY -q -o $T/tty.exr $SMALL" /dev/null >"$T/tty" 2>&1
  rc=$?
  if [ "$rc" -eq 0 ] && ! grep -qF "%" "$T/tty"; then ok; else
    fail "--quiet on a terminal: exit $rc, output: $(shown "$T/tty")"
  fi
  # --dump-scene writes text, which a terminal may show
  script -qec "$SDRAY --dump-scene $SMALL" /dev/null >"$T/tty" 2>&1
  rc=$?
  if [ "$rc" -eq 0 ]; then ok; else fail "--dump-scene on a terminal: exit $rc"; fi
  rm -f "$T/tty" "$T/tty.exr"
else
  echo "note: script(1) cannot make a pty here: the terminal checks are skipped"
fi
# no terminal: no bar unless asked for
run -o "$T/a.exr" $SMALL
expect_rc 0 "render to a.exr"
if [ -s "$L/err" ]; then fail "stderr not empty without a terminal: $(cat "$L/err")"; else ok; fi
run --progress -o "$T/a.exr" $SMALL
expect_rc 0 "--progress"
expect_err_has "100%" "--progress without a terminal"

# ---- formats, and stdout byte-identical to -o ---------------------------------------------
if [ "$(magic "$T/a.exr")" = "762f3101" ]; then ok; else fail "a.exr is not an EXR"; fi
run $SMALL
expect_rc 0 "EXR to stdout"
if cmp -s "$L/out" "$T/a.exr"; then ok; else fail "EXR on stdout differs from -o a.exr"; fi
run -o - $SMALL
if cmp -s "$L/out" "$T/a.exr"; then ok; else fail "EXR on -o - differs from -o a.exr"; fi
# and through a real pipe
"$SDRAY" $SMALL 2>"$L/err" | cat >"$T/pipe.exr"
if cmp -s "$T/pipe.exr" "$T/a.exr"; then ok; else fail "EXR through a pipe differs"; fi

run -o "$T/b.PNG" $SMALL
expect_rc 0 "render to b.PNG"
if [ "$(magic "$T/b.PNG")" = "89504e47" ]; then ok; else fail "b.PNG is not a PNG"; fi
run --format png $SMALL
expect_rc 0 "PNG to stdout"
if cmp -s "$L/out" "$T/b.PNG"; then ok; else fail "PNG on stdout differs from -o b.PNG"; fi
"$SDRAY" -f png $SMALL 2>"$L/err" | cat >"$T/pipe.png"
if cmp -s "$T/pipe.png" "$T/b.PNG"; then ok; else fail "PNG through a pipe differs"; fi

# the IHDR bit depth is byte 24 of a PNG; colour type 6 (RGBA) byte 25
ihdr() {
  od -An -tu1 -j24 -N2 "$1" | tr -s ' ' | sed 's/^ //; s/ $//'
}
if [ "$(ihdr "$T/b.PNG")" = "8 6" ]; then ok; else
  fail "default PNG: depth/type $(ihdr "$T/b.PNG")"
fi
run --png16 -o "$T/c.png" $SMALL
expect_rc 0 "--png16"
if [ "$(ihdr "$T/c.png")" = "16 6" ]; then ok; else
  fail "--png16: depth/type $(ihdr "$T/c.png")"
fi
run --bit-depth 16 --format png $SMALL
if cmp -s "$L/out" "$T/c.png"; then ok; else
  fail "--bit-depth 16 on stdout differs from --png16"
fi
run --format png -o "$T/c.bin" $SMALL
expect_rc 0 "--format png with another extension"
if [ "$(magic "$T/c.bin")" = "89504e47" ]; then ok; else fail "c.bin is not a PNG"; fi

# the EXR header, read by OpenEXR's own tool
if command -v exrheader >/dev/null 2>&1; then
  exrheader "$T/a.exr" >"$L/hdr" 2>&1
  for want in "compression (type compression): zip" "dataWindow (type box2i): (0 0) - (31 23)" \
    "R, 16-bit floating-point" "A, 16-bit floating-point" 'comments (type string): "sdray '; do
    if grep -qF "$want" "$L/hdr"; then ok; else fail "exrheader lacks '$want'"; fi
  done
  run --size 16x8 --exr-compression piz -o "$T/d.exr" $SMALL
  expect_rc 0 "--size 16x8"
  exrheader "$T/d.exr" >"$L/hdr" 2>&1
  for want in "dataWindow (type box2i): (0 0) - (15 7)" "compression (type compression): piz"; do
    if grep -qF "$want" "$L/hdr"; then ok; else fail "--size/--exr-compression: no '$want'"; fi
  done
fi

# a FIFO as the target is refused, never opened (its reader would get half an image, or one
# meant for a file); "-o -" with a redirection is the way to a pipe
mkfifo "$T/f.exr"
timeout 60 "$SDRAY" -o "$T/f.exr" $SMALL >"$L/out" 2>"$L/err" </dev/null
rc=$?
expect_rc 1 "-o FIFO"
expect_err "sdray: error: $T/f.exr: is a FIFO, not a regular file: refusing to replace it" "-o FIFO"
if [ -p "$T/f.exr" ]; then ok; else fail "-o FIFO: the FIFO was replaced"; fi
rm -f "$T/f.exr"

# the image does not depend on the thread count
run -t 1 -o "$T/t1.exr" $SMALL
run -t 2 -o "$T/t2.exr" $SMALL
if cmp -s "$T/t1.exr" "$T/t2.exr"; then ok; else fail "1 and 2 threads give different images"; fi
rm -f "$T"/*.exr "$T"/*.png "$T"/*.PNG "$T"/*.bin "$T/pipe".*

# ---- failures leave no file ---------------------------------------------------------------
run -o "$T/o/x.exr" $S/broken.sds
expect_rc 3 "scene error"
if grep -qE "^$S/broken.sds:3:[0-9]+: error: " "$L/err"; then ok; else
  fail "scene error format: $(cat "$L/err")"
fi
no_files "$T/o" "scene error"
run -o "$T/o/x.exr" $S/no-such-scene.sds
expect_rc 3 "missing scene"
expect_err_has "no-such-scene.sds" "missing scene names the file"
no_files "$T/o" "missing scene"
run -o "$T/o/x.exr" $S/compatible.sds
expect_rc 0 "mode from the scene, no media"
expect_err "$S/compatible.sds: warning: mode compatible: the scene has no media, so there is nothing to interpolate; rendering as march" \
  "mode from the scene, no media"
rm -f "$T/o/x.exr"
run --mode march -o "$T/o/x.exr" $S/compatible.sds
expect_rc 0 "--mode march overrides the scene"
rm -f "$T/o/x.exr"
run -o "$T/o/missing/x.exr" $SMALL
expect_rc 1 "missing output directory"
expect_err "sdray: error: $T/o/missing/x.exr: cannot create a file in directory '$T/o/missing': No such file or directory" \
  "missing output directory"
run -o "$T/o" --format exr $SMALL
expect_rc 1 "output is a directory"
expect_err "sdray: error: $T/o: is a directory, not a regular file: refusing to replace it" \
  "output is a directory"
run --stats="$T/o/missing/s.json" -o "$T/o/x.exr" $SMALL
expect_rc 1 "unwritable stats path"
no_files "$T/o" "unwritable stats path (checked before the render)"
if [ "$(id -u)" -ne 0 ]; then
  chmod 555 "$T/o"
  run -o "$T/o/x.png" $SMALL
  expect_rc 1 "unwritable directory"
  expect_err_has "Permission denied" "unwritable directory"
  chmod 755 "$T/o"
  no_files "$T/o" "unwritable directory"
else
  echo "note: running as root: the permission-denied case is not exercised"
fi
# a render that fails (out of memory under a small address-space limit; not for ASan builds,
# which cannot start under one) leaves no file
if sh -c 'ulimit -v 400000 && "$1" --version; exit $?' sh "$SDRAY" >/dev/null 2>&1; then
  (ulimit -v 400000 && exec "$SDRAY" -s 10000x10000 -o "$T/o/big.exr" $SMALL) >"$L/out" 2>"$L/err"
  rc=$?
  expect_rc 1 "render out of memory"
  expect_err_has "sdray: error: render failed: " "render out of memory"
  no_files "$T/o" "failed render"
else
  echo "note: this binary cannot run under ulimit -v (ASan?): the failed-render case is skipped"
fi
# an existing file survives a failed run
echo old >"$T/o/keep.exr"
run -o "$T/o/keep.exr" $S/broken.sds
expect_rc 3 "scene error over an existing file"
if [ "$(cat "$T/o/keep.exr")" = "old" ] && [ "$(ls -A "$T/o")" = "keep.exr" ]; then ok; else
  fail "a failed run changed the existing output"
fi
rm -f "$T/o/keep.exr"

# a full disk, and a pipe whose reader has gone
if [ -w /dev/full ]; then
  "$SDRAY" $SMALL >/dev/full 2>"$L/err"
  rc=$?
  expect_rc 1 "stdout is /dev/full"
  expect_err "sdray: error: <stdout>: write failed: No space left on device" "stdout is /dev/full"
  # a device as -o is refused before anything is written (never opened: as root, replacing
  # the node by a file would destroy it)
  run --format exr -o /dev/full $SMALL
  expect_rc 1 "-o /dev/full"
  expect_err "sdray: error: /dev/full: is a character device, not a regular file: refusing to replace it" "-o /dev/full"
fi
# A FIFO opened read-write on fd 3 and write-only on fd 4; closing fd 3 leaves fd 4 a pipe with
# no reader at all, so the write fails with EPIPE whatever the timing.
mkfifo "$T/fifo"
exec 3<>"$T/fifo" 4>"$T/fifo"
exec 3<&-
"$SDRAY" $SMALL >&4 2>"$L/err"
rc=$?
exec 4>&-
expect_rc 1 "closed pipe"
expect_err "sdray: error: <stdout>: write failed: broken pipe (the reading end was closed)" \
  "closed pipe"
rm -f "$T/fifo"
no_files "$T/o" "write errors"

# ---- --stats and --dump-scene -------------------------------------------------------------
run --stats -q -t 2 -o "$T/o/s.exr" $SMALL
expect_rc 0 "--stats"
for want in '"sdray": "' '"scene": "tests/sdray/cli/small.sds"' '"format": "exr"' \
  '"mode": "on_demand"' '"interp": {' '"error_units": "display"' \
  '"width": 32,' '"height": 24,' '"samples_per_pixel": 1,' '"threads": 2,' '"rays": 768,' \
  '"steps": ' '"seconds": ' '"color": {"min": ' '"opacity": {"min": '; do
  expect_err_has "$want" "--stats"
done
if command -v python3 >/dev/null 2>&1; then
  if python3 -c 'import json,sys; d=json.load(open(sys.argv[1])); assert d["rays"] == 768
assert 0 <= d["opacity"]["min"] <= d["opacity"]["mean"] <= d["opacity"]["max"] <= 1
assert d["steps"] > 0' "$L/err"; then ok; else fail "--stats is not the JSON expected"; fi
fi
run --stats="$T/o/s.json" --rays 4 --size 8x6 -o "$T/o/s.exr" $SMALL
expect_rc 0 "--stats=FILE"
if [ -s "$L/err" ]; then fail "--stats=FILE also wrote to stderr: $(cat "$L/err")"; else ok; fi
if grep -qF '"rays": 192,' "$T/o/s.json"; then ok; else fail "--stats=FILE: rays not 8*6*4"; fi
if grep -qF '"samples_per_pixel": 4,' "$T/o/s.json"; then ok; else fail "--stats=FILE: rays"; fi
rm -f "$T/o/s.json" "$T/o/s.exr"

run --dump-scene $SMALL
expect_rc 0 "--dump-scene"
if [ -s "$L/out" ]; then ok; else fail "--dump-scene printed nothing"; fi
cp "$L/out" "$L/dump1"
# every render setting given on the command line reaches the scene (and only those)
run --dump-scene --size 17x5 --rays 4 --threads 1 --mode march --threshold 0.5 --depth 3 \
  --cache-mb 8 --passes 2 $SMALL
expect_rc 0 "--dump-scene with overrides"
for want in "width 17 " "height 5 " "rays 4 " "mode march " "passes 2 " "threshold 0.5 " \
  "depth 3 " "cache_mb 8 " "threads 1"; do
  if grep -q "^render .*$want" "$L/out"; then ok; else
    fail "--dump-scene: the render line lacks '$want': $(grep '^render' "$L/out")"
  fi
done
if cmp -s "$L/out" "$L/dump1"; then fail "--dump-scene ignores the overrides"; else ok; fi
run --dump-scene -W 9 $SMALL
if grep -q "^render width 9 height 24 rays 1 " "$L/out"; then ok; else
  fail "-W alone changed more than the width: $(grep '^render' "$L/out")"
fi
no_files "$T/o" "--dump-scene writes no image"

echo "test_cli: $checks checks passed, $fails failed"
[ "$fails" -eq 0 ]
