#!/bin/sh
# tools/run-doc-commands.sh WORKDIR FILE...: run every shell command block of the given
# Markdown files, as written and in order, in a fresh copy of the repository; fail on the first
# command that fails.
#
# Blocks are marked by their info string (the word after the opening ```):
#   sh           runs;
#   sh norun     shown as shell, not run (a command that needs a person, a display, or minutes);
#   c            compiled (cc -std=c99 -Wall -Wextra -Wpedantic -Werror -fsyntax-only, with
#                libsd's headers): a C snippet must at least be valid C;
#   text, ...    not run (output samples, grammars, scene files);
#   no tag       an error: every block says what it is.
# The premise is the README's: a fresh clone in which `make render` and `make check` ran. The
# copy (tracked and untracked-but-not-ignored files, times kept) gets the real build directory
# as `build`, so nothing is rebuilt, and the script runs `make render` there first. `make check`
# is what runs this. Sizes are made small where a variable allows: `make render` gets
# RENDER_FLAGS="--size $DOC_SIZE", and every sdray command line gets `--size $DOC_SIZE` in place
# of its own size (or in addition, when it gives none). Each file's blocks run under one private
# X server (xvfb-run -a), so that sdinspect's pictures do not each start their own: a command
# that opens a window would wait for a person, so such commands are `sh norun`.
#
# Environment: BUILD (default build), DOC_SIZE (default 16x12: compatible mode's trees are large
# even for few rays; DOC_SIZE=asis keeps the documents' sizes, e.g. to remake docs/img's
# pictures), DOC_TIMEOUT (seconds per file, default 600).
set -eu
work=$1; shift
BUILD=${BUILD:-build}
DOC_SIZE=${DOC_SIZE:-16x12}
DOC_TIMEOUT=${DOC_TIMEOUT:-600}
root=$(pwd)
build_abs=$(cd "$BUILD" && pwd)

rm -rf "$work"
mkdir -p "$work/repo" "$work/scripts" "$work/logs"
work=$(cd "$work" && pwd)
git ls-files -co --exclude-standard -z | xargs -0 tar -cf - --no-recursion | tar -xf - -C "$work/repo"
ln -s "$build_abs" "$work/repo/build"

# Extract the blocks of FILE into a bash script; exit 3 on an untagged block.
extract() {
  awk -v file="$1" -v size="$DOC_SIZE" '
    function flush_line(l,    m) {
      # sdray as a command word: give it the small size
      if (size != "asis" && l ~ /(^|[ \/;|&(])sdray( |$)/) {
        if (l ~ /(^| )(-s|--size)[ =][0-9]+x[0-9]+/)
          gsub(/(-s|--size)[ =][0-9]+x[0-9]+/, "--size " size, l)
        else
          sub(/sdray( |$)/, "sdray --size " size " ", l)
      }
      print l
    }
    /^```/ {
      if (!inblock) {
        inblock = 1; info = substr($0, 4); sub(/[ \t]+$/, "", info)
        if (info == "") { printf "%s:%d: a code block without a tag (sh, sh norun, text, ...)\n", file, NR > "/dev/stderr"; bad = 1 }
        run = (info == "sh"); csrc = (info == "c")
        if (run) { printf "echo \"== %s:%d\"\n", file, NR }
        if (csrc) {
          printf "echo \"== %s:%d (C, compiled)\"\n", file, NR
          printf "cat >\"$DOC_C\" <<'"'"'SD_DOC_C_EOF'"'"'\n"
        }
      } else {
        if (csrc) {
          print "SD_DOC_C_EOF"
          print "cc -std=c99 -Wall -Wextra -Wpedantic -Werror -fsyntax-only -Ilibsd/include -x c \"$DOC_C\""
        }
        inblock = 0; run = 0; csrc = 0
      }
      next
    }
    inblock && run { flush_line($0) }
    inblock && csrc { print }
    END { exit bad ? 3 : 0 }
  ' "$1"
}

fail=0
n=0
for f in "$@"; do
  n=$((n + 1))
  s="$work/scripts/$n-$(echo "$f" | tr '/.' '__').sh"
  { echo 'PS4='"'"'+ [${SECONDS}s] '"'"'; set -x'; extract "$f"; } >"$s" || { fail=1; continue; }
done
[ $fail -eq 0 ] || { echo "run-doc-commands: tag every code block"; exit 1; }

cd "$work/repo"
echo "== make render RENDER_FLAGS=--size $DOC_SIZE (the README's first command)"
unset DISPLAY
rflags="--size $DOC_SIZE"
[ "$DOC_SIZE" != asis ] || rflags=
if ! make --no-print-directory render RENDER_FLAGS="$rflags" >"$work/logs/0-render.log" 2>&1; then
  tail -n 30 "$work/logs/0-render.log"; exit 1
fi
# run CMD... under a private X server when xvfb-run exists (sdinspect starts one itself otherwise)
with_x() {
  if command -v xvfb-run >/dev/null 2>&1; then
    xvfb-run -a -s "-screen 0 1280x1024x24 -noreset" "$@"
  else
    "$@"
  fi
}
blocks=0
n=0
for f in "$@"; do
  n=$((n + 1))
  s="$work/scripts/$n-$(echo "$f" | tr '/.' '__').sh"
  nb=$(grep -c '^echo "== ' "$s" || true)
  blocks=$((blocks + nb))
  [ "$nb" -gt 0 ] || continue
  log="$work/logs/$n.log"
  start=$(date +%s)
  if DOC_C="$work/snippet.c" with_x timeout "$DOC_TIMEOUT" bash -e -o pipefail "$s" >"$log" 2>&1; then
    echo "ok   $f: $nb blocks ($(( $(date +%s) - start ))s)"
  else
    rc=$?
    echo "FAIL $f (exit $rc): the last block and command run:"
    grep '^== ' "$log" | tail -n 1 | sed 's/^/    /'
    tail -n 25 "$log" | sed 's/^/    /'
    fail=1
  fi
done
cd "$root"
[ $fail -eq 0 ] || exit 1
echo "run-doc-commands: $blocks command blocks of $# files ran (sizes $DOC_SIZE), no error"
