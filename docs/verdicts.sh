#!/usr/bin/env bash
# The verdict comparison of docs/validation.md ("Verdicts"): every verdict of the lattice beside an
# RBF SVM trained on as many random simulations from the validation's density, on the same
# held-out perturbations, for uniform lattices and for lattices refined for the density within the
# 1004 lattice's budget; and the success probability against the simulations themselves.
#   bash docs/verdicts.sh [analytic|rapier|all]    # analytic: minutes; rapier: about 1.5 hours
# (analytic: the standard 6D star and ellipsoid; docs/validation.md reports the region suite of
# docs/suite.py for analytic regions instead)
# Needs python3 with numpy and scikit-learn for the SVM (clients/python/test.sh's venv has them:
# `target/pyvenv/bin/pip install scikit-learn`). Databases of docs/validate.sh in
# target/validation are reused when present (format 1 ones are upgraded on a copy).
set -euo pipefail
cd "$(dirname "$0")/.."
export SOURCE_DATE_EPOCH=1765670400
# LATTICEDB=path runs that binary instead of building this checkout's.
if [ -z "${LATTICEDB:-}" ]; then cargo build --release --quiet; fi
B=${LATTICEDB:-$PWD/target/release/latticedb}
W=target/verdicts
T=target/truth   # simulated ground truth, shared with docs/validate.sh and docs/refine.sh
mkdir -p "$W" "$T"
PY=${PYTHON:-target/pyvenv/bin/python}
WHAT=${1:-all}
mkdir -p "$W/rows" "$W/probabilities"

# db NAME SUBTASK DIMS FAMILY COUNT EPSILON D: the uniform database NAME in $W.
db() {
    local f="$W/$1.ldb"
    [ -f "$f" ] && return
    if [ -f "target/validation/$1.ldb" ]; then
        cp "target/validation/$1.ldb" "$f"
        $B upgrade "$f" > /dev/null
    elif [ -f "data/$1.ldb" ]; then
        cp "data/$1.ldb" "$f"
    else
        $B build --quiet --subtask "$2" --dims "$3" --family "$4" --count "$5" \
            --epsilon "$6" --max-radius "$7" --out "$f"
    fi
}

# refined NAME BASE BUDGET SIGMA: BASE refined for the density to BUDGET simulations in all.
refined() {
    local f="$W/$1.ldb"
    [ -f "$f" ] && return
    # docs/refine.sh's last stage of the same refinement, if it ran.
    local staged="target/refine/${2}d-$(($3 - $($B info "$W/$2.ldb" --json | python3 -c "import json,sys; print(json.load(sys.stdin)['simulations'])"))).ldb"
    if [ -f "$staged" ] && [ "${5:-}" = reuse ]; then
        cp "$staged" "$f"
        return
    fi
    cp "$W/$2.ldb" "$f"
    local initial; initial=$($B info "$f" --json | python3 -c "import json,sys; print(json.load(sys.stdin)['simulations'])")
    $B refine "$f" --quiet --json --max-simulations $(($3 - initial)) --sigma "$4" > "$W/$1-refine.json"
}

