//! Cells and location: closed, non-degenerate triangulations; the walk agrees with brute force
//! on random and on special directions (lattice vectors, antipodes, shared edges and faces).

mod common;

use std::collections::HashMap;
use std::f64::consts::PI;
use std::sync::OnceLock;

use common::random_direction;
use latticedb::cells::{corner_matrix, Cells, CellsError, CellsRef, Location};
use latticedb::lattice::{self, DirectionSet};
use proptest::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

fn cells_6d_1004() -> &'static Cells {
    static CELLS: OnceLock<Cells> = OnceLock::new();
    CELLS.get_or_init(|| Cells::build(&lattice::lovisolo(6, 0.5).unwrap()).unwrap())
}

fn cells_6d_98() -> &'static Cells {
    static CELLS: OnceLock<Cells> = OnceLock::new();
    CELLS.get_or_init(|| Cells::build(&lattice::lovisolo(6, 0.8).unwrap()).unwrap())
}

fn small_sets() -> Vec<DirectionSet> {
    vec![
        lattice::circle(6).unwrap(),
        lattice::circle(12).unwrap(),
        lattice::lovisolo(2, 0.5).unwrap(),
        lattice::icosahedron(),
        lattice::geodesic(1).unwrap(),
        lattice::geodesic(2).unwrap(),
        lattice::lovisolo(3, 0.5).unwrap(),
        lattice::lovisolo(4, 0.6).unwrap(),
        lattice::lovisolo(5, 0.8).unwrap(),
        lattice::lovisolo(7, 1.0).unwrap(),
        lattice::lovisolo(8, 1.1).unwrap(),
    ]
}

/// Weights are non-negative, sum to one, and reconstruct the query direction.
fn check_location(cells: &CellsRef<'_>, u: &[f64], loc: &Location) {
    let k = cells.dims;
    let stored: Vec<u32> = cells
        .cell_corners(loc.cell as usize)
        .iter()
        .map(|&c| c as u32)
        .collect();
    assert_eq!(loc.corners(), &stored[..]);
    let sum: f64 = loc.weights().iter().sum();
    assert!((sum - 1.0).abs() < 1e-12, "weights sum to {sum}");
    for &w in loc.weights() {
        assert!(w >= -1e-9, "negative weight {w} for {u:?}");
    }
    let mut rebuilt = vec![0.0; k];
    let raw: Vec<f64> = (0..loc.corners().len())
        .map(|j| loc.raw_weight(j))
        .collect();
    for (&c, &w) in loc.corners().iter().zip(&raw) {
        for (r, d) in rebuilt.iter_mut().zip(cells.direction(c as usize)) {
            *r += w * d;
        }
    }
    let err: f64 = rebuilt
        .iter()
        .zip(u)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(err < 1e-9, "weights rebuild {rebuilt:?} instead of {u:?}");
    // Barycentric weights rebuild the point of the cell's facet on the ray through u.
    let mut on_facet = vec![0.0; k];
    for (&c, &w) in loc.corners().iter().zip(loc.weights()) {
        for (r, d) in on_facet.iter_mut().zip(cells.direction(c as usize)) {
            *r += w * d;
        }
    }
    let mut back = on_facet.clone();
    lattice::normalise(&mut back);
    let err: f64 = back
        .iter()
        .zip(u)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(
        err < 1e-9,
        "barycentric weights point elsewhere: {back:?} vs {u:?}"
    );
}

/// The corner -> weight map a location interpolates with.
fn weight_map(loc: &Location) -> HashMap<u32, f64> {
    let mut map = HashMap::new();
    for (&c, &w) in loc.corners().iter().zip(loc.weights()) {
        *map.entry(c).or_insert(0.0) += w;
    }
    map
}

/// An independent brute-force reference: the ray from the origin through `u` leaves the hull
/// through the facet `y_f . x = 1` with the largest `y_f . u` (the smallest exit parameter
/// `1 / y_f . u`). One dot product per cell over a contiguous array of facet normals; no
/// adjacency, no guide, no walk.
struct Reference {
    dims: usize,
    normals: Vec<f64>,
}

