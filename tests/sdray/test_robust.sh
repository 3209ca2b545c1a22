#!/bin/sh
# test_robust.sh: nothing outside the output is touched, every failure is named, every input is
# bounded. One section per class of docs/robustness.md's table "Classes of failure": outputs
# that are devices, FIFOs or links to them (as root, device nodes made with mknod in a temporary
# directory, never the real /dev); numbers that overflow; libsd's failures with their reasons;
# FIFOs given as inputs (a hang is a failure); sparse and endless inputs under a memory limit;
# outputs left after a failure; temporaries left under a file size limit; a cache budget that
# stalls compatible mode; options that do nothing; statistics of loaded trees; NUL bytes in
# #include names; the default budget of compatible mode. The sdinspect classes are in
# tests/sdinspect/test_outputs.sh, libsd's in tests/libsd/test_contract.c.
#
# Run from the repository root as  SDRAY=<binary> TMPDIR=build/tmp sh tests/sdray/test_robust.sh
set -u

: "${SDRAY:?set SDRAY to the sdray binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_robust.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
L=$T/log
mkdir "$T/log" "$T/o" "$T/s"
SMALL=tests/sdray/cli/small.sds
. tests/sdray/lib.sh
case $SDRAY in *asan*) asan=1 ;; *) asan=0 ;; esac
root=0
[ "$(id -u)" = 0 ] && root=1

# run ARGS...: sdray with a time limit (a hang is exit 124), stdout/stderr to $L, exit in $rc
run() {
  timeout 120 "$SDRAY" -q "$@" >"$L/out" 2>"$L/err" </dev/null
  rc=$?
}

# expect CODE WHAT TEXT: exit CODE, stderr has TEXT
expect() {
  exit_has "$@" && ok
}

# kind PATH: what ls -l's first letter says (c, p, l, -, d)
kind() { ls -ld "$1" 2>/dev/null | cut -c1; }

# nothing_new WHAT: $T/o holds nothing but the entries listed in $T/keep (one per line)
nothing_new() {
  extra=$(ls -A "$T/o" | grep -vxF -f "$T/keep" || true)
  if [ -z "$extra" ]; then ok; else fail "$1: files left: $extra"; fi
}

# json NAME FILE: the first value of "NAME" in a --stats file
json() { sed -n "s/^ *\"$1\": \([^,]*\),*\$/\1/p" "$2" | head -n 1; }

# ---- 1: a file outside the output destroyed (devices and FIFOs as outputs) -----------------
mkfifo "$T/o/fifo"
: >"$T/keep"
echo fifo >>"$T/keep"
if [ $root = 1 ]; then
  mknod "$T/o/dev" c 1 3 # the null device's numbers: harmless if a regression opens it
  echo dev >>"$T/keep"
fi
for opt in "-o" "--stats=" "--dump " "--save-tree "; do
  for target in fifo dev; do
    [ $target = dev ] && [ $root = 0 ] && continue
    case $opt in
    -o) run -o "$T/o/$target" --format png $SMALL ;;
    --stats=) run --size 16x12 --stats="$T/o/$target" -o "$T/o/x.png" $SMALL ;;
    "--dump ") run --mode on_demand --size 16x12 --dump "$T/o/$target" -o "$T/o/x.png" $SMALL ;;
    *) ln -sf "$target" "$T/o/st.px"
      run --mode on_demand --size 16x12 --save-tree "$T/o/st" -o "$T/o/x.png" $SMALL
      rm -f "$T/o/st.px" ;;
    esac
    expect 1 "class 1: ${opt}$target" "not a regular file"
    want=p
    [ $target = dev ] && want=c
    if [ "$(kind "$T/o/$target")" = $want ]; then ok; else
      fail "class 1: ${opt}$target: the $target was replaced by: $(ls -ld "$T/o/$target")"
    fi
    nothing_new "class 1: ${opt}$target"
  done
