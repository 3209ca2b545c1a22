#!/bin/sh
# tools/check-docs.sh: the documentation holds together. Run from the repository root.
#
#  1. Every function declared in an installed header (libsd/include/sd/*.h) carries a doc
#     comment and is exported (SD_API). A declaration is documented when a comment ends on the
#     line before it, or before the contiguous group of declarations it belongs to (a blank line
#     ends a group).
#  2. Every link and path that the documents, headers and source comments cite resolves inside
#     the repository: markdown links `[text](target)`, file names `NAME.md`, and paths that
#     start with a top-level directory of the repository (`libsd/src/tree.c`, `docs/img/x.png`)
#     or with `../`. A path resolves relative to the citing file's directory or to the
#     repository root. A cited section, `NAME.md §7.2`, must be a heading of NAME.md that
#     starts with that number. Skipped: URLs, build products (`build/...`), paths with a
#     wildcard or a variable, and the example corpus of the fuzzers.
# Prints each problem as FILE:LINE: ... and exits 1 if there is any.
set -u
status=0

# ---- 1. documented and exported -------------------------------------------------------------
for h in libsd/include/sd/*.h; do
  awk -v file="$h" '
    /^[ \t]*$/ { grouped = 0; next }
    /\*\/[ \t]*$/ { grouped = 1; incomment = 0; next }
    /^[ \t]*\/\*/ { incomment = 1 }
    incomment { next }
    /^(SD_API )?[a-z_].*(^|[^a-z_])sd_[a-z0-9_]+[ \t]*\(/ && !/^typedef/ && !/^#/ {
      if (!grouped) { printf "%s:%d: undocumented: %s\n", file, NR, $0; bad = 1 }
      if ($0 !~ /^SD_API /) { printf "%s:%d: not exported (no SD_API): %s\n", file, NR, $0; bad = 1 }
      grouped = 1; next
    }
    END { exit bad }
  ' "$h" || status=1
done
[ $status -eq 0 ] && echo "every function in $(ls libsd/include/sd/*.h | wc -l) installed headers is documented and SD_API"

# ---- 2. links and paths ---------------------------------------------------------------------
tops=$(ls -A | grep -v -e '^build$' -e '^\.git$' | tr '\n' '|' | sed 's/|$//; s/\./\\./g')
if ! git rev-parse --is-inside-work-tree >/dev/null 2>&1; then
  echo "check-docs: not a git work tree (the files to check are the tracked ones)"
  exit 1
fi
files=$(git ls-files -co --exclude-standard -- README.md CHANGELOG.md 'docs/*.md' 'docs/man/*' \
  '*.h' '*.c' '*.cpp' '*.mk' Makefile '*.sh' '*.sds' '*.pov' '.ci/*' '.clang-format' \
  ':!tests/fuzz/corpus/*' ':!tests/fuzz/regress/*' ':!tools/check-docs.sh' | sort -u)
tmp=${TMPDIR:-/tmp}/check-docs.$$
trap 'rm -f "$tmp"' EXIT
nrefs=0
for f in $files; do
  [ -f "$f" ] || continue
  dir=$(dirname "$f")
  # the text to search: in C and C++ sources without string literals (paths that a program
  # makes or names at run time are not citations)
  case "$f" in
    *.c | *.h | *.cpp) text() { sed 's/"\([^"\\]\|\\.\)*"/""/g' "$f"; } ;;
    *) text() { cat "$f"; } ;;
  esac
  # candidates, as LINE:TOKEN
  {
    case "$f" in
      *.md | docs/man/*) text | grep -noE '\]\([^) ]+\)' | sed 's/:\](/:/; s/)$//' ;;
    esac
    # repository paths: the last component has an extension, or the path ends in /
    text | grep -noE "(^|[^A-Za-z0-9_./-])(\\.\\./|($tops)/)[A-Za-z0-9_./%*\$-]*[A-Za-z0-9_*%\$/-]" |
      sed -E 's/^([0-9]+):[^A-Za-z0-9_.]?/\1:/' | grep -E '(\.[A-Za-z0-9]+|/)$'
    text | grep -noE '(^|[^A-Za-z0-9_./-])([A-Za-z0-9_.-]+/)*[A-Za-z0-9_-]+\.md( §[0-9]+(\.[0-9]+)?)?' |
      sed -E 's/^([0-9]+):[^A-Za-z0-9_]?/\1:/'
  } | sort -u >"$tmp"
  while IFS= read -r ref; do
    line=${ref%%:*}
    tok=${ref#*:}
    sect=
    case "$tok" in *" §"*) sect=${tok#* §}; tok=${tok%% §*} ;; esac
    case "$tok" in
      http://* | https://* | mailto:* | \#* | build/* | */build/* | *'*'* | *'%'* | *'$'* | '') continue ;;
    esac
    path=${tok%%#*}
    [ -n "$path" ] || continue
    nrefs=$((nrefs + 1))
    found=
    for cand in "$dir/$path" "$path"; do
      if [ -e "$cand" ]; then found=$cand; break; fi
    done
    if [ -z "$found" ]; then
      echo "$f:$line: '$tok' does not resolve inside the repository"
      status=1
      continue
    fi
    if [ -n "$sect" ]; then
      if ! grep -qE "^#+ $sect[. ]" "$found"; then
        echo "$f:$line: '$tok §$sect': $found has no section $sect"
        status=1
      fi
    fi
  done <"$tmp"
done
[ $status -eq 0 ] && echo "$nrefs links and paths in $(echo "$files" | wc -w) files resolve inside the repository"
exit $status
