#!/usr/bin/env bash
# Submits a sweep to Slurm: an array of TASKS tasks (deploy/slurm/sweep.sbatch, shard I/TASKS each, on
# CPUS cores) and, after every task has ended however it ended, one job that merges the shards into
# OUT/merged (sweep.md, sweep.json, runs.jsonl, runs.parquet, plots/). Prints the two job ids.
#
#   deploy/slurm/submit.sh PLAN.toml OUT TASKS [CPUS] [-- extra sbatch options]
#
# HIL_GCS names the hil-gcs binary [default: the one on PATH]. PLAN.toml and OUT must be on a file system
# every node sees; both are made absolute here.
set -euo pipefail

usage="usage: submit.sh PLAN.toml OUT TASKS [CPUS] [-- sbatch options]"
plan="$(realpath "${1:?$usage}")"
out="$(realpath -m "${2:?$usage}")"
tasks="${3:?$usage}"
cpus="${4:-2}"
shift $(($# < 4 ? $# : 4))
[[ "${1:-}" == "--" ]] && shift
hil_gcs="$(command -v "${HIL_GCS:-hil-gcs}")" || { echo "submit.sh: no hil-gcs (set HIL_GCS)" >&2; exit 2; }
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"

mkdir -p "$out/logs"
array=$(sbatch --parsable --array="0-$((tasks - 1))" --cpus-per-task="$cpus" \
    --output="$out/logs/shard-%a.log" "$@" "$here/sweep.sbatch" "$plan" "$out" "$hil_gcs")
array="${array%%;*}"
shards=()
for ((i = 0; i < tasks; i++)); do shards+=("$out/shard-$i"); done
merge=$(sbatch --parsable --job-name=hil-sweep-merge --dependency="afterany:$array" --cpus-per-task=1 \
    --output="$out/logs/merge.log" "$@" \
    --wrap="$(printf '%q ' "$hil_gcs" sweep merge "${shards[@]}" --out "$out/merged")")
echo "array $array"
echo "merge ${merge%%;*}"
