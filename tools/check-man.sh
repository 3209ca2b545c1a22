#!/bin/sh
# tools/check-man.sh BINARY MANPAGE: every long option that BINARY --help lists is in MANPAGE.
bin=$1; man=$2
help=$("$bin" --help 2>&1 | grep -oE '^ +(-[A-Za-z], )?--[a-z0-9-]+' | sed 's/.*--/--/' | sort -u)
page=$(sed -e 's/\\f[A-Z]//g' -e 's/\\-/-/g' "$man" | grep -oE -- '--[a-z0-9-]+' | sort -u)
missing=$(printf '%s\n' "$help" | while read -r o; do
  printf '%s\n' "$page" | grep -qx -- "$o" || printf '%s ' "$o"; done)
if [ -n "$missing" ]; then
  echo "$man lacks options that $bin --help lists: $missing"
  exit 1
fi
echo "$man documents all $(printf '%s\n' "$help" | wc -l) long options of $(basename "$bin") --help"
