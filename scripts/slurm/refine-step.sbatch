#!/usr/bin/env bash
# One ask/tell step of a refinement on Slurm, and the next one: asks the next step's points,
# submits them as a job array of SHARDS tasks, and a dependent job that tells the outcomes
# and submits this script again, until the refinement has converged, the budget is spent or
# STEPS steps are done. Started by refine.sh. Environment: LATTICEDB, DATABASE, SHARDS,
# STEPS (steps left), REFINE_OPTIONS (the same for every ask and tell: --max-simulations,
# --sigma, ...), SIMULATOR (see simulate-shard.sbatch), SBATCH_OPTIONS, HERE (this folder).
#SBATCH --job-name=latticedb-refine
set -euo pipefail
work="${DATABASE}.slurm"
mkdir -p "$work"
if [ "${TELL:-}" = 1 ]; then
    cat "$work"/outcomes-*.jsonl > "$work/outcomes.jsonl"
    # shellcheck disable=SC2086
    "$LATTICEDB" refine "$DATABASE" --tell "$work/outcomes.jsonl" $REFINE_OPTIONS --json
    STEPS=$((STEPS - 1))
fi
rm -f "$work"/outcomes-*.jsonl
if [ "$STEPS" -le 0 ]; then
    echo "done: the steps asked for are done"
    exit 0
fi
# shellcheck disable=SC2086
status=$("$LATTICEDB" refine "$DATABASE" --ask --out "$work/ask.jsonl" $REFINE_OPTIONS --json \
    | python3 -c "import json, sys; print(json.load(sys.stdin)['status'])")
if [ "$status" != asked ]; then
    echo "done: $status"
    exit 0
fi
export INPUT="$work/ask.jsonl" OUTDIR="$work" STEPS TELL=1
# shellcheck disable=SC2086
array=$(sbatch --parsable ${SBATCH_OPTIONS:-} --export=ALL --array=0-$((SHARDS - 1)) \
    --output="$work/simulate-%a.log" "$HERE/simulate-shard.sbatch")
# shellcheck disable=SC2086
sbatch --parsable ${SBATCH_OPTIONS:-} --export=ALL --dependency=afterok:"$array" \
    --output="$work/refine-%j.log" "$HERE/refine-step.sbatch"
