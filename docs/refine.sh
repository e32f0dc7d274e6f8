#!/usr/bin/env bash
# The refinement experiments of docs/validation.md ("Adaptive refinement"): from the paper's
# 98-direction 6D lattice, refine with at most the simulations the dense 1004-direction lattice
# needs, and compare the conservative verdict on the same held-out perturbations.
#   bash docs/refine.sh star     # analytic 6D star: about 5 minutes
#   bash docs/refine.sh grasp    # Rapier 6D grasp: about 25 minutes (needs docs/validate.sh's
#                                # grasp-6d-98 and grasp-6d-1004 in target/validation)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -q
B=target/release/latticedb
W=target/refine
mkdir -p "$W"

# conservative FN among successes and FP among failures of a validation report.
rates() {
    python3 -c "import json,sys; d=json.load(open(sys.argv[1]))['conservative']; \
print(d['false_negative_rate_among_successes'], d['false_positive_rate_among_failures'], d['accuracy'])" "$1"
}

# staged NAME BASE BUDGETS... : copy BASE, refine it in stages, snapshot after each.
staged() {
    local name=$1 base=$2; shift 2
    cp "$base" "$W/$name.ldb"
    for budget in "$@"; do
        $B refine "$W/$name.ldb" --max-simulations "$budget" --quiet --json > "$W/$name-stage-$budget.json"
        cp "$W/$name.ldb" "$W/$name-$budget.ldb"
    done
}

# curve OUT NAME DB_INITIAL_SIMULATIONS VALIDATE_ARGS... : validate every snapshot of NAME,
# append CSV rows (for plot-curves) to OUT.csv and a summary line to OUT.txt.
curve() {
    local out=$1 name=$2 initial=$3; shift 3
    for f in $(ls "$W/$name"-[0-9]*.ldb | sort -t- -k4 -n); do
        local budget=${f##*-}; budget=${budget%.ldb}
        $B validate "$f" --quiet --json "$@" --out "$W/validation-$(basename "$f" .ldb)" > "$W/v.json"
        read -r fn fp acc < <(rates "$W/v.json")
        echo "refined from 98: FN among successes,$((initial + budget)),$fn" >> "$W/$out.csv"
        echo "refined from 98: FP among failures,$((initial + budget)),$fp" >> "$W/$out.csv"
        echo "refined-$budget $fn $fp $acc" >> "$W/$out.txt"
    done
}

case "${1:-star}" in
star)
    for c in 98 1004; do
        $B build --subtask star --dims 6 --count $c --epsilon 0.1 --max-radius 2 \
            --out "$W/star-6d-$c.ldb" --quiet
    done
    V=(--perturbations 20000 --sigma 0.4 --seed 1)
    : > "$W/star.csv"; : > "$W/star.txt"
    for c in 98 1004; do
        $B validate "$W/star-6d-$c.ldb" --quiet --json "${V[@]}" --out "$W/validation-star-6d-$c" > "$W/v.json"
        read -r fn fp acc < <(rates "$W/v.json")
        echo "uniform lattice: FN among successes,$((1 + c * 20)),$fn" >> "$W/star.csv"
        echo "uniform lattice: FP among failures,$((1 + c * 20)),$fp" >> "$W/star.csv"
        echo "uniform-$c $fn $fp $acc" >> "$W/star.txt"
    done
    # Budget: 1004 x 20 + 1 = 20 081 simulations in all; the 98-lattice build spent 1 961.
    staged star-6d-98r "$W/star-6d-98.ldb" 1000 2500 5000 10000 18120
    curve star star-6d-98r 1961 "${V[@]}"
    $B plot-curves "$W/star.csv" --out docs/img/refine-star-6d \
        --title "6D star: conservative verdict against simulations spent" \
        --x-label "simulations" --y-label "rate"
    cat "$W/star.txt"
    ;;
grasp)
    V=(--sigma 0.015,0.015,0.015,0.3,0.3,0.3 --perturbations 4000 --seed 1 --truth "$W/truth-grasp-6d.json")
    : > "$W/grasp.csv"; : > "$W/grasp.txt"
    for c in 98 1004; do
        $B validate "target/validation/grasp-6d-$c.ldb" --quiet --json "${V[@]}" \
            --out "$W/validation-grasp-6d-$c" > "$W/v.json"
        read -r fn fp acc < <(rates "$W/v.json")
        echo "uniform lattice: FN among successes,$((1 + c * 50)),$fn" >> "$W/grasp.csv"
        echo "uniform lattice: FP among failures,$((1 + c * 50)),$fp" >> "$W/grasp.csv"
        echo "uniform-$c $fn $fp $acc" >> "$W/grasp.txt"
    done
    # Budget: 1004 x 50 + 1 = 50 201 episodes in all; the 98-lattice build spent 4 901.
    staged grasp-6d-98r target/validation/grasp-6d-98.ldb 2500 6000 12000 24000 45300
    curve grasp grasp-6d-98r 4901 "${V[@]}"
    $B plot-curves "$W/grasp.csv" --out docs/img/refine-grasp-6d \
        --title "6D Rapier grasp: conservative verdict against simulations spent" \
        --x-label "simulations" --y-label "rate"
    cat "$W/grasp.txt"
    ;;
esac
