#!/usr/bin/env bash
# Reproduces docs/validation.md's figures: builds the databases that are not shipped (3D with
# 12 directions, 6D with 98) into target/validation, then validates every database against
# 4000 real simulations and copies the pictures into docs/img. About 25 minutes on 2 cores.
#   bash docs/validate.sh
set -euo pipefail
cd "$(dirname "$0")/.."
export SOURCE_DATE_EPOCH=1765670400
# LATTICEDB=path runs that binary instead of building this checkout's.
if [ -z "${LATTICEDB:-}" ]; then cargo build --release --quiet; fi
B=${LATTICEDB:-$PWD/target/release/latticedb}
W=target/validation
mkdir -p "$W" docs/img
build() { # subtask dims family count epsilon D name
    # A database of an older format from an earlier run is converted, not rebuilt.
    [ -f "$W/$7.ldb" ] && ! $B info "$W/$7.ldb" > /dev/null 2>&1 && $B upgrade "$W/$7.ldb"
    [ -f "$W/$7.ldb" ] || $B build --quiet --subtask "$1" --dims "$2" --family "$3" --count "$4" \
        --epsilon "$5" --max-radius "$6" --out "$W/$7.ldb"
}
build grasp 3 geodesic 12 0.1 5 grasp-3d-12
build place 3 geodesic 12 0.05 1.5 place-3d-12
build grasp 6 lovisolo 98 0.1 5 grasp-6d-98
build place 6 lovisolo 98 0.05 1.5 place-6d-98
for f in data/*.ldb; do cp "$f" "$W/"; done
# Simulated ground truth is cached per subtask, sigma, seed and count (shared with
# docs/refine.sh and docs/verdicts.sh): databases of one subtask are validated on the same
# perturbations, simulated once.
mkdir -p target/truth
truth() { # name sigma seed count
    local subtask; subtask=$($B info "$W/$1.ldb" --json | python3 -c "import json,sys; print(json.load(sys.stdin)['subtask'])")
    echo "target/truth/$subtask-$2-$3-$4.json"
}
run() { # name sigma [overlay]
    local extra=()
    [ $# -ge 3 ] && extra=(--overlay "$W/$3.ldb")
    $B validate "$W/$1.ldb" --quiet --perturbations 4000 --seed 1 --sigma "$2" \
        --truth "$(truth "$1" "$2" 1 4000)" \
        --out "$W/validation-$1" "${extra[@]}" --json > "$W/validation-$1.json"
    for p in "$W/validation-$1"/*.png; do cp "$p" "docs/img/$1-$(basename "$p")"; done
}
# Sigmas chosen so that both classes are well represented for our scenes (see validation.md).
run grasp-2d-6 0.02 grasp-2d-12
run grasp-2d-12 0.02 grasp-2d-6
run place-2d-6 0.006 place-2d-12
run place-2d-12 0.006 place-2d-6
run grasp-3d-12 0.02
run grasp-3d-42 0.02
run place-3d-12 0.006
run place-3d-42 0.006
run grasp-6d-98 0.015,0.015,0.015,0.3,0.3,0.3
run place-6d-98 0.004,0.004,0.004,0.1,0.1,0.1
# The 2D grasp at a second sigma, to show how much the figure depends on it.
for n in 12 6; do
    other=$([ $n = 12 ] && echo 6 || echo 12)
    $B validate "$W/grasp-2d-$n.ldb" --quiet --perturbations 4000 --seed 1 --sigma 0.03 \
        --truth "$(truth grasp-2d-$n 0.03 1 4000)" --out "$W/validation-grasp-2d-$n-s3" --overlay "$W/grasp-2d-$other.ldb" --json \
        > "$W/validation-grasp-2d-$n-s3.json"
done
cp "$W/validation-grasp-2d-12-s3/regions.png" docs/img/grasp-2d-12-sigma3-regions.png
cp "$W/validation-grasp-2d-12-s3/histogram.png" docs/img/grasp-2d-12-sigma3-histogram.png
# The paper's finer 6D lattice (1004 directions): about 25 minutes of grasp simulation.
build grasp 6 lovisolo 1004 0.1 5 grasp-6d-1004
build place 6 lovisolo 1004 0.05 1.5 place-6d-1004
run grasp-6d-1004 0.015,0.015,0.015,0.3,0.3,0.3
run place-6d-1004 0.004,0.004,0.004,0.1,0.1,0.1