done
# the pixel map beside a dump: FILE.pixels as a FIFO
ln -s fifo "$T/o/d.dump.pixels"
echo d.dump.pixels >>"$T/keep"
run --mode on_demand --size 16x12 --dump "$T/o/d.dump" -o "$T/o/x.png" $SMALL
expect 1 "class 1: FILE.pixels is a link to a FIFO" "not a regular file"
nothing_new "class 1: FILE.pixels"
rm -f "$T/o/d.dump.pixels"
sed -i '/^d.dump.pixels$/d' "$T/keep"

# ---- 2: the same through a symbolic link -----------------------------------------------------
# a link to stdout's file: the image goes to that file (through its directory), the link stays
ln -s /proc/self/fd/1 "$T/o/link"
echo link >>"$T/keep"
timeout 60 "$SDRAY" -q --size 16x12 -o "$T/o/link" --format png $SMALL >"$T/s/stdout.png" \
  2>"$L/err" </dev/null
rc=$?
if [ $rc -eq 0 ] && [ -s "$T/s/stdout.png" ] && [ "$(kind "$T/o/link")" = l ] &&
   [ "$(head -c 4 "$T/s/stdout.png" | od -An -c | tr -d ' ')" = "211PNG" ]; then ok; else
  fail "class 2: -o link-to-stdout-file: exit $rc, $(ls -l "$T/s/stdout.png" "$T/o/link")"
fi
# a link to a pipe (stdout a pipe): refused, the link stays
timeout 60 "$SDRAY" -q --size 16x12 -o "$T/o/link" --format png $SMALL 2>"$L/err" </dev/null | cat >"$T/s/piped"
if grep -q "not a regular file" "$L/err" && [ ! -s "$T/s/piped" ] && [ "$(kind "$T/o/link")" = l ]; then
  ok; else fail "class 2: -o link-to-a-pipe: $(cat "$L/err")"
fi
# links to a FIFO and to a device, and a dangling one
ln -s fifo "$T/o/lf"
echo lf >>"$T/keep"
run -o "$T/o/lf" --format png $SMALL
expect 1 "class 2: link to a FIFO" "a symbolic link to a FIFO"
ln -s nowhere/x "$T/o/dangling"
echo dangling >>"$T/keep"
run -o "$T/o/dangling" --format png $SMALL
expect 1 "class 2: a dangling link" "a symbolic link to nothing"
if [ $root = 1 ]; then
  ln -s dev "$T/o/ld"
  echo ld >>"$T/keep"
  run -o "$T/o/ld" --format png $SMALL
  expect 1 "class 2: link to a device" "a symbolic link to a character device"
  [ "$(kind "$T/o/dev")" = c ] && ok || fail "class 2: the device behind the link was replaced"
fi
# a link to a regular file: that file is replaced, the link stays
: >"$T/o/real.png"
ln -s real.png "$T/o/lr"
run --size 16x12 --format png -o "$T/o/lr" $SMALL
if [ $rc -eq 0 ] && [ "$(kind "$T/o/lr")" = l ] && [ -s "$T/o/real.png" ]; then ok; else
  fail "class 2: link to a regular file: exit $rc, $(ls -l "$T/o")"
fi
rm -f "$T/o/lr" "$T/o/real.png"
nothing_new "class 2"

# ---- 3: silent wrong image: numbers that overflow are refused at the media, file:line:col ----
for m in "frequency 1e100" "gain 1e30 octaves 16" "density { scale 1e-300 }" \
         "frequency 1e15 lacunarity 100" "lightscale 1e300 density 1e300"; do
  sed "s/density 5 stepsize/density 5 $m stepsize/" $SMALL >"$T/s/n.sds"
  run --size 16x12 -o "$T/o/n.png" "$T/s/n.sds"
  expect 3 "class 3: $m" "$T/s/n.sds:11:14: error:"
done
nothing_new "class 3"
# the frequency that overflowed an int in the noise (UBSan in the ASan build): renders, finite
sed "s/density 5 stepsize/density 5 frequency 1e9 stepsize/" $SMALL >"$T/s/f9.sds"
run --size 16x12 --stats="$T/s/f9.json" -o "$T/o/f9.exr" "$T/s/f9.sds"
if [ $rc -eq 0 ] && [ -s "$T/s/f9.json" ] && ! grep -q null "$T/s/f9.json"; then
  ok; else fail "class 3: frequency 1e9: exit $rc: $(head -c 300 "$L/err")"