impl Reference {
    fn new(cells: &CellsRef<'_>) -> Self {
        let k = cells.dims;
        let mut normals = vec![0.0; cells.len() * k];
        for cell in 0..cells.len() {
            let y = cells.facet_normal(cell).expect("a regular cell");
            normals[cell * k..(cell + 1) * k].copy_from_slice(&y[..k]);
        }
        Reference { dims: k, normals }
    }

    fn exit_cell(&self, u: &[f64]) -> usize {
        let mut best = (f64::NEG_INFINITY, 0);
        for (cell, y) in self.normals.chunks_exact(self.dims).enumerate() {
            let s: f64 = y.iter().zip(u).map(|(a, b)| a * b).sum();
            if s > best.0 {
                best = (s, cell);
            }
        }
        best.1
    }
}

/// The walk (with the guide) and the brute-force reference give the same interpolation of `u`.
/// Returns whether they chose the same cell.
fn assert_agree(cells: &CellsRef<'_>, reference: &Reference, u: &[f64]) -> bool {
    let walked = cells.locate(u).unwrap();
    check_location(cells, u, &walked);
    let exit = reference.exit_cell(u);
    if walked.cell as usize == exit {
        return true;
    }
    // Only possible on a face shared by both cells: the reference cell must contain u too,
    // with the same weights on the shared corners and zero on the others.
    let k = cells.dims;
    let w = cells.cell_weights(exit, u).expect("a regular cell")[..k].to_vec();
    let sum: f64 = w.iter().sum();
    let mut b = HashMap::new();
    for (c, wi) in cells.cell_corners(exit).iter().map(|&c| c as u32).zip(&w) {
        assert!(
            wi / sum >= -1e-9,
            "the reference cell {exit} does not contain {u:?}: {w:?}"
        );
        b.insert(c, wi / sum);
    }
    let a = weight_map(&walked);
    for key in a.keys().chain(b.keys()) {
        let (wa, wb) = (
            a.get(key).copied().unwrap_or(0.0),
            b.get(key).copied().unwrap_or(0.0),
        );
        assert!(
            (wa - wb).abs() < 1e-9,
            "walk and brute force disagree on corner {key}: {wa} vs {wb}"
        );
    }
    false
}

fn assert_closed_and_non_degenerate(cells: &Cells) {
    let view = cells.as_ref();
    let k = view.dims;
    assert!(!view.is_empty());
    for cell in 0..view.len() {
        let corners = view.cell_corners(cell);
        let mut sorted = corners.to_vec();
        sorted.sort_unstable();
        sorted.dedup();
        assert_eq!(sorted.len(), k, "cell {cell} repeats a corner");
        // Neighbour across the face opposite corner j shares exactly the other K-1 corners.
        for j in 0..k {
            let other = view.cell_neighbours(cell)[j] as usize;
            assert_ne!(other, cell);
            let shared = view
                .cell_corners(other)
                .iter()
                .filter(|c| corners.contains(c))
                .count();
            assert_eq!(shared, k - 1, "cells {cell} and {other} are not adjacent");
            assert!(view.cell_neighbours(other).contains(&(cell as u32)));
        }
        // Non-zero volume: the corner matrix is well conditioned.
        let sv = corner_matrix(k, view.directions, &corners)
            .svd(false, false)
            .singular_values;
        let condition = sv.max() / sv.min();
        assert!(
            sv.min() > 1e-8 && condition < 1e7,
            "cell {cell} is degenerate: condition {condition}"
        );
    }
    for i in 0..view.direction_count() {
        let start = view.start[i] as usize;
        assert!(
            view.cell_corners(start).contains(&(i as u16)),
            "start cell of {i} lacks it"
        );
        let d = view.direction(i);
        assert!((lattice::dot(d, d).sqrt() - 1.0).abs() < 1e-12);
    }
}

#[test]
fn triangulations_are_closed_and_have_no_zero_volume_cells() {
    for set in small_sets() {
        let cells = Cells::build(&set).unwrap();
        assert_closed_and_non_degenerate(&cells);
    }
    assert_closed_and_non_degenerate(cells_6d_98());
    assert_closed_and_non_degenerate(cells_6d_1004());
}

