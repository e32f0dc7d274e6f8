#!/usr/bin/env bash
# One shard of a plan or an ask file: the points with id % SHARDS == SLURM_ARRAY_TASK_ID.
# Submitted as a job array by build.sh and refine.sh, not by hand. Environment:
#   LATTICEDB  the latticedb binary          INPUT   the plan or ask file
#   SHARDS     the array's size              OUTDIR  where outcomes-I.jsonl goes
#   SIMULATOR  optional: a command line for your own simulator, with $INPUT, $SHARD and
#              $OUTPUT in it (single-quoted when you set it), e.g.
#              'python3 scripts/simulator.py --ask "$INPUT" --shard "$SHARD" --out "$OUTPUT"'
#SBATCH --job-name=latticedb-simulate
#SBATCH --cpus-per-task=1
set -euo pipefail
SHARD="${SLURM_ARRAY_TASK_ID}/${SHARDS}"
OUTPUT="${OUTDIR}/outcomes-${SLURM_ARRAY_TASK_ID}.jsonl"
export INPUT SHARD OUTPUT
if [ -n "${SIMULATOR:-}" ]; then
    eval "$SIMULATOR"
else
    "$LATTICEDB" simulate --plan "$INPUT" --shard "$SHARD" --out "$OUTPUT"
fi