fi
rm -f "$T/o/f9.exr"

# ---- 4: every failure named: libsd's message and the file it concerns ------------------------
# a tree of another media box loaded into this scene
sed 's/<-1, -1, -1>, <1, 1, 1>/<-2, -1, -1>, <1, 1, 1>/' $SMALL >"$T/s/other.sds"
run --mode on_demand --size 16x12 --save-tree "$T/s/other" -o "$T/s/other.png" "$T/s/other.sds"
[ $rc -eq 0 ] && ok || fail "class 4: --save-tree: exit $rc: $(cat "$L/err")"
run --mode on_demand --size 16x12 --load-tree "$T/s/other" -o "$T/o/x.png" $SMALL
expect 1 "class 4: a tree of another media box" "$T/s/other.pz: the tree covers"
# a damaged tree: libsd's own message with the file's name
head -c 200 "$T/s/other.pz" >"$T/s/bad.pz"
run --mode on_demand --size 16x12 --load-tree "$T/s/bad" -o "$T/o/x.png" $SMALL
expect 1 "class 4: a truncated tree" "$T/s/bad.pz: truncated"
# out of memory in compatible mode, unbounded (not under ASan: its shadow needs the address space)
if [ $asan = 0 ]; then
  (ulimit -v 150000; timeout 300 "$SDRAY" -q -t 1 --paper --mode compatible --cache-mb 0 --size 16x12 \
    -o "$T/o/x.png" $SMALL >"$L/out" 2>"$L/err" </dev/null)
  rc=$?
  expect 1 "class 4: out of memory" "of class +Z"
  grep -q "out of memory" "$L/err" && ok || fail "class 4: no reason: $(cat "$L/err")"
fi
nothing_new "class 4"

# ---- 5: hang: FIFOs given as inputs are refused without blocking ------------------------------
mkfifo "$T/s/t.pz" "$T/s/ref.exr" "$T/s/scene.sds"
run --mode on_demand --size 16x12 --load-tree "$T/s/t" -o "$T/o/x.png" $SMALL
expect 1 "class 5: --load-tree of a FIFO" "a FIFO, not a regular file"
run --size 16x12 --reference "$T/s/ref.exr" -o "$T/o/x.png" $SMALL
expect 1 "class 5: --reference of a FIFO" "is a FIFO, not a regular file"
run --size 16x12 -o "$T/o/x.png" "$T/s/scene.sds"
expect 3 "class 5: a FIFO scene without a writer" "error:"
printf '#include "%s"\n' "$T/s/t.pz" >"$T/s/inc.sds"
run --size 16x12 -o "$T/o/x.png" "$T/s/inc.sds"
expect 3 "class 5: #include of a FIFO" "error:"
# a scene through a pipe still works (process substitution gives one)
cat $SMALL | timeout 60 "$SDRAY" -q --size 16x12 -o "$T/o/p.png" /dev/stdin 2>"$L/err"
rc=$?
if [ $rc -eq 0 ] && [ -s "$T/o/p.png" ]; then ok; else fail "class 5: a scene from a pipe: $rc"; fi
rm -f "$T/o/p.png" "$T/s/t.pz"
nothing_new "class 5"

# ---- 6: unbounded memory: sparse and endless inputs under a memory limit ----------------------
truncate -s 2G "$T/s/sparse.pz"
truncate -s 2G "$T/s/sparse.exr"
lim=600000
[ $asan = 1 ] && lim=0
limited() {
  if [ $lim -gt 0 ]; then
    (ulimit -v $lim; timeout 120 "$SDRAY" -q "$@" >"$L/out" 2>"$L/err" </dev/null)
  else
    timeout 120 "$SDRAY" -q "$@" >"$L/out" 2>"$L/err" </dev/null
  fi
  rc=$?
}
limited --mode on_demand --size 16x12 --load-tree "$T/s/sparse" -o "$T/o/x.png" $SMALL
expect 1 "class 6: a 2 GiB sparse tree" "not an sd-tree dump"
limited --size 16x12 --reference "$T/s/sparse.exr" -o "$T/o/x.png" $SMALL
expect 1 "class 6: a 2 GiB sparse reference" "neither an EXR nor a PNG"
if [ $root = 1 ]; then
  mknod "$T/s/zero" c 1 5 # the zero device's numbers
  limited --size 16x12 --reference "$T/s/zero" -o "$T/o/x.png" $SMALL
  expect 1 "class 6: --reference of /dev/zero's kind" "a character device, not a regular file"
  ln -sf zero "$T/s/z.pz"
  limited --mode on_demand --size 16x12 --load-tree "$T/s/z" -o "$T/o/x.png" $SMALL
  expect 1 "class 6: --load-tree of /dev/zero's kind" "not a regular file"
