#!/bin/sh
# test_install.sh: install into a temporary prefix, then build and run the embedding example
# against the *installed* library through pkg-config, statically and dynamically.
set -eu
tmp=${TMPDIR:-/tmp}/sd-install.$$
trap 'rm -rf "$tmp"' EXIT
make -s install PREFIX="$tmp/prefix" >/dev/null
export PKG_CONFIG_PATH="$tmp/prefix/lib/pkgconfig"
for f in lib/libsd.a lib/libsd.so include/sd/sd.h include/sd/sd_tree.h lib/pkgconfig/libsd.pc; do
  [ -e "$tmp/prefix/$f" ] || { echo "missing after install: $f"; exit 1; }
done
soname=$(objdump -p "$tmp/prefix/lib/libsd.so" | awk '/SONAME/ {print $2}')
case "$soname" in libsd.so.[0-9]*) ;; *) echo "bad soname '$soname'"; exit 1 ;; esac
ver=$(pkg-config --modversion libsd)
want=$(sed -n 's/^SD_VERSION_[A-Z]* := //p' version.mk | paste -sd.)
[ "$ver" = "$want" ] || { echo "pkg-config says version $ver, version.mk $want"; exit 1; }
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
echo "install, pkg-config build (shared and static), run and uninstall: ok (libsd $ver, $soname)"
