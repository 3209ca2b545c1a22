#!/bin/sh
# test_limits.sh: sdray given hostile input ends with a clear error and a non-zero exit, never a
# crash or a hang, and leaves no output file: sizes and ray counts past their limits (command
# line and scene), NaN/inf/huge numbers, deep nesting of blocks, expressions and directives,
# include cycles, endless loops, over-long strings and identifiers, binary data, /dev/zero, a
# directory, a file over the size limit, a garbage tree dump, a scene asking for a 4 GiB image
# under a memory limit. And determinism: the same scene, options and threads give the same bytes.
# The limits and what happens past them are listed in docs/robustness.md.
#
# Run from the repository root as  SDRAY=<binary> TMPDIR=build/tmp sh tests/sdray/test_limits.sh
set -u

: "${SDRAY:?set SDRAY to the sdray binary}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_limits.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
L=$T/log
mkdir "$T/log" "$T/o" "$T/s"
SMALL=tests/sdray/cli/small.sds
. tests/sdray/lib.sh

# run ARGS...: sdray with a time limit (a hang is exit 124), stdout/stderr to $L, exit in $rc
run() {
  timeout 60 "$SDRAY" -q "$@" >"$L/out" 2>"$L/err" </dev/null
  rc=$?
}

# refused CODE WHAT TEXT: exit CODE (a crash is >= 128, a hang 124), stderr has TEXT, nothing in $T/o
refused() {
  if exit_has "$@"; then
    if [ -n "$(ls -A "$T/o")" ]; then fail "$2: files left: $(ls -A "$T/o")"; else ok; fi
  fi
  rm -f "$T/o/"*
}

# scene NAME TEXT: write $T/s/NAME.sds with a camera, a light and a tiny image before TEXT
scene() {
  printf '%s\n%s\n' 'camera { location <0, 0, -5> look_at <0, 0, 0> angle 40 }
light_source { <5, 5, -5> color rgb 1 }
render { width 8 height 6 rays 1 }' "$2" >"$T/s/$1.sds"
}

# ---- command-line limits (exit 2) ---------------------------------------------------------
for opt in "--width 16385" "--width 1e9" "--height 0" "--height -5" "--rays 1000000000" \
           "--rays 1025" "--rays 8" "--threads 1000000000" "--frames 1e9" "--threshold nan" \
           "--threshold inf" "--cache-mb -1" "--cache-mb nan" "--depth 1e9" \
           "--width 99999999999999999999999"; do
  # shellcheck disable=SC2086
  run $opt -o "$T/o/out.png" "$SMALL"
  refused 2 "option $opt" "sdray: error:"
done

# ---- scene limits (exit 3, file:line:col: error:) ------------------------------------------
scene width 'render { width 1000000000 }'
scene height 'render { height 16385 }'
scene rays 'render { rays 1000000000 }'
scene nan 'sphere { 0, sqrt(-1) }'
scene inf 'sphere { 0, 1e309 }'
scene overflow 'sphere { 0, 1e300 * 1e300 }'
scene pow 'sphere { 0, pow(10, 400) }'
scene div0 'sphere { 0, 1 / 0 }'
scene nanmedia 'box { -1, 1 hollow interior { media { density sqrt(-1) } } }'
scene scale0 'sphere { 0, 1 scale 0 }'
scene loop '#declare i = 0; #while (1) #declare i = i + 1; #end'
python3 - "$T/s" <<'EOF'
import sys
d = sys.argv[1]
head = 'camera { location <0,0,-5> look_at 0 } render { width 8 height 6 rays 1 }\n'
scenes = {
    'deep_expr': '#declare A = ' + '(' * 1000 + '1' + ')' * 1000 + ';',
    'deep_block': 'union { ' * 1000 + 'sphere { 0, 1 }' + ' }' * 1000,
    'deep_if': '#if (1) ' * 1000 + '#end ' * 1000,
    'long_string': '#declare S = "' + 'a' * 5000 + '";',
    'long_ident': '#declare ' + 'a' * 5000 + ' = 1;',
    'long_number': '#declare N = ' + '9' * 5000 + ';',
    'objects': '#declare i = 0; #while (i < 200000) sphere { 0, 1 } #declare i = i + 1; #end',
}
for name, text in scenes.items():
    with open(d + '/' + name + '.sds', 'w') as f:
        f.write(head + text + '\n')
EOF
for s in width height rays nan inf overflow pow div0 nanmedia scale0 loop \
         deep_expr deep_block deep_if long_string long_ident long_number objects; do
  run -o "$T/o/out.png" "$T/s/$s.sds"
  refused 3 "scene $s" "$T/s/$s.sds:"
  grep -q ": error: " "$L/err" || fail "scene $s: no ': error: ' in $(head -c 300 "$L/err")"
done

