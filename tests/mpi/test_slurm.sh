#!/bin/sh
# test_slurm.sh: the Slurm job scripts of tools/slurm run as Slurm would run them (plain shell
# scripts, given the SLURM_* variables of their array tasks; srun replaced by mpirun), and give
# the images of one sdray run: frames.sbatch (an array of frame ranges), tiles.sbatch (an array
# of crops, then the merge), mpi.sbatch (sdray-mpi).
#
# Run from the repository root as
#   SDRAY=... SDRAY_MERGE=... SDRAY_MPI=... CROPDIFF=... TMPDIR=build/tmp sh tests/mpi/test_slurm.sh
set -u
: "${SDRAY:?}" "${SDRAY_MERGE:?}" "${SDRAY_MPI:?}" "${CROPDIFF:?}"
: "${TMPDIR:=/tmp}"
mkdir -p "$TMPDIR"
T=$(mktemp -d "$TMPDIR/test_slurm.XXXXXX") || exit 1
trap 'rm -rf "$T"' EXIT
. tests/sdray/lib.sh
ANIM=tests/sdray/farm/anim.sds
export SDRAY SDRAY_MERGE SDRAY_MPI OMPI_MCA_btl_vader_single_copy_mechanism=none
export SLURM_CPUS_PER_TASK=1

same() {
  if out=$("$CROPDIFF" "$1" "$2" 2>&1); then ok; else fail "$3: $out"; fi
}

# frames 1-7 in ranges of 3: tasks 0, 1, 2 (frames 1-3, 4-6, 7), task 3 has nothing to do
"$SDRAY" -q -t 1 -m march --frames 1-7 -o "$T/ref.exr" "$ANIM" || fail "sdray --frames 1-7"
for k in 0 1 2 3; do
  SLURM_ARRAY_TASK_ID=$k SCENE=$ANIM OUT=$T/frames/a.exr FIRST=1 LAST=7 PER=3 \
    sh tools/slurm/frames.sbatch -m march >"$T/log" 2>&1 || fail "frames.sbatch task $k: $(cat "$T/log")"
done
grep -q "task 3: no frames left" "$T/log" && ok || fail "frames.sbatch task 3: $(cat "$T/log")"
for f in 1 2 3 4 5 6 7; do same "$T/ref$f.exr" "$T/frames/a$f.exr" "frames.sbatch frame $f"; done
[ -s "$T/frames/a.exr.4-6.json" ] && ok || fail "frames.sbatch: no statistics"

# a 3 x 3 grid of crops, then the merge
"$SDRAY" -q -t 1 -m march -s 30x20 -o "$T/whole.exr" "$ANIM" || fail "sdray whole"
for k in 0 1 2 3 4 5 6 7 8; do
  SLURM_ARRAY_TASK_ID=$k SCENE=$ANIM OUT=$T/t.exr GRID=3 sh tools/slurm/tiles.sbatch -m march -s 30x20 \
    >"$T/log" 2>&1 || fail "tiles.sbatch task $k: $(cat "$T/log")"
done
OUT=$T/t.exr GRID=3 MERGE=1 sh tools/slurm/tiles.sbatch >"$T/log" 2>&1 ||
  fail "tiles.sbatch merge: $(cat "$T/log")"
same "$T/whole.exr" "$T/t.exr" "tiles.sbatch: the merged image"

# sdray-mpi through the script, mpirun standing in for srun
SRUN="mpirun --allow-run-as-root --oversubscribe -np 2" SCENE=$ANIM OUT=$T/m.exr \
  sh tools/slurm/mpi.sbatch -q -m march -s 30x20 >"$T/log" 2>&1 || fail "mpi.sbatch: $(cat "$T/log")"
same "$T/whole.exr" "$T/m.exr" "mpi.sbatch: the image"
grep -q '"ranks": 2' "$T/m.exr.json" && ok || fail "mpi.sbatch: statistics"

echo "test_slurm: $checks checks passed, $fails failed"
[ "$fails" -eq 0 ]
