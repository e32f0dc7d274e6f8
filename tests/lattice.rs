//! Direction sets: the paper's counts, unit norms, no duplicates, the other families.

use std::f64::consts::PI;

use latticedb::lattice::{self, DirectionSet, Family, LatticeError};
use proptest::prelude::*;

/// The counts table of docs/method.md, "The lattice" (K = 2, 3, 6).
const DELTAS: [f64; 10] = [1.2, 1.1, 1.0, 0.9, 0.8, 0.7, 0.6, 0.55, 0.5, 0.4];
const COUNTS: [(usize, [usize; 10]); 3] = [
    (2, [5, 6, 6, 7, 8, 9, 10, 11, 13, 16]),
    (3, [9, 11, 13, 15, 20, 26, 34, 41, 51, 78]),
    (6, [14, 24, 34, 53, 98, 188, 406, 627, 1004, 3041]),
];

#[test]
fn lovisolo_reproduces_the_counts_table() {
    for (dims, counts) in COUNTS {
        for (delta, expected) in DELTAS.iter().zip(counts) {
            assert_eq!(
                lattice::lovisolo_count(dims, *delta).unwrap(),
                expected,
                "K={dims} delta={delta}"
            );
            if expected > dims {
                assert_eq!(
                    lattice::lovisolo(dims, *delta).unwrap().len(),
                    expected,
                    "K={dims} delta={delta}"
                );
            }
        }
    }
}

#[test]
fn paper_6d_lattices_have_98_and_1004_directions() {
    assert_eq!(lattice::lovisolo(6, 0.8).unwrap().len(), 98);
    assert_eq!(lattice::lovisolo(6, 0.5).unwrap().len(), 1004);
}

#[test]
fn lovisolo_with_count_finds_the_paper_spacings() {
    let s98 = lattice::lovisolo_with_count(6, 98).unwrap();
    assert_eq!(s98.len(), 98);
    let Family::Lovisolo { delta_rad } = s98.family() else {
        panic!("wrong family")
    };
    assert!((0.799..=0.805).contains(&delta_rad), "delta {delta_rad}");
    assert_eq!(lattice::lovisolo_with_count(6, 1004).unwrap().len(), 1004);
}

fn assert_unit_and_distinct(set: &DirectionSet) {
    for (i, d) in set.iter().enumerate() {
        assert_eq!(d.len(), set.dims());
        let norm = lattice::dot(d, d).sqrt();
        assert!((norm - 1.0).abs() < 1e-12, "direction {i} has norm {norm}");
    }
    let min = set.min_neighbour_angle_rad();
    assert!(min > 1e-6, "two directions coincide (min angle {min})");
}

#[test]
fn circle_is_equally_spaced() {
    for n in [6, 12, 7] {
        let set = lattice::circle(n).unwrap();
        assert_eq!(set.len(), n);
        assert_unit_and_distinct(&set);
        for (j, d) in set.iter().enumerate() {
            let angle = 2.0 * PI * j as f64 / n as f64;
            assert!((d[0] - angle.cos()).abs() < 1e-15 && (d[1] - angle.sin()).abs() < 1e-15);
        }
        assert!((set.min_neighbour_angle_rad() - 2.0 * PI / n as f64).abs() < 1e-12);
    }
}

#[test]
fn geodesic_counts_and_spacing() {
    let ico = lattice::icosahedron();
    assert_eq!(ico.len(), 12);
    assert_unit_and_distinct(&ico);
    // The icosahedron's neighbour angle is atan(2).
    assert!((ico.min_neighbour_angle_rad() - 2f64.atan()).abs() < 1e-12);
    for (s, n) in [(1, 42), (2, 162), (3, 642)] {
        let set = lattice::geodesic(s).unwrap();
        assert_eq!(set.len(), n);
        assert_eq!(lattice::geodesic_count(s), n);
        assert_unit_and_distinct(&set);
    }
    assert!((lattice::geodesic(1).unwrap().min_neighbour_angle_rad() - 0.5536).abs() < 1e-3);
    assert_eq!(lattice::geodesic_subdivisions_for(42).unwrap(), 1);
    assert!(matches!(
        lattice::geodesic_subdivisions_for(40),
        Err(LatticeError::NoSuchCount { .. })
    ));
}

#[test]
fn bad_parameters_are_clear_errors() {
    assert!(matches!(
        lattice::lovisolo(1, 0.5),
        Err(LatticeError::UnsupportedDims { dims: 1 })
    ));
    assert!(matches!(
        lattice::lovisolo(9, 0.5),
        Err(LatticeError::UnsupportedDims { dims: 9 })
    ));
    for delta in [0.0, -0.1, f64::NAN, f64::INFINITY, 4.0] {
        assert!(
            matches!(
                lattice::lovisolo(3, delta),
                Err(LatticeError::BadDelta { .. })
            ),
            "{delta}"
        );
    }
    // Counting a fine spacing stops past the limit: the message says "more than", not the
    // count where it stopped; a count asked for is named.
    let fine = lattice::lovisolo(6, 0.05).unwrap_err();
    assert!(matches!(fine, LatticeError::TooMany { .. }));
    assert_eq!(
        fine.to_string(),
        "more than 20000 directions, the limit: choose a coarser lattice"
    );
    assert_eq!(
        lattice::lovisolo_with_count(6, 5_000_000)
            .unwrap_err()
            .to_string(),
        "5000000 directions exceed the limit of 20000: choose a coarser lattice"
    );
    assert!(matches!(
        lattice::lovisolo(6, 3.0),
        Err(LatticeError::TooFew { .. })
    ));
    assert!(matches!(
        lattice::circle(2),
        Err(LatticeError::TooFew { .. })
    ));
    assert!(matches!(
        lattice::build(3, Family::Circle { n: 6 }),
        Err(LatticeError::WrongDimsForFamily { .. })
    ));
    assert!(matches!(
        lattice::build(2, Family::Geodesic { subdivisions: 1 }),
        Err(LatticeError::WrongDimsForFamily { .. })
    ));
    // Errors are written for users.
    let message = lattice::lovisolo(9, 0.5).unwrap_err().to_string();
    assert!(message.contains("between 2 and 8"), "{message}");
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(48))]

    /// Any dimension and spacing: unit directions, none coinciding, count as predicted.
    #[test]
    fn lovisolo_directions_are_unit_and_distinct(dims in 2usize..=8, delta in 0.45f64..1.5) {
        let count = lattice::lovisolo_count(dims, delta).unwrap();
        prop_assume!(count > dims && count <= 4000);
        let set = lattice::lovisolo(dims, delta).unwrap();
        prop_assert_eq!(set.len(), count);
        prop_assert_eq!(set.dims(), dims);
        assert_unit_and_distinct(&set);
    }
}