fi
# a reference whose header claims another size: refused before its pixels are allocated
run --size 32x24 -o "$T/s/r32.exr" $SMALL
run --size 16x12 --reference "$T/s/r32.exr" -o "$T/o/x.png" $SMALL
expect 1 "class 6: a reference of another size" "the image is 32x24, not 16x12"
rm -f "$T/s/sparse.pz" "$T/s/sparse.exr"
nothing_new "class 6"

# ---- 7: output left after a failure: every output is written at the end, all or none ---------
run --size 16x12 --reference "$T/s/nosuch.exr" -o "$T/o/r.png" $SMALL
expect 1 "class 7: --reference of a missing file" "nosuch.exr: cannot open"
# a reference that cannot be decoded: found only after the render; still no image
printf 'not an image' >"$T/s/junk.exr"
run --size 16x12 --reference "$T/s/junk.exr" -o "$T/o/r.png" $SMALL
expect 1 "class 7: an undecodable reference" "neither an EXR nor a PNG"
# a --dump whose write fails (the file size limit): no image, no stats, no dump
(ulimit -f 40; timeout 120 "$SDRAY" -q --mode on_demand --size 32x24 --dump "$T/o/e.dump" \
  --stats="$T/o/e.json" -o "$T/o/e.png" $SMALL >"$L/out" 2>"$L/err" </dev/null)
rc=$?
expect 1 "class 7: a --dump that fails with EFBIG" "File too large"
# frames: a later frame's failure leaves no earlier frame
run --mode on_demand --size 16x12 --frames 2 --reference "$T/s/junk.exr" -o "$T/o/f.png" $SMALL
expect 1 "class 7: frames with a bad reference" "neither an EXR nor a PNG"
nothing_new "class 7"

# ---- 8: temporaries left, reason lost: a file size limit (SIGXFSZ is ignored) -----------------
(ulimit -f 2; timeout 60 "$SDRAY" -q --size 64x48 -o "$T/o/x.png" $SMALL >"$L/out" 2>"$L/err" </dev/null)
rc=$?
expect 1 "class 8: ulimit -f 2" "$T/o/x.png: write failed: File too large"
nothing_new "class 8: the image's temporary"
# (2 KiB: the 32x24 image fits, its tree's compact dump, about 3.7 KB, does not)
(ulimit -f 2; timeout 120 "$SDRAY" -q --mode on_demand --size 32x24 --save-tree "$T/o/s" \
  -o "$T/o/x.png" $SMALL >"$L/out" 2>"$L/err" </dev/null)
rc=$?
expect 1 "class 8: --save-tree under ulimit -f" "File too large"
nothing_new "class 8: the trees' temporaries"

# ---- 10: a cache budget never stalls compatible mode -----------------------------------------
# (work, not time: bisections and samples with a 1 MiB budget against none; not under ASan).
# The published method (--paper): the default economy needs no budget on so small an image
if [ $asan = 0 ]; then
  run -t 1 --paper --mode compatible --cache-mb 0 --size 8x6 --stats="$T/s/c0.json" -o "$T/o/c0.png" $SMALL
  rc0=$rc
  run -t 1 --paper --mode compatible --cache-mb 1 --size 8x6 --stats="$T/s/c1.json" -o "$T/o/c1.png" $SMALL
  if [ $rc0 -eq 0 ] && [ $rc -eq 0 ] && awk -v b0="$(json bisections "$T/s/c0.json")" \
       -v b1="$(json bisections "$T/s/c1.json")" -v s0="$(json new_samples "$T/s/c0.json")" \
       -v s1="$(json new_samples "$T/s/c1.json")" 'BEGIN { exit !(b1 <= 10 * b0 && s1 <= 10 * s0) }'
  then ok; else
    fail "class 10: --cache-mb 1: $(json bisections "$T/s/c1.json") bisections, $(json new_samples "$T/s/c1.json") samples; unbounded $(json bisections "$T/s/c0.json"), $(json new_samples "$T/s/c0.json")"
  fi
  grep -q "cannot hold the conforming tree" "$L/err" && ok || fail "class 10: no warning"
  rm -f "$T/o/c0.png" "$T/o/c1.png"
