#!/bin/sh
# tools/deps.sh GROUP... : make sure the Debian packages a build target needs are present.
#
# Each make target that needs an outside library calls this with the groups it needs, so
# `make check-libsd` never waits for VTK. When a package is missing: as root it runs
# apt-get itself; otherwise it prints the exact command and fails.
#
# Groups (docs/building.md lists the packages and what needs them):
#   build    compiler, make, pkg-config
#   image    OpenEXRCore (C) and libpng, for sdray's output, plus the openexr tools for tests
#   oracle   CGAL 5.5 with Eigen, GMP and MPFR, for the exact test oracle
#   vtk      VTK 9.1 and a headless X server, for sdinspect
#   memcheck valgrind
#   fuzz     clang with libFuzzer
#   peer     POV-Ray 3.7, the peer renderer of the benchmarks
#   format   clang-format 14, for make format and the format check
#   docs     groff, to check that the manual pages format
#   vdb      OpenVDB (C++), for sdray's density files
#   mpi      Open MPI (mpicc, mpirun), for sdray-mpi
set -eu

pkgs_for() {
  case "$1" in
    build)    echo "build-essential pkg-config" ;;
    image)    echo "libopenexr-dev openexr libpng-dev zlib1g-dev" ;;
    oracle)   echo "libcgal-dev libeigen3-dev libgmp-dev libmpfr-dev" ;;
    vtk)      echo "libvtk9-dev xvfb xauth libgl1-mesa-dri" ;;
    memcheck) echo "valgrind" ;;
    fuzz)     echo "clang llvm libclang-rt-14-dev" ;;
    peer)     echo "povray povray-includes time" ;;
    format)   echo "clang-format" ;;
    docs)     echo "groff-base" ;;
    vdb)      echo "libopenvdb-dev libboost-dev" ;;
    mpi)      echo "libopenmpi-dev openmpi-bin" ;;
    *) echo "tools/deps.sh: error: unknown group '$1'" >&2; exit 2 ;;
  esac
}

want=""
for g in "$@"; do want="$want $(pkgs_for "$g")"; done

missing=""
for p in $want; do
  st=$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null || true)
  case "$st" in *"ok installed"*) ;; *) missing="$missing $p" ;; esac
done
[ -z "$missing" ] && exit 0

cmd="apt-get install -y --no-install-recommends$missing"
if [ "$(id -u)" -ne 0 ]; then
  echo "tools/deps.sh: error: missing Debian packages:$missing" >&2
  echo "run as root:  apt-get update && DEBIAN_FRONTEND=noninteractive $cmd" >&2
  exit 1
fi
echo "tools/deps.sh: installing:$missing" >&2
# Update the package lists once per machine boot; an install of a stale list can 404.
stamp=/tmp/.sd-apt-updated
if [ ! -f "$stamp" ]; then
  apt-get update -q >&2
  touch "$stamp"
fi
DEBIAN_FRONTEND=noninteractive $cmd >&2
