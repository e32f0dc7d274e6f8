#!/usr/bin/env bash
# A database built on a Slurm cluster: plan here, simulate the plan as a job array of SHARDS
# tasks, import when every task has succeeded (a dependent job). docs/cluster.md explains it.
#   scripts/slurm/build.sh DATABASE SHARDS PLAN_OPTIONS...
# e.g.
#   scripts/slurm/build.sh grasp-6d-1004.ldb 64 --subtask grasp --dims 6 --family lovisolo \
#       --count 1004 --epsilon 0.1 --max-radius 5
# Environment: LATTICEDB (default: latticedb on PATH), SIMULATOR (see simulate-shard.sbatch),
# OUTPUTS (import's --outputs), SBATCH_OPTIONS (e.g. "--partition=sim --time=2:00:00"), WAIT=1
# to return only when the database is written. Prints the import job's id.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
[ $# -ge 3 ] || { sed -n '2,12p' "$0" >&2; exit 2; }
DATABASE=$(realpath -m "$1"); SHARDS=$2; shift 2
LATTICEDB=${LATTICEDB:-$(command -v latticedb)}
work="${DATABASE}.slurm"
mkdir -p "$work"
rm -f "$work"/outcomes-*.jsonl
PLAN="$work/plan.jsonl"
"$LATTICEDB" plan "$@" --out "$PLAN"
export LATTICEDB PLAN DATABASE SHARDS OUTDIR="$work" INPUT="$PLAN" SIMULATOR="${SIMULATOR:-}" OUTPUTS="${OUTPUTS:-}"
# shellcheck disable=SC2086
array=$(sbatch --parsable ${SBATCH_OPTIONS:-} --export=ALL --array=0-$((SHARDS - 1)) \
    --output="$work/simulate-%a.log" "$here/simulate-shard.sbatch")
# shellcheck disable=SC2086
last=$(sbatch --parsable ${SBATCH_OPTIONS:-} --export=ALL --dependency=afterok:"$array" \
    ${WAIT:+--wait} --output="$work/import.log" "$here/import.sbatch")
echo "$last"