#[test]
fn degenerate_lovisolo_sets_are_jittered_and_regular_ones_are_not() {
    assert_eq!(
        Cells::build(&lattice::circle(12).unwrap())
            .unwrap()
            .jitter(),
        0.0
    );
    assert_eq!(Cells::build(&lattice::icosahedron()).unwrap().jitter(), 0.0);
    let jittered = cells_6d_98();
    assert!(jittered.jitter() > 0.0);
    // The jittered directions stay within sqrt(K) * jitter of the exact lattice.
    let exact = lattice::lovisolo(6, 0.8).unwrap();
    for (i, d) in exact.iter().enumerate() {
        let angle = lattice::angle_between(d, jittered.as_ref().direction(i));
        assert!(
            angle <= 6f64.sqrt() * jittered.jitter() * 1.01,
            "direction {i} moved {angle}"
        );
    }
}

#[test]
fn covering_radius_matches_known_values_and_bounds_samples() {
    let cases: Vec<(DirectionSet, f64, f64)> = vec![
        (lattice::circle(6).unwrap(), PI / 6.0, 1e-12),
        (lattice::circle(12).unwrap(), PI / 12.0, 1e-12),
        (lattice::icosahedron(), 0.652_358_139_784_368_2, 1e-9),
        (lattice::geodesic(1).unwrap(), 0.365, 1e-3),
    ];
    for (set, expected, tol) in cases {
        let cells = Cells::build(&set).unwrap();
        let covering = cells.covering_radius_rad();
        assert!(
            (covering - expected).abs() < tol,
            "{:?}: {covering} vs {expected}",
            set.family()
        );
    }
    assert!((cells_6d_98().covering_radius_rad() - 1.073).abs() < 2e-3);
    assert!((cells_6d_1004().covering_radius_rad() - 0.616).abs() < 2e-3);

    // No sampled direction is farther from the set than the covering radius, and dense
    // sampling on S^2 comes close to it.
    let set = lattice::geodesic(1).unwrap();
    let cells = Cells::build(&set).unwrap();
    let covering = cells.covering_radius_rad();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    let mut worst: f64 = 0.0;
    for _ in 0..200_000 {
        let u = random_direction(&mut rng, 3);
        let nearest = set.nearest(&u);
        worst = worst.max(lattice::angle_between(&u, set.direction(nearest)));
    }
    assert!(
        worst <= covering + 1e-12,
        "sampled {worst} beyond covering radius {covering}"
    );
    assert!(
        worst > covering - 0.01,
        "sampled only {worst} of {covering}"
    );
}

#[test]
fn walk_equals_brute_force_on_100k_random_6d_directions() {
    let cells = cells_6d_1004().as_ref();
    let reference = Reference::new(&cells);
    let disagreements: usize = (0..100_000u64)
        .into_par_iter()
        .map(|i| {
            let mut rng = ChaCha8Rng::seed_from_u64(1_000 + i);
            let u = random_direction(&mut rng, 6);
            usize::from(!assert_agree(&cells, &reference, &u))
        })
        .sum();
    // Random directions never fall on a shared face: the cells themselves must be identical.
    assert_eq!(disagreements, 0);
}

#[test]
fn group_search_answers_exactly_as_single_searches() {
    // Random, special (lattice vectors, shared edges and faces) and invalid rows, in groups of
    // every size from 1 to GROUP: the interleaved walks must give the very same locations.
    use latticedb::cells::GROUP;
    use latticedb::lattice::MAX_DIMS;
    let mut all: Vec<Cells> = vec![
        Cells::build(&lattice::geodesic(2).unwrap()).unwrap(),
        cells_6d_98().clone(),
        cells_6d_1004().clone(),
    ];
    all.push(Cells::build(&lattice::circle(12).unwrap()).unwrap());
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for cells in &all {
        let view = cells.as_ref();
        let k = view.dims;
        let mut rows: Vec<[f64; MAX_DIMS]> = Vec::new();
        let mut push = |u: &[f64]| {
            let mut row = [0.0; MAX_DIMS];
            row[..k].copy_from_slice(u);
            rows.push(row);
        };
        for _ in 0..4000 {
            push(&random_direction(&mut rng, k));
        }
        for u in special_directions(&view, 200) {
            push(&u);
        }
        let mut bad = vec![0.0; k];
        push(&bad);
        bad[0] = f64::NAN;
        push(&bad);
        bad[0] = f64::INFINITY;
        push(&bad);
        let mut out: Vec<Result<Location, CellsError>> =
            (0..GROUP).map(|_| Err(CellsError::Zero)).collect();
        let (mut at, mut size) = (0, 1);
        while at < rows.len() {
            let end = (at + size).min(rows.len());
            view.locate_group(&rows[at..end], &mut out[..end - at]);
            for (row, got) in rows[at..end].iter().zip(&out) {
                assert_eq!(got, &view.locate(&row[..k]), "{k}D {:?}", &row[..k]);
            }
            at = end;
            size = size % GROUP + 1;
        }
    }
}

