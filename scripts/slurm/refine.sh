#!/usr/bin/env bash
# Refinement on a Slurm cluster: ask/tell steps as a chain of dependent job arrays (each step's
# points simulated by SHARDS tasks, then told back as one new generation of the file).
# docs/cluster.md explains it.
#   scripts/slurm/refine.sh DATABASE SHARDS STEPS REFINE_OPTIONS...
# e.g.
#   scripts/slurm/refine.sh grasp-6d-98.ldb 32 1000 --max-simulations 45300 \
#       --sigma 0.015,0.015,0.015,0.3,0.3,0.3
# Environment: LATTICEDB, SIMULATOR (see simulate-shard.sbatch), SBATCH_OPTIONS. The chain
# ends by itself (converged, budget spent, or STEPS steps done); `squeue -n latticedb-refine`
# shows where it is, and the file's generation grows with every step.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
[ $# -ge 3 ] || { sed -n '2,12p' "$0" >&2; exit 2; }
DATABASE=$(realpath "$1"); SHARDS=$2; STEPS=$3; shift 3
LATTICEDB=${LATTICEDB:-$(command -v latticedb)}
export LATTICEDB DATABASE SHARDS STEPS HERE="$here" REFINE_OPTIONS="$*" SIMULATOR="${SIMULATOR:-}" TELL=0
mkdir -p "${DATABASE}.slurm"
# shellcheck disable=SC2086
sbatch --parsable ${SBATCH_OPTIONS:-} --export=ALL --output="${DATABASE}.slurm/refine-%j.log" \
    "$here/refine-step.sbatch"
