#!/bin/sh
# tiles.sbatch: one image rendered by a Slurm job array, one crop per task, assembled by a last
# job that waits for them (docs/farm.md).
#
#   job=$(sbatch --parsable --array=0-15 --export=ALL,SCENE=s.sds,OUT=out.exr,GRID=4 \
#         tools/slurm/tiles.sbatch [sdray options...])
#   sbatch --dependency=afterok:$job --export=ALL,OUT=out.exr,GRID=4,MERGE=1 tools/slurm/tiles.sbatch
#
# Task k renders the crop (k mod GRID, k div GRID) of a GRID x GRID cut of the image to
# OUT.tK.exr (EXR crops keep their place: the data window); with MERGE=1 the job assembles them
# with sdray-merge into OUT, which refuses gaps, overlaps and crops of other renders. The size
# must be known to cut the image: SIZE=WxH (default: the scene's, read with --dump-scene).
#SBATCH --job-name=sdray-tiles
#SBATCH --cpus-per-task=8
#SBATCH --time=01:00:00
#SBATCH --output=sdray-tiles-%A_%a.log
set -eu
SDRAY=${SDRAY:-sdray}
SDRAY_MERGE=${SDRAY_MERGE:-sdray-merge}
OUT=${OUT:?set OUT to the image name, e.g. out.exr}
GRID=${GRID:-4}
if [ "${MERGE:-0}" = 1 ]; then
  set --
  k=0
  while [ $k -lt $((GRID * GRID)) ]; do
    set -- "$@" "$OUT.t$k.exr"
    k=$((k + 1))
  done
  exec "$SDRAY_MERGE" -o "$OUT" "$@"
fi
SCENE=${SCENE:?set SCENE to the scene file}
TASK=${SLURM_ARRAY_TASK_ID:?not a Slurm array task (set SLURM_ARRAY_TASK_ID)}
THREADS=${SLURM_CPUS_PER_TASK:-0}
SIZE=${SIZE:-$("$SDRAY" --dump-scene "$@" "$SCENE" | sed -n 's/^render width \([0-9]*\) height \([0-9]*\) .*/\1x\2/p')}
W=${SIZE%x*}
H=${SIZE#*x}
x=$((TASK % GRID))
y=$((TASK / GRID))
region="$((W * x / GRID)),$((H * y / GRID)),$((W * (x + 1) / GRID)),$((H * (y + 1) / GRID))"
echo "tiles.sbatch: task $TASK: region $region of ${W}x$H on $(hostname), $THREADS threads"
exec "$SDRAY" -q -t "$THREADS" -s "$SIZE" --region "$region" -o "$OUT.t$TASK.exr" "$@" "$SCENE"