#[test]
fn walk_alone_finds_the_cell_from_anywhere() {
    for cells in [cells_6d_98(), cells_6d_1004()] {
        let view = cells.as_ref();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for i in 0..2_000 {
            let u = random_direction(&mut rng, 6);
            let from = (i * 7919) as u32 % view.len() as u32;
            let walked = view
                .walk_from(&u, from)
                .expect("walk exceeded its step budget");
            assert_eq!(walked.cell, view.locate_brute(&u).cell);
            check_location(&view, &u, &walked);
        }
    }
}

/// Lattice vectors, their antipodes, the midpoints of cell edges and the centroids of cell faces.
fn special_directions(cells: &CellsRef<'_>, max_cells: usize) -> Vec<Vec<f64>> {
    let k = cells.dims;
    let mut out = Vec::new();
    for i in 0..cells.direction_count() {
        let d = cells.direction(i);
        out.push(d.to_vec());
        out.push(d.iter().map(|x| -x).collect());
    }
    let step = (cells.len() / max_cells).max(1);
    for cell in (0..cells.len()).step_by(step) {
        let corners = cells.cell_corners(cell);
        for a in 0..k {
            for b in (a + 1)..k {
                let mut m: Vec<f64> = (0..k)
                    .map(|j| {
                        cells.direction(corners[a] as usize)[j]
                            + cells.direction(corners[b] as usize)[j]
                    })
                    .collect();
                lattice::normalise(&mut m);
                out.push(m);
            }
            // Centroid of the face opposite corner a (shared with the neighbour there).
            let mut f = vec![0.0; k];
            for (j, &c) in corners.iter().enumerate() {
                if j != a {
                    for (x, d) in f.iter_mut().zip(cells.direction(c as usize)) {
                        *x += d;
                    }
                }
            }
            lattice::normalise(&mut f);
            out.push(f);
        }
    }
    out
}

#[test]
fn walk_equals_brute_force_on_special_directions() {
    let mut all: Vec<Cells> = small_sets()
        .iter()
        .map(|s| Cells::build(s).unwrap())
        .collect();
    all.push(cells_6d_98().clone());
    for cells in &all {
        let view = cells.as_ref();
        let reference = Reference::new(&view);
        for u in special_directions(&view, 400) {
            assert_agree(&view, &reference, &u);
        }
    }
    let view = cells_6d_1004().as_ref();
    let reference = Reference::new(&view);
    special_directions(&view, 600).par_iter().for_each(|u| {
        assert_agree(&view, &reference, u);
    });
}

#[test]
fn a_lattice_vector_gets_all_the_weight() {
    for cells in [cells_6d_98(), cells_6d_1004()] {
        let view = cells.as_ref();
        for i in (0..view.direction_count()).step_by(7) {
            let loc = view.locate(view.direction(i)).unwrap();
            let map = weight_map(&loc);
            assert!(
                (map[&(i as u32)] - 1.0).abs() < 1e-9,
                "direction {i}: {map:?}"
            );
        }
    }
}