fi

# ---- 11: options that do nothing: refused or warned in mode march ----------------------------
for opt in "--dump $T/o/d.dump" "--save-tree $T/o/s" "--load-tree $T/o/s"; do
  # shellcheck disable=SC2086
  run --mode march --size 16x12 $opt -o "$T/o/x.png" $SMALL
  expect 2 "class 11: $opt in march" "needs an interpolating mode"
done
# (frames are rendered in march too, by the animation clock; a camera step needs frames)
run --mode march --size 16x12 --camera-step 0,0,1 -o "$T/o/x.png" $SMALL
expect 2 "class 11: --camera-step without --frames" "give --frames"
run --mode march --size 16x12 --frames 2 --dump "$T/o/d.dump" -o "$T/o/x.png" $SMALL
expect 2 "class 11: --dump with --frames in march" "needs an interpolating mode"
run --mode march --size 16x12 --threshold 0.1 --depth 20 --compare -o "$T/o/x.png" $SMALL
expect 0 "class 11: tuning options in march" "warning: --threshold --depth --compare: no effect"
rm -f "$T/o/x.png"
# a scene without media falls back to march: the same rules
printf 'camera { location <0,0,-5> look_at 0 } sphere { 0, 1 pigment { rgb 1 } }\n' >"$T/s/nomedia.sds"
run --mode on_demand --size 16x12 --dump "$T/o/d.dump" -o "$T/o/x.png" "$T/s/nomedia.sds"
expect 2 "class 11: --dump without media" "the scene has no media"
nothing_new "class 11"

# ---- 12: statistics that lie: --stats reports the loaded trees' parameters -------------------
run --mode on_demand --size 16x12 --threshold 0.05 --depth 30 --save-tree "$T/s/p" -o "$T/o/x.png" $SMALL
run --mode on_demand --size 16x12 --threshold 0.2 --depth 12 --load-tree "$T/s/p" \
  --stats="$T/s/p.json" -o "$T/o/x.png" $SMALL
expect 0 "class 12: --load-tree with other parameters" "those are used"
if [ "$(json threshold "$T/s/p.json")" = 0.05 ] && [ "$(json depth "$T/s/p.json")" = 30 ]; then
  ok; else fail "class 12: --stats says threshold $(json threshold "$T/s/p.json"), depth $(json depth "$T/s/p.json")"
fi
rm -f "$T/o/x.png"

# ---- 13: silent truncation: a NUL byte in an #include name ----------------------------------
cp $SMALL "$T/s/a.sds"
printf '#include "a.sds\000junk"\n' >"$T/s/nul.sds"
run --size 16x12 -o "$T/o/x.png" "$T/s/nul.sds"
expect 3 "class 13: #include with a NUL byte" "NUL byte in a string"
nothing_new "class 13"

# ---- 18: memory: compatible mode is bounded by default ---------------------------------------
if [ $asan = 0 ]; then
  run -t 1 --mode compatible --size 16x12 --stats="$T/s/d.json" -o "$T/o/d.png" $SMALL
  kb=$(json peak_rss_kb "$T/s/d.json")
  if [ $rc -eq 0 ] && [ "$(json cache_bytes "$T/s/d.json")" = 16777216 ] && [ "$kb" -lt 200000 ]; then
    ok; else fail "class 18: exit $rc, budget $(json cache_bytes "$T/s/d.json"), peak $kb KiB"
  fi
  rm -f "$T/o/d.png"
fi

echo "test_robust: $checks checks passed, $fails failed"
[ "$fails" -eq 0 ]
