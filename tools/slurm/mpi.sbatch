#!/bin/sh
# mpi.sbatch: one image (or a range of frames) across the nodes of a Slurm allocation with
# sdray-mpi, one rank per node, every rank using the node's cores (docs/farm.md).
#
#   sbatch --nodes=4 --export=ALL,SCENE=scenes/warehouse.sds,OUT=out.exr tools/slurm/mpi.sbatch \
#          [sdray options...]
#
# srun starts the ranks (Open MPI talks to Slurm through PMIx: --mpi=pmix; set SRUN to
# "mpirun" where srun cannot start MPI programs). Rank 0 writes OUT and the statistics OUT.json.
#SBATCH --job-name=sdray-mpi
#SBATCH --nodes=2
#SBATCH --ntasks-per-node=1
#SBATCH --cpus-per-task=16
#SBATCH --time=01:00:00
#SBATCH --output=sdray-mpi-%j.log
set -eu
SDRAY_MPI=${SDRAY_MPI:-sdray-mpi}
SRUN=${SRUN:-srun --mpi=pmix}
SCENE=${SCENE:?set SCENE to the scene file}
OUT=${OUT:?set OUT to the image name, e.g. out.exr}
THREADS=${SLURM_CPUS_PER_TASK:-0}
echo "mpi.sbatch: ${SLURM_JOB_NUM_NODES:-?} nodes, $THREADS threads per rank"
# shellcheck disable=SC2086
exec $SRUN "$SDRAY_MPI" -t "$THREADS" --stats="$OUT.json" -o "$OUT" "$@" "$SCENE"