# compare NAME SIGMA TEST_N TRAIN_SEED: validate NAME on TEST_N held-out perturbations (seed 1),
# train the SVM on as many random simulations as NAME used (seed TRAIN_SEED, shared by every
# database of the subtask), and append both to rows.jsonl.
compare() {
    local name=$1 sigma=$2 n=$3 train_seed=$4
    local task; task=$($B info "$W/$name.ldb" --json | python3 -c "import json,sys; d=json.load(sys.stdin); print(d['subtask'], d['simulations'])")
    local subtask=${task% *} simulations=${task#* }
    $B validate "$W/$name.ldb" --quiet --json --perturbations "$n" --seed 1 --sigma "$sigma" \
        --truth "$T/$subtask-$sigma-1-$n.json" --out "$W/test-$name" > /dev/null
    # The training set: a prefix of one draw per subtask and density, long enough for the
    # largest budget; simulated once.
    local train=$W/train-$subtask-$sigma
    local want=$simulations
    if [ -f "$train.size" ] && [ "$(cat "$train.size")" -ge "$want" ]; then
        want=$(cat "$train.size")
    fi
    $B validate "$W/$name.ldb" --quiet --json --perturbations "$want" --seed "$train_seed" \
        --sigma "$sigma" --truth "$T/$subtask-$sigma-$train_seed-$want.json" --out "$train" > /dev/null
    echo "$want" > "$train.size"
    $PY docs/baseline.py "$train/report.json" "$W/test-$name/report.json" \
        --train-size "$simulations" --json \
        | python3 -c "import json,sys; d=json.load(sys.stdin); d['name']='$name'; d['sigma']='$sigma'; d['simulations']=$simulations; print(json.dumps(d))" > "$W/rows/$name-$sigma.json"
    echo "$name (sigma $sigma, $simulations simulations) done"
}

# probability NAME SIGMA TRUTH_N SEED [TRUTH_FILE]: the success probability (boundary verdict,
# QMC, 2^20 points) with its bracket, beside the share of successes among TRUTH_N simulations of
# the subtask itself (the held-out perturbations for a Rapier subtask, 10^6 fresh ones, not
# cached, for an analytic one).
probability() {
    local name=$1 sigma=$2 n=$3 seed=$4
    local cache=()
    [ $# -ge 5 ] && cache=(--truth "$5")
    local estimate truth
    estimate=$($B probability "$W/$name.ldb" --json --sigma "$sigma" --samples 1048576)
    truth=$($B validate "$W/$name.ldb" --quiet --json --no-report --perturbations "$n" \
        --seed "$seed" --sigma "$sigma" "${cache[@]}")
    python3 -c "
import json, sys
e, t = json.loads(sys.argv[1]), json.loads(sys.argv[2])
c = t['conservative']['counts']
n = sum(c.values())
p = (c['true_positive'] + c['false_negative']) / n
print(json.dumps({'name': '$name', 'sigma': '$sigma', 'estimate': e['probability'],
    'standard_error': e['standard_error'], 'bracket': e['bracket'], 'truth': p,
    'truth_standard_error': (p * (1 - p) / n) ** 0.5, 'simulations': n}))" "$estimate" "$truth" > "$W/probabilities/$name-$sigma.json"
}

if [ "$WHAT" = analytic ] || [ "$WHAT" = all ]; then
    for task in star ellipsoid; do
        d=$([ $task = star ] && echo 2 || echo 3)
        db $task-6d-98 $task 6 lovisolo 98 0.1 $d
        db $task-6d-1004 $task 6 lovisolo 1004 0.1 $d
    done
    refined star-6d-98-refined star-6d-98 20081 0.6
    refined ellipsoid-6d-98-refined ellipsoid-6d-98 30121 0.6
    for s in 0.4 0.6; do
        for name in star-6d-98 star-6d-1004; do compare $name $s 20000 101; done
    done
    compare star-6d-98-refined 0.6 20000 101
    for name in ellipsoid-6d-98 ellipsoid-6d-1004 ellipsoid-6d-98-refined; do
        compare $name 0.6 20000 101
    done
    for name in star-6d-1004 star-6d-98-refined ellipsoid-6d-1004 ellipsoid-6d-98-refined; do
        for s in 0.4 0.6; do probability $name $s 1000000 7; done
    done
fi
if [ "$WHAT" = rapier ] || [ "$WHAT" = all ]; then
    db grasp-2d-12 grasp 2 circle 12 0.1 5
    db grasp-3d-42 grasp 3 geodesic 42 0.1 5
    db grasp-6d-98 grasp 6 lovisolo 98 0.1 5
    db place-6d-98 place 6 lovisolo 98 0.05 1.5
    db place-6d-1004 place 6 lovisolo 1004 0.05 1.5
    db grasp-6d-1004 grasp 6 lovisolo 1004 0.1 5
    refined place-6d-98-refined place-6d-98 30121 0.004,0.004,0.004,0.1,0.1,0.1
    compare grasp-2d-12 0.02 4000 101
    compare grasp-3d-42 0.02 4000 101
    for name in place-6d-98 place-6d-1004 place-6d-98-refined; do
        compare $name 0.004,0.004,0.004,0.1,0.1,0.1 4000 101
    done
    refined grasp-6d-98-refined grasp-6d-98 50201 0.015,0.015,0.015,0.3,0.3,0.3 reuse
    for name in grasp-6d-98 grasp-6d-1004 grasp-6d-98-refined; do
        compare $name 0.015,0.015,0.015,0.3,0.3,0.3 4000 101
        probability $name 0.015,0.015,0.015,0.3,0.3,0.3 4000 1 \
            "$T/grasp-6d-0.015,0.015,0.015,0.3,0.3,0.3-1-4000.json"
    done
fi
echo "results in $W/rows and $W/probabilities"
