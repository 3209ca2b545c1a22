#!/bin/sh
# test_install.sh: install into a temporary prefix, then build and run the embedding example
# against the *installed* library through pkg-config, statically and dynamically.
set -eu
tmp=${TMPDIR:-/tmp}/sd-install.$$
trap 'rm -rf "$tmp"' EXIT
make -s install PREFIX="$tmp/prefix" >/dev/null
export PKG_CONFIG_PATH="$tmp/prefix/lib/pkgconfig"
for f in lib/libsd.a lib/libsd.so include/sd/sd.h include/sd/sd_tree.h include/sd/sd_version.h \
         include/sd/sd_api.h include/sd/sd_nodes.h lib/pkgconfig/libsd.pc share/man/man3/libsd.3; do
  [ -e "$tmp/prefix/$f" ] || { echo "missing after install: $f"; exit 1; }
done
soname=$(objdump -p "$tmp/prefix/lib/libsd.so" | awk '/SONAME/ {print $2}')
case "$soname" in libsd.so.[0-9]*) ;; *) echo "bad soname '$soname'"; exit 1 ;; esac
ver=$(pkg-config --modversion libsd)
want=$(sed -n 's/^#define SD_VERSION_\(MAJOR\|MINOR\|PATCH\) \([0-9]*\)$/\2/p' \
  libsd/include/sd/sd_version.h | paste -sd.)
[ "$ver" = "$want" ] || { echo "pkg-config says version $ver, sd_version.h $want"; exit 1; }
# the manual page: formats without a warning, and its EXAMPLE builds and runs as printed
page="$tmp/prefix/share/man/man3/libsd.3"
warn=$(groff -man -Tutf8 -ww -z "$page" 2>&1) || { echo "libsd.3 does not format"; exit 1; }
[ -z "$warn" ] || { echo "libsd.3: groff warns: $warn"; exit 1; }
sed -n '/^\.EX$/,/^\.EE$/p' "$page" | sed -e '1d' -e '$d' -e 's/\\e/\\/g' >"$tmp/man-example.c"
[ "$(wc -l <"$tmp/man-example.c")" -gt 20 ] || { echo "libsd.3 has no EXAMPLE program"; exit 1; }
cc -std=c99 -Wall -Wextra -Wpedantic -Werror "$tmp/man-example.c" $(pkg-config --cflags libsd) \
  -L"$tmp/prefix/lib" -Wl,-rpath,"$tmp/prefix/lib" -lsd -lm -o "$tmp/man-example"
"$tmp/man-example" || { echo "the EXAMPLE of libsd.3 failed"; exit 1; }
# dynamic: the shared library, found through rpath
cc -std=c99 -Wall -Wextra -Wpedantic -Werror libsd/examples/embed.c $(pkg-config --cflags libsd) \
  -L"$tmp/prefix/lib" -Wl,-rpath,"$tmp/prefix/lib" -lsd -lm -o "$tmp/embed-dyn"
"$tmp/embed-dyn"
ldd "$tmp/embed-dyn" | grep -q "$tmp/prefix/lib/libsd.so" || { echo "not linked to the installed .so"; exit 1; }
# static, through pkg-config --static
cc -std=c99 libsd/examples/embed.c $(pkg-config --cflags libsd) "$tmp/prefix/lib/libsd.a" \
  $(pkg-config --libs-only-other --static libsd) -lm -lpthread -o "$tmp/embed-static"
"$tmp/embed-static"
# uninstall removes what install put there
make -s uninstall PREFIX="$tmp/prefix" >/dev/null
[ ! -e "$tmp/prefix/lib/libsd.a" ] && [ ! -e "$tmp/prefix/include/sd" ] || { echo "uninstall left files"; exit 1; }
[ ! -e "$page" ] || { echo "uninstall left libsd.3"; exit 1; }
echo "install, pkg-config build (shared and static), run and uninstall: ok (libsd $ver, $soname);"
echo "libsd.3 formats cleanly and its EXAMPLE builds and runs"
