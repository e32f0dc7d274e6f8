#!/usr/bin/env bash
# The refinement experiments of docs/validation.md ("Adaptive refinement"): from the paper's
# 98-direction 6D lattice, refine with at most the simulations the dense 1004-direction lattice
# needs, and compare the conservative verdict on the same held-out perturbations.
#   bash docs/refine.sh star [SERIES]   # analytic 6D star: about 5 minutes
#   bash docs/refine.sh grasp [SERIES]  # Rapier 6D grasp: about 30 minutes per refined series
#                                       # (needs docs/validate.sh's grasp-6d-98 and
#                                       # grasp-6d-1004 in target/validation)
# SERIES: plain (split by width and corner disagreement), density (`refine --sigma` with the
# validation's own error density: split where misclassified probability mass is largest) or
# both (the default); redraw validates the snapshots already there without refining, none only
# the uniform lattices. Each series keeps its own CSV, so one can be rerun alone; the pictures
# show every series found.
set -euo pipefail
cd "$(dirname "$0")/.."
# LATTICEDB=path runs that binary instead of building this checkout's.
if [ -z "${LATTICEDB:-}" ]; then cargo build --release --quiet; fi
B=${LATTICEDB:-$PWD/target/release/latticedb}
W=target/refine
mkdir -p "$W"

# conservative FN among successes and FP among failures of a validation report.
rates() {
    python3 -c "import json,sys; d=json.load(open(sys.argv[1]))['conservative']; \
print(d['false_negative_rate_among_successes'], d['false_positive_rate_among_failures'], d['accuracy'])" "$1"
}

# staged NAME BASE "REFINE_ARGS" BUDGETS... : copy BASE, refine it in stages, snapshot after each.
staged() {
    local name=$1 base=$2 args=$3; shift 3
    cp "$base" "$W/$name.ldb"
    for budget in "$@"; do
        # shellcheck disable=SC2086 # the refine arguments are split on purpose
        $B refine "$W/$name.ldb" --max-simulations "$budget" --quiet --json $args > "$W/$name-stage-$budget.json"
        cp "$W/$name.ldb" "$W/$name-$budget.ldb"
    done
}

# point CSV LABEL SIMULATIONS FILE: validate FILE with the task's VALIDATE arguments, append
# its rates to CSV (rows for plot-curves) and print a summary line.
point() {
    local csv=$1 label=$2 simulations=$3 f=$4
    $B validate "$f" --quiet --json "${VALIDATE[@]}" --out "$W/validation-$(basename "$f" .ldb)" > "$W/v.json"
    read -r fn fp acc < <(rates "$W/v.json")
    echo "$label: FN among successes,$simulations,$fn" >> "$csv"
    echo "$label: FP among failures,$simulations,$fp" >> "$csv"
    echo "$label: correct,$simulations,$acc" >> "$csv"
    echo "$label, $simulations simulations: FN $fn FP $fp accuracy $acc"
}

