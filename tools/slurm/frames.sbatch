#!/bin/sh
# frames.sbatch: an animation rendered by a Slurm job array, one range of frames per task, each
# task keeping its sd-trees across its range (docs/farm.md).
#
#   sbatch --array=0-5 --export=ALL,SCENE=anim.sds,OUT=frames/anim.exr,FIRST=1,LAST=24,PER=4 \
#          tools/slurm/frames.sbatch [sdray options...]
#
# Task k renders frames FIRST + k*PER .. FIRST + (k+1)*PER - 1 (the last range may be shorter)
# of the sequence FIRST..LAST, so every task gets the same clock for the same frame and the
# images are those of one run over the whole sequence (march and compatible modes exactly).
# Images: OUT with the frame number as POV-Ray names them (frames/anim01.exr ...); statistics
# OUT.A-B.json beside them. Outside Slurm, SLURM_ARRAY_TASK_ID may be set by hand.
#SBATCH --job-name=sdray-frames
#SBATCH --cpus-per-task=8
#SBATCH --time=02:00:00
#SBATCH --output=sdray-frames-%A_%a.log
set -eu
SDRAY=${SDRAY:-sdray}
SCENE=${SCENE:?set SCENE to the scene file}
OUT=${OUT:?set OUT to the image name, e.g. frames/anim.exr}
FIRST=${FIRST:-1}
LAST=${LAST:?set LAST to the final frame of the sequence}
PER=${PER:-4}
TASK=${SLURM_ARRAY_TASK_ID:?not a Slurm array task (set SLURM_ARRAY_TASK_ID)}
THREADS=${SLURM_CPUS_PER_TASK:-0}
a=$((FIRST + TASK * PER))
b=$((a + PER - 1))
[ "$b" -le "$LAST" ] || b=$LAST
if [ "$a" -gt "$LAST" ]; then
  echo "frames.sbatch: task $TASK: no frames left (the sequence is $FIRST-$LAST)"
  exit 0
fi
mkdir -p "$(dirname "$OUT")"
echo "frames.sbatch: task $TASK: frames $a-$b of $FIRST-$LAST on $(hostname), $THREADS threads"
exec "$SDRAY" -q -t "$THREADS" --frames "$a-$b" --initial-frame "$FIRST" --final-frame "$LAST" \
  --stats="$OUT.$a-$b.json" -o "$OUT" "$@" "$SCENE"
