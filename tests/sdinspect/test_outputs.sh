#!/bin/sh
# test_outputs.sh: sdinspect touches nothing but its outputs, reads only regular files and
# leaves no half-written file (docs/robustness.md, classes 1, 2, 5, 6 and 9): --vtu, --vtp and
# -o refuse a FIFO, a device node (made with mknod in the temporary directory as root, never the
# real /dev) and links to them; a link to a regular file is followed and stays; --info and
# --camera refuse a FIFO or a device as the dump or the pixel map without blocking; under a file
# size limit the old file stays whole and the reason is named (no crash in the ASan build).
# Given SDINSPECT, SDI_DUMPS, TMPDIR; run from the repository root.
set -u
. tests/sdinspect/lib.sh
sdi_begin outputs
src=$SDI_DUMPS/ondemand.dump
root=0
[ "$(id -u)" = 0 ] && root=1
kind() { ls -ld "$1" 2>/dev/null | cut -c1; }

mkfifo "$d/fifo"
ln -s fifo "$d/lf"
ln -s nowhere/x "$d/dangling"
[ $root = 1 ] && mknod "$d/dev" c 1 3
for t in fifo lf dangling dev; do
  [ $t = dev ] && [ $root = 0 ] && continue
  expect_fail 1 "sdinspect: error: .*$t" --vtu "$d/$t" "$src"
  expect_fail 1 "sdinspect: error: .*$t" --vtp "$d/$t" --slice 2=mid,3=mid "$src"
done
[ "$(kind "$d/fifo")" = p ] || no "the FIFO was replaced"
[ $root = 0 ] || [ "$(kind "$d/dev")" = c ] || no "the device node was replaced"
[ "$(kind "$d/lf")" = l ] && [ "$(kind "$d/dangling")" = l ] || no "a link was replaced"

# a link to a regular file: the file gets the slice, the link stays
: >"$d/real.vtu"
ln -s real.vtu "$d/lr.vtu"
if timeout 120 "$SDINSPECT" --vtu "$d/lr.vtu" "$src" >"$d/out" 2>"$d/err" && [ -s "$d/real.vtu" ] &&
   [ "$(kind "$d/lr.vtu")" = l ]; then echo "ok   link to a regular file"; else
  no "--vtu through a link to a regular file: $(cat "$d/err")"
fi

# inputs: a FIFO or a device as the dump or as the pixel map is refused at once
expect_fail 1 "not a regular file" --info "$d/fifo"
[ $root = 1 ] && expect_fail 1 "not a regular file" --info "$d/dev"
expect_fail 1 "not a regular file" --camera --info --pixels "$d/fifo" "$src"

# class 9: the old file stays whole under a file size limit, the reason is named
timeout 120 "$SDINSPECT" --vtu "$d/old.vtu" "$src" >"$d/out" 2>"$d/err" || no "--vtu: $(cat "$d/err")"
before=$(cksum <"$d/old.vtu")
(ulimit -f 4; timeout 120 "$SDINSPECT" --vtu "$d/old.vtu" --slice 3=25% "$src" >"$d/out" 2>"$d/err")
rc=$?
if [ $rc -eq 1 ] && grep -q "File too large" "$d/err" && [ "$(cksum <"$d/old.vtu")" = "$before" ]; then
  echo "ok   (1): $(head -n 1 "$d/err")"; else
  no "ulimit -f: exit $rc, old.vtu $(wc -c <"$d/old.vtu") bytes: $(cat "$d/err")"
fi
if ls -A "$d" | grep -q "tmp"; then no "temporaries left: $(ls -A "$d")"; fi
rm -f "$d/fifo" "$d/dev"
exit $fail