# curve CSV LABEL NAME DB_INITIAL_SIMULATIONS: every snapshot of NAME, into CSV.
curve() {
    local csv=$1 label=$2 name=$3 initial=$4
    : > "$csv"
    for f in $(ls "$W/$name"-[0-9]*.ldb | sort -t- -k4 -n); do
        local budget=${f##*-}; budget=${budget%.ldb}
        point "$csv" "$label" $((initial + budget)) "$f"
    done
}

# uniform CSV SIMULATIONS_PER_DIRECTION FILES...: uniform lattices, into CSV.
uniform() {
    local csv=$1 per=$2; shift 2
    : > "$csv"
    for f in "$@"; do
        local c; c=$($B info "$f" | awk '$1 == "directions" {print $2}')
        point "$csv" "uniform lattice" $((1 + c * per)) "$f"
    done
}

# picture TASK TITLE: one chart of the false negatives and one of the false positives (their
# scales differ tenfold), each with the issue's target as a line: half the uniform 1004
# lattice's false negatives, 2 % false positives.
picture() {
    local task=$1 title=$2
    cat "$W/$task"-uniform.csv $(ls "$W/$task"-plain.csv "$W/$task"-density.csv 2>/dev/null) > "$W/$task.csv"
    local last fn
    last=$(grep "uniform lattice: FN" "$W/$task-uniform.csv" | tail -1)
    fn=$(echo "$last" | cut -d, -f3)
    local x=${last#*,}; x=${x%%,*}
    grep "FN among" "$W/$task.csv" > "$W/$task-fn.csv"
    echo "target: half the uniform 1004 lattice's,0,$(python3 -c "print($fn / 2)")" >> "$W/$task-fn.csv"
    echo "target: half the uniform 1004 lattice's,$x,$(python3 -c "print($fn / 2)")" >> "$W/$task-fn.csv"
    grep "FP among" "$W/$task.csv" > "$W/$task-fp.csv"
    echo "target: 2 % of the failures,0,0.02" >> "$W/$task-fp.csv"
    echo "target: 2 % of the failures,$x,0.02" >> "$W/$task-fp.csv"
    $B plot-curves "$W/$task-fn.csv" --out "docs/img/refine-$task-6d-fn" --title "$title: false negatives" \
        --x-label "simulations" --y-label "FN among true successes"
    $B plot-curves "$W/$task-fp.csv" --out "docs/img/refine-$task-6d-fp" --title "$title: false positives" \
        --x-label "simulations" --y-label "FP among true failures"
    grep ": correct" "$W/$task.csv" > "$W/$task-correct.csv"
    $B plot-curves "$W/$task-correct.csv" --out "docs/img/refine-$task-6d-correct" \
        --title "$title: verdicts correct" --x-label "simulations" --y-label "share correct"
}

task=${1:-star}
series=${2:-both}
case "$task" in
star)
    for c in 98 1004; do
        [ -f "$W/star-6d-$c.ldb" ] || $B build --subtask star --dims 6 --count $c --epsilon 0.1 \
            --max-radius 2 --out "$W/star-6d-$c.ldb" --quiet
    done
    SIGMA=0.4
    mkdir -p target/truth
    VALIDATE=(--perturbations 20000 --sigma "$SIGMA" --seed 1 --truth "target/truth/star-6d-$SIGMA-1-20000.json")
    uniform "$W/star-uniform.csv" 20 "$W/star-6d-98.ldb" "$W/star-6d-1004.ldb"
    # Budget: 1004 x 20 + 1 = 20 081 simulations in all; the 98-lattice build spent 1 961.
    STAGES=(1000 2500 5000 10000 18120)
    INITIAL=1961
    BASE="$W/star-6d-98.ldb"
    TITLE="6D star"
    ;;
grasp)
    SIGMA=0.015,0.015,0.015,0.3,0.3,0.3
    mkdir -p target/truth
    VALIDATE=(--sigma "$SIGMA" --perturbations 4000 --seed 1 --truth "target/truth/grasp-6d-$SIGMA-1-4000.json")
    uniform "$W/grasp-uniform.csv" 50 target/validation/grasp-6d-98.ldb target/validation/grasp-6d-1004.ldb
    # Budget: 1004 x 50 + 1 = 50 201 episodes in all; the 98-lattice build spent 4 901.
    STAGES=(2500 6000 12000 24000 45300)
    INITIAL=4901
    BASE=target/validation/grasp-6d-98.ldb
    TITLE="6D Rapier grasp"
    ;;
*)
    echo "usage: bash docs/refine.sh star|grasp [plain|density|both|redraw|none]" >&2
    exit 2
    ;;
esac
if [ "$series" = plain ] || [ "$series" = both ]; then
    staged "$task-6d-98r" "$BASE" "" "${STAGES[@]}"
fi
if [ "$series" = density ] || [ "$series" = both ]; then
    staged "$task-6d-98d" "$BASE" "--sigma $SIGMA" "${STAGES[@]}"
fi
if [ "$series" != none ] && ls "$W/$task-6d-98r"-[0-9]*.ldb > /dev/null 2>&1; then
    curve "$W/$task-plain.csv" "plain refinement from 98" "$task-6d-98r" "$INITIAL"
fi
if [ "$series" != none ] && ls "$W/$task-6d-98d"-[0-9]*.ldb > /dev/null 2>&1; then
    curve "$W/$task-density.csv" "refined from 98 for the density" "$task-6d-98d" "$INITIAL"
fi
picture "$task" "$TITLE"
