#!/bin/sh
# test_abi.sh LIBSD_SO LIBSD_A: libsd's ABI as a program sees it.
#  - libsd.so exports exactly the functions (and the one dimension tag) that the installed
#    headers declare SD_API: no sd__ internal, nothing undeclared, nothing declared but missing;
#  - a program built with another SD_DIM than the library's does not link (shared or static),
#    and names the missing dimension tag; one built with the library's links and runs;
#  - the run-time version check accepts the headers it was built with, and refuses others.
set -eu
so=$1; a=$2
tmp=${TMPDIR:-/tmp}/sd-abi.$$
mkdir -p "$tmp"
trap 'rm -rf "$tmp"' EXIT
fail() { echo "test_abi: $*"; exit 1; }

# ---- exported symbols ------------------------------------------------------------------------
nm -D --defined-only "$so" | awk '$2 ~ /^[TDRBVWGSi]$/ {print $3}' | sort -u >"$tmp/exported"
dim=$(sed -n 's/^SD_DIM *?= *//p' Makefile)
# Declared: SD_API function names (the identifier before the first parenthesis) and the tag.
sed -n 's/^SD_API .*[^a-z0-9_]\(sd_[a-z0-9_]*\) *(.*/\1/p' libsd/include/sd/*.h >"$tmp/declared"
echo "sd_abi_dim_$dim" >>"$tmp/declared"
sort -u -o "$tmp/declared" "$tmp/declared"
internal=$(grep '^sd__' "$tmp/exported" || true)
[ -z "$internal" ] || fail "libsd.so exports internals: $(echo $internal)"
extra=$(comm -23 "$tmp/exported" "$tmp/declared")
[ -z "$extra" ] || fail "libsd.so exports symbols no header declares SD_API: $(echo $extra)"
missing=$(comm -13 "$tmp/exported" "$tmp/declared")
[ -z "$missing" ] || fail "declared SD_API but not exported by libsd.so: $(echo $missing)"
n=$(wc -l <"$tmp/exported")
[ "$n" -gt 50 ] || fail "only $n exported symbols: the list was not read"

# ---- the dimension guard ---------------------------------------------------------------------
cat >"$tmp/prog.c" <<'PROG'
#include <stdio.h>
#include <sd/sd.h>
int
main(void)
{
  if (!SD_VERSION_CHECK() || sd_version_check(SD_VERSION_MAJOR + 1, 0, 0) ||
      sd_version_check(SD_VERSION_MAJOR, SD_VERSION_MINOR + 1, 0)) {
    fprintf(stderr, "version check: library %s, headers %s\n", sd_version(), SD_VERSION_TEXT);
    return 1;
  }
  sd_simplex_t s;
  sd_simplex_root(0, &s);
  printf("SD_DIM %d, library %d, version %s\n", SD_DIM, sd_dim(), sd_version());
  return sd_dim() == SD_DIM && sd_simplex_tag(&s) == SD_DIM ? 0 : 1;
}
PROG
cflags="-std=c99 -Wall -Wextra -Wpedantic -Werror -Ilibsd/include"
libdir=$(dirname "$so")
cc $cflags -DSD_DIM="$dim" "$tmp/prog.c" -L"$libdir" -Wl,-rpath,"$libdir" -lsd -o "$tmp/ok" ||
  fail "a program with the library's SD_DIM=$dim does not link"
"$tmp/ok" || fail "the matching program failed"
cc $cflags -DSD_DIM="$dim" "$tmp/prog.c" "$a" -lm -lpthread -o "$tmp/ok-static" ||
  fail "a static program with SD_DIM=$dim does not link"
"$tmp/ok-static" || fail "the matching static program failed"
for d in 2 3 4; do
  [ "$d" = "$dim" ] && continue
  for how in shared static; do
    if [ $how = shared ]; then lib="-L$libdir -lsd"; else lib="$a -lm -lpthread"; fi
    if cc $cflags -DSD_DIM=$d "$tmp/prog.c" $lib -o "$tmp/bad" 2>"$tmp/err"; then
      fail "a program built with SD_DIM=$d linked against the $dim-D library ($how)"
    fi
    grep -q "sd_abi_dim_$d" "$tmp/err" ||
      fail "SD_DIM=$d ($how) failed to link, but not on the dimension tag: $(cat "$tmp/err")"
  done
done
echo "libsd.so exports the $n SD_API symbols of the headers and nothing else (no sd__);"
echo "programs with SD_DIM other than $dim fail to link (shared and static) on sd_abi_dim_N;"
echo "the matching program links, runs and passes SD_VERSION_CHECK"
