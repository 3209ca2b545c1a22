#!/bin/sh
# test_errors.sh: bad input: damaged, truncated, missing or foreign dumps give libsd's message
# as "sdinspect: error: ...", exit 1 and no output file; bad options exit 2 with a message.
# Given SDINSPECT, SDI_DUMPS, TMPDIR; run from the repository root.
set -u
. tests/sdinspect/lib.sh
sdi_begin errors
src=$SDI_DUMPS/ondemand.dump
size=$(wc -c <"$src")
head -c $((size / 2)) "$src" >"$d/trunc.dump"
cp "$src" "$d/flip.dump"
# one byte in the middle of the node records, changed
printf '\377' | dd of="$d/flip.dump" bs=1 seek=$((size / 3)) conv=notrunc 2>/dev/null
printf 'not a dump at all\n' >"$d/text.dump"
: >"$d/empty.dump"
for f in trunc flip text empty; do
  expect_fail 1 "sdinspect: error: .*$f.dump" --vtu "$d/o.vtu" "$d/$f.dump"
done
expect_fail 1 "sdinspect: error: cannot open $d/missing.dump" --vtu "$d/o.vtu" "$d/missing.dump"
expect_fail 1 "sdinspect: error: .* is a directory, not a regular file" --vtu "$d/o.vtu" "$d"
# a damaged second dump is reported too, and nothing is rendered (no X server needed)
expect_fail 1 "flip.dump" -o "$d/o.png" "$src" "$d/flip.dump"
expect_fail 2 "unknown option" --frobnicate "$src"
expect_fail 2 "no dump given" --vtu "$d/o.vtu"
expect_fail 2 "bad --slice" --slice 7=0 --vtu "$d/o.vtu" "$src"
expect_fail 2 "bad --slice value" --slice 1=abc --vtu "$d/o.vtu" "$src"
expect_fail 2 "outside the domain" --slice 1=5 --vtu "$d/o.vtu" "$src"
expect_fail 2 "unknown field" --color nope --vtu "$d/o.vtu" "$src"
expect_fail 2 "bad --size" --size 3x3 -o "$d/o.png" "$src"
expect_fail 2 "only 1 dump" --pair 1 --vtu "$d/o.vtu" "$src"
expect_fail 2 "needs a value" "$src" --vtu
# an unwritable target: an error, no partial file
expect_fail 1 "cannot create a file in directory" --vtu "$d/nodir/o.vtu" "$src"
"$SDINSPECT" --help | grep -q "^examples:" || { echo "FAIL: --help has no examples"; fail=1; }
exit $fail