# include cycles and self-includes (the parser tests' fixtures)
for s in include_cycle include_self; do
  run -o "$T/o/out.png" "tests/sdray/parser/$s.sds"
  refused 3 "$s" "error:"
done

# includes nested 20 deep (no cycle): past the include depth limit
i=0
while [ $i -lt 20 ]; do
  printf '#include "chain%d.inc"\n' $((i + 1)) >"$T/s/chain$i.inc"
  i=$((i + 1))
done
: >"$T/s/chain20.inc"
cp "$T/s/chain0.inc" "$T/s/chain.sds"
run -o "$T/o/out.png" "$T/s/chain.sds"
refused 3 "includes 20 deep" "#include nested too deeply"

# not scenes at all: binary data, /dev/zero (endless), a directory, an oversized file, nothing
printf '\177ELF\002\001\001\000\000\377\376\000' >"$T/s/binary.sds"
run -o "$T/o/out.png" "$T/s/binary.sds"
refused 3 "binary file" "$T/s/binary.sds:1:1: error:"
run -o "$T/o/out.png" /dev/zero
refused 3 "/dev/zero" "/dev/zero:1:1: error:"
run -o "$T/o/out.png" "$T/s"
refused 3 "a directory" "error:"
head -c 17000000 /dev/zero | tr '\0' ' ' >"$T/s/big.sds"
run -o "$T/o/out.png" "$T/s/big.sds"
refused 3 "a 17 MB file" "too large"
rm -f "$T/s/big.sds"
run -o "$T/o/out.png" "$T/s/missing.sds"
refused 3 "a missing file" "error:"

# an empty scene is valid (all defaults): it renders a picture (black, no camera given)
: >"$T/s/empty.sds"
run --size 8x6 --rays 1 -o "$T/o/empty.png" "$T/s/empty.sds"
if [ "$rc" -eq 0 ] && [ -s "$T/o/empty.png" ]; then ok; else fail "empty scene: exit $rc"; fi
rm -f "$T/o/"*

# huge but finite numbers either render or are refused with a message; never a crash or hang
scene huge 'sphere { <1e308, 0, 0>, 1e308 } sphere { 0, 1 scale 1e300 }
box { -1, 1 hollow interior { media { density 1e30 stepsize 1e-12 } } }'
run -o "$T/o/huge.png" "$T/s/huge.sds"
if [ "$rc" -eq 0 ] || { [ "$rc" -ge 1 ] && [ "$rc" -le 3 ] && [ -s "$L/err" ]; }; then ok; else
  fail "huge numbers: exit $rc: $(head -c 300 "$L/err")"
fi
rm -f "$T/o/"*

# a garbage tree dump given to --load-tree: refused, nothing written
head -c 4096 "$SMALL" >"$T/s/t.px"
for c in nx py ny pz nz; do cp "$T/s/t.px" "$T/s/t.$c"; done
run --mode compatible --load-tree "$T/s/t" -o "$T/o/out.png" "$SMALL"
if [ "$rc" -ge 1 ] && [ "$rc" -le 3 ] && [ -s "$L/err" ] && [ -z "$(ls -A "$T/o")" ]; then ok; else
  fail "garbage --load-tree: exit $rc, files: $(ls -A "$T/o"): $(head -c 300 "$L/err")"
fi
rm -f "$T/o/"*

# a scene that asks for the largest image (16384 x 16384, 4 GiB of pixels) under a 2 GiB memory
# limit: a clear error, no file. Not under ASan, whose shadow memory needs the address space.
case $SDRAY in
*asan*) ;;
*)
  scene terabytes 'render { width 16384 height 16384 rays 1024 }'
  (ulimit -v 2000000; timeout 60 "$SDRAY" -q -o "$T/o/out.exr" "$T/s/terabytes.sds" \
    >"$L/out" 2>"$L/err" </dev/null)
  rc=$?
  refused 1 "a 4 GiB image under a 2 GiB limit" "out of memory"
  ;;
esac

# ---- determinism: the same scene, options and threads give the same bytes -----------------
for args in "--threads 2" "--threads 1" "--threads 2 --mode none" \
            "--threads 2 --mode on_demand --passes 2"; do
  # shellcheck disable=SC2086
  run $args -o "$T/o/a.exr" "$SMALL"
  rc1=$rc
  # shellcheck disable=SC2086
  run $args -o "$T/o/b.exr" "$SMALL"
  if [ "$rc1" -eq 0 ] && [ "$rc" -eq 0 ] && cmp -s "$T/o/a.exr" "$T/o/b.exr"; then ok; else
    fail "not deterministic: $args (exit $rc1/$rc)"
  fi
  rm -f "$T/o/"*
done

echo "test_limits: $checks checks passed, $fails failed"
[ "$fails" -eq 0 ]