#[test]
fn locate_rejects_bad_queries_with_clear_errors() {
    let cells = cells_6d_98();
    assert_eq!(
        cells.locate(&[1.0, 0.0, 0.0]),
        Err(CellsError::WrongDims {
            expected: 6,
            got: 3
        })
    );
    assert_eq!(
        cells.locate(&[f64::NAN, 0.0, 0.0, 0.0, 0.0, 1.0]),
        Err(CellsError::NonFinite)
    );
    assert_eq!(
        cells.locate(&[f64::INFINITY, 0.0, 0.0, 0.0, 0.0, 1.0]),
        Err(CellsError::NonFinite)
    );
    assert_eq!(cells.locate(&[0.0; 6]), Err(CellsError::Zero));
    // Scale does not matter: a long vector is located like its direction.
    let u = [0.3, -0.2, 0.5, 0.1, 0.7, -0.4];
    let long: Vec<f64> = u.iter().map(|x| x * 1e6).collect();
    let (a, b) = (cells.locate(&u).unwrap(), cells.locate(&long).unwrap());
    assert_eq!(a.cell, b.cell);
    for (x, y) in a.weights().iter().zip(b.weights()) {
        assert!((x - y).abs() < 1e-12);
    }
}

#[test]
fn directions_in_a_half_space_are_refused() {
    // Directions all with positive first coordinate leave the opposite side without cells.
    let coords: Vec<f64> = [
        [1.0, 0.2, 0.1],
        [1.0, -0.2, 0.1],
        [1.0, 0.0, -0.2],
        [1.0, 0.1, 0.0],
    ]
    .iter()
    .flatten()
    .copied()
    .collect();
    let set =
        DirectionSet::from_rows(3, lattice::Family::Lovisolo { delta_rad: 1.0 }, coords).unwrap();
    assert!(
        matches!(Cells::build(&set), Err(CellsError::NotSurrounding { .. })),
        "{:?}",
        Cells::build(&set)
    );
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(2000))]

    #[test]
    fn located_weights_are_barycentric(seed in any::<u64>(), which in 0usize..4) {
        let cells = match which {
            0 => cells_6d_98(),
            1 => cells_6d_1004(),
            _ => {
                static SMALL: OnceLock<Vec<Cells>> = OnceLock::new();
                let small = SMALL.get_or_init(|| small_sets().iter().map(|s| Cells::build(s).unwrap()).collect());
                &small[(seed % small.len() as u64) as usize]
            }
        };
        let view = cells.as_ref();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let u = random_direction(&mut rng, view.dims);
        let loc = view.locate(&u).unwrap();
        check_location(&view, &u, &loc);
    }
}

#[test]
fn walk_equals_brute_force_on_refined_lattices() {
    // Refinement appends directions at (jittered) cell centroids and triangulates again, so a
    // refined lattice is denser in some regions than in others: the walk must still find the
    // exit cell everywhere, in 3D and in 6D.
    use latticedb::db::Database;
    use latticedb::refine::{refine_file, RefineParams};
    use latticedb::subtask::analytic::Star;
    let dir = tempfile::tempdir().unwrap();
    for (dims, set, budget) in [
        (3, lattice::geodesic(1).unwrap(), 400),
        (6, lattice::lovisolo_with_count(6, 98).unwrap(), 1200),
    ] {
        let star = Star::standard(dims).unwrap();
        let name = format!("star-{dims}.ldb");
        let schedule = common::schedule(0.1, 2.0);
        let (path, _) = common::database_in(dir.path(), &name, &star, &set, schedule);
        let params = RefineParams {
            max_simulations: budget,
            ..RefineParams::default()
        };
        refine_file(&path, &star, &params, &mut |_, _| {}, &|| {}).unwrap();
        let database = Database::open(&path).unwrap();
        let cells = database.cells();
        assert!(
            cells.directions.len() / dims > set.len() * 3 / 2,
            "refinement added only {} directions",
            cells.directions.len() / dims - set.len()
        );
        let reference = Reference::new(&cells);
        let disagreements: usize = (0..5_000u64)
            .into_par_iter()
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(77_000 + i);
                let u = random_direction(&mut rng, dims);
                usize::from(!assert_agree(&cells, &reference, &u))
            })
            .sum();
        assert_eq!(disagreements, 0, "{dims}D refined");
        // The lattice's own directions (shared corners of many cells) too.
        for d in 0..cells.directions.len() / dims {
            let u = &cells.directions[d * dims..(d + 1) * dims];
            assert_agree(&cells, &reference, u);
        }
    }
}
