#!/usr/bin/env bash
# One task of a sweep as a Slurm job array: task I of N flies shard I/N of the plan (`hil-gcs sweep` reads
# SLURM_ARRAY_TASK_ID, SLURM_ARRAY_TASK_MIN and SLURM_ARRAY_TASK_COUNT itself) into OUT/shard-I, on the
# task's CPUs. Submit with deploy/slurm/submit.sh, which also queues the merge; by hand:
#
#   sbatch --array=0-3 deploy/slurm/sweep.sbatch PLAN.toml OUT [HIL_GCS]
#   hil-gcs sweep merge OUT/shard-* --out OUT/merged      # once every task has ended
#
# PLAN.toml and OUT must be on a file system every node sees; HIL_GCS is the hil-gcs binary [default: the
# one on PATH, or $HIL_GCS]. A task exits 1 when its shard's criteria fail (Slurm marks it FAILED): the merge
# judges the whole plan.
#SBATCH --job-name=hil-sweep
#SBATCH --array=0-3
#SBATCH --cpus-per-task=2
#SBATCH --output=hil-sweep-%A_%a.log
set -euo pipefail

plan="${1:?usage: sbatch --array=0-(N-1) sweep.sbatch PLAN.toml OUT [HIL_GCS]}"
out="${2:?usage: sbatch --array=0-(N-1) sweep.sbatch PLAN.toml OUT [HIL_GCS]}"
hil_gcs="${3:-${HIL_GCS:-hil-gcs}}"
: "${SLURM_ARRAY_TASK_ID:?not a Slurm array task (submit with sbatch --array)}"

index=$((SLURM_ARRAY_TASK_ID - ${SLURM_ARRAY_TASK_MIN:-0}))
exec "$hil_gcs" sweep "$plan" --out "$out/shard-$index" --jobs "${SLURM_CPUS_PER_TASK:-1}"
