#!/bin/bash
# One starplate batch job spread over a Slurm job array: task I of N renders frames I, I+N, ...
# No coordinator: every frame's parameters come from (job seed, frame index) alone, so any task
# can run anywhere, and a task that dies is simply resubmitted with --resume.
#
#   sbatch --array=0-15 docs/slurm-batch.sbatch job.toml /shared/out
#   # when all tasks are done:
#   starplate batch merge /shared/out --frames 10000
#
#SBATCH --job-name=starplate-batch
#SBATCH --cpus-per-task=4
#SBATCH --mem=4G
#SBATCH --time=04:00:00
#SBATCH --output=starplate-%A_%a.log
set -euo pipefail
JOB=${1:?job file}
OUT=${2:?output folder (shared by all tasks)}
N=${SLURM_ARRAY_TASK_COUNT:?run as a job array}
I=${SLURM_ARRAY_TASK_ID:?run as a job array}
# With --array=1-N, use I=$((SLURM_ARRAY_TASK_ID - 1)): shards are 0-based.
exec starplate batch "$JOB" --out "$OUT" --shard "$I/$N" --resume
