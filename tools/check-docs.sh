#!/bin/sh
# tools/check-docs.sh HEADER...: fail if a function declared in a public header has no doc
# comment. A declaration is documented when a comment ends on the line before it, or before the
# contiguous group of declarations it belongs to (a blank line ends a group).
status=0
for h in "$@"; do
  awk -v file="$h" '
    function flush() { }
    /^[ \t]*$/ { grouped = 0; indecl = 0; next }
    /\*\/[ \t]*$/ { commented = 1; grouped = 1; incomment = 0; next }
    /^[ \t]*\/\*/ { incomment = 1 }
    incomment { next }
    /^(SD_API )?[a-z_].*(^|[^a-z_])sd_[a-z0-9_]+[ \t]*\(/ && !/^typedef/ && !/^#/ {
      if (!grouped) { printf "%s:%d: undocumented: %s\n", file, NR, $0; bad = 1 }
      grouped = 1; next
    }
    { }
    END { exit bad }
  ' "$h" || status=1
done
if [ $status -eq 0 ]; then echo "every function in $# headers is documented"; fi
exit $status
