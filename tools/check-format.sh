#!/bin/sh
# tools/check-format.sh FILE...: fail if clang-format (with the repository's .clang-format)
# would change one of the files; prints the diff of each. The style is pinned to clang-format 14
# (Debian 12, what CI runs): another major version formats some constructs differently, so there
# the check reports the version and does not judge.
set -u
want=14
ver=$(clang-format --version 2>/dev/null | sed -n 's/.*version \([0-9][0-9]*\)\..*/\1/p')
if [ -z "$ver" ]; then echo "check-format: clang-format not found"; exit 1; fi
if [ "$ver" != "$want" ]; then
  echo "check-format: clang-format $ver here, the style is pinned to $want: not checked"
  exit 0
fi
bad=0
for f in "$@"; do
  if ! clang-format --style=file "$f" | diff -u "$f" - >/tmp/check-format.$$ 2>&1; then
    echo "$f is not formatted (make format); the difference:"
    sed 's/^/    /' /tmp/check-format.$$ | head -40
    bad=$((bad + 1))
  fi
done
rm -f /tmp/check-format.$$
[ $bad -eq 0 ] || { echo "check-format: $bad of $# files need make format"; exit 1; }
echo "check-format: all $# files formatted (clang-format $ver)"
