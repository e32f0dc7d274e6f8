#!/usr/bin/env bash
# The last job of a sharded build: concatenates the shards' outcomes and imports them.
# Environment: LATTICEDB, PLAN, OUTDIR (outcomes-*.jsonl), DATABASE (the file to write),
# OUTPUTS (optional: --outputs of import, e.g. dx:m,dy:m).
#SBATCH --job-name=latticedb-import
set -euo pipefail
cat "$OUTDIR"/outcomes-*.jsonl > "$OUTDIR/outcomes.jsonl"
"$LATTICEDB" import --plan "$PLAN" --outcomes "$OUTDIR/outcomes.jsonl" \
    ${OUTPUTS:+--outputs "$OUTPUTS"} --out "$DATABASE"
