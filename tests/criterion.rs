//! User success criteria S_Y over stored outcomes: recomputed radii, zero false positives of the
//! conservative verdict under a new convex criterion, caching, and bad criteria.

mod common;

use std::sync::Arc;

use common::schedule;
use latticedb::criterion::{Criterion, CriterionCache, CriterionError, OutputBounds, SuccessTable};
use latticedb::db::{self, Database};
use latticedb::lattice;
use latticedb::predict::{Predictor, Status};
use latticedb::subtask::analytic::Ellipsoid;
use latticedb::subtask::{StatusFlags, Subtask};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The 3D ellipsoid on the 42-direction geodesic lattice (eps 0.05, D 3), written and opened.
fn ellipsoid_db() -> (Ellipsoid, Database) {
    let task = Ellipsoid::standard(3).unwrap();
    let set = lattice::geodesic(1).unwrap();
    // The snapshot outlives its file (and the temporary directory).
    let (_dir, database) = common::database(&task, &set, schedule(0.05, 3.0));
    (task, database)
}

/// |e_y,0| <= 0.4 on top of the recorded success: e_y is linear for the ellipsoid, so the new
/// region (ellipsoid cut by a slab) is still convex.
fn tight() -> Criterion {
    Criterion {
        bounds: OutputBounds::Box {
            lower: vec![-0.4, -1e9, -1e9],
            upper: vec![0.4, 1e9, 1e9],
        },
        ..Default::default()
    }
}

#[test]
fn the_default_criterion_reproduces_the_recorded_verdicts() {
    let (_, database) = ellipsoid_db();
    let table = SuccessTable::for_database(&Criterion::default(), &database).unwrap();
    assert_eq!(table.rays.offsets, database.rays().offsets);
    assert_eq!(table.rays.boundaries, database.rays().boundaries);
    let recorded: Vec<u32> = database
        .flags()
        .iter()
        .map(|f| f & StatusFlags::SUCCESS.0)
        .collect();
    assert_eq!(table.flags, recorded);
}

#[test]
fn a_tighter_criterion_shrinks_the_region_without_false_positives() {
    let (task, database) = ellipsoid_db();
    let criterion = tight();
    let table = SuccessTable::for_database(&criterion, &database).unwrap();
    let recorded = SuccessTable::for_database(&Criterion::default(), &database).unwrap();
    assert!(table.successes < recorded.successes);
    let (tight_radii, radii) = (
        table.success_radii(database.max_radius()),
        database.success_radii(),
    );
    assert!(tight_radii.iter().zip(&radii).all(|(a, b)| a <= b));
    assert!(tight_radii.iter().zip(&radii).any(|(a, b)| a < b));

    let base = Predictor::new(&database);
    let predictor = base.with_criterion(&table).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let (mut inside, mut agree, mut checked) = (0, 0, 0);
    for _ in 0..100_000 {
        let x: Vec<f64> = (0..3).map(|_| rng.gen_range(-2.5..2.5)).collect();
        let (p, _) = predictor.predict(&x).unwrap();
        if p.status == Status::Unknown {
            continue;
        }
        checked += 1;
        let truth = task.simulate(&x).unwrap();
        let ok = criterion.accepts(truth.flags.0, &truth.output);
        if p.success_conservative {
            inside += 1;
            assert!(
                ok,
                "conservative false positive at {x:?} under the new criterion"
            );
        }
        if p.success == ok {
            agree += 1;
        }
    }
    eprintln!(
        "tight criterion: {inside} conservative positives, default verdict's accuracy {:.3} over {checked}",
        agree as f64 / checked as f64
    );
    assert!(inside > 1000);
    assert!(agree as f64 / checked as f64 > 0.9);
}

#[test]
fn the_exact_origin_reads_the_closest_success_radius_of_every_source() {
    // At the origin no direction is given, so the conservative boundary is the smallest success
    // radius of any ray. The mapped database computes it once at open, owned contents and a
    // criterion's table when their predictor is made: all three must agree with a scan.
    let (_, database) = ellipsoid_db();
    let smallest = |radii: Vec<f64>| radii.into_iter().fold(f64::INFINITY, f64::min);
    let origin = [0.0; 3];
    let recorded = smallest(database.success_radii());
    assert!(recorded > 0.0 && recorded < database.max_radius());
    assert_eq!(database.min_success_radius(), recorded);
    let (p, _) = Predictor::new(&database).predict(&origin).unwrap();
    assert_eq!(p.conservative_boundary_radius_lattice_units, recorded);
    assert!(p.success_conservative);

    let contents = db::Contents::from_database(&database);
    let (p, _) = Predictor::from_contents(&contents, database.scales())
        .predict(&origin)
        .unwrap();
    assert_eq!(p.conservative_boundary_radius_lattice_units, recorded);

    let table = SuccessTable::for_database(&tight(), &database).unwrap();
    let tighter = smallest(table.success_radii(database.max_radius()));
    assert!(tighter > 0.0 && tighter < recorded);
    let (p, _) = Predictor::new(&database)
        .with_criterion(&table)
        .unwrap()
        .predict(&origin)
        .unwrap();
    assert_eq!(p.conservative_boundary_radius_lattice_units, tighter);
    assert_eq!(p.margin_lattice_units, tighter);
}

#[test]
fn output_bounds_alone_can_decide() {
    let (_, database) = ellipsoid_db();
    let everything = Criterion {
        required_flags: 0,
        forbidden_flags: 0,
        bounds: OutputBounds::None,
    };
    let table = SuccessTable::for_database(&everything, &database).unwrap();
    assert_eq!(table.successes, database.sample_count());
    assert!(table
        .success_radii(database.max_radius())
        .iter()
        .all(|&d| d == database.max_radius()));
    // An ellipsoidal bound |e_y| <= 0.5 around 0 in every output coordinate.
    let ball = Criterion {
        required_flags: 0,
        forbidden_flags: 0,
        bounds: OutputBounds::Ellipsoid {
            centre: vec![0.0; 3],
            semi_axes: vec![0.5; 3],
        },
    };
    let table = SuccessTable::for_database(&ball, &database).unwrap();
    assert!(table.successes > 0 && table.successes < database.sample_count());
}

#[test]
fn the_cache_computes_each_criterion_once() {
    let (_, database) = ellipsoid_db();
    let cache = CriterionCache::new(2);
    let a = cache.get(&tight(), &database).unwrap();
    let b = cache.get(&tight(), &database).unwrap();
    assert!(Arc::ptr_eq(&a, &b));
    cache.get(&Criterion::default(), &database).unwrap();
    assert_eq!(cache.len(), 2);
    let everything = Criterion {
        required_flags: 0,
        ..Default::default()
    };
    cache.get(&everything, &database).unwrap();
    assert!(cache.len() <= 2, "the cache stays bounded");
}

#[test]
fn bad_criteria_are_refused() {
    let (_, database) = ellipsoid_db();
    let short = Criterion {
        bounds: OutputBounds::Box {
            lower: vec![0.0],
            upper: vec![1.0],
        },
        ..Default::default()
    };
    assert!(matches!(
        SuccessTable::for_database(&short, &database),
        Err(CriterionError::WrongDims { expected: 3, .. })
    ));
    let inverted = Criterion {
        bounds: OutputBounds::Box {
            lower: vec![1.0, 0.0, 0.0],
            upper: vec![0.0, 1.0, 1.0],
        },
        ..Default::default()
    };
    assert!(matches!(
        SuccessTable::for_database(&inverted, &database),
        Err(CriterionError::BadBound { index: 0, .. })
    ));
    let flat = Criterion {
        bounds: OutputBounds::Ellipsoid {
            centre: vec![0.0; 3],
            semi_axes: vec![1.0, 0.0, 1.0],
        },
        ..Default::default()
    };
    assert!(matches!(
        SuccessTable::for_database(&flat, &database),
        Err(CriterionError::BadBound { index: 1, .. })
    ));
    let contradictory = Criterion {
        required_flags: 3,
        forbidden_flags: 2,
        ..Default::default()
    };
    assert!(matches!(
        contradictory.validate(3),
        Err(CriterionError::ContradictoryFlags(2))
    ));
    assert!(matches!(
        Criterion::from_json(r#"{"bounds": {"sphere": {}}}"#),
        Err(CriterionError::Parse(_))
    ));
    let parsed =
        Criterion::from_json(r#"{"bounds": {"box": {"lower": [-1, -1, -1], "upper": [1, 1, 1]}}}"#)
            .unwrap();
    assert_eq!(parsed.required_flags, StatusFlags::SUCCESS.0);
    parsed.validate(3).unwrap();
    // A table from another database is refused by the predictor.
    let other = Ellipsoid::standard(3).unwrap();
    let small = common::built(&other, &lattice::icosahedron(), schedule(0.5, 1.0));
    let foreign = SuccessTable::evaluate(
        &Criterion::default(),
        &small.flags,
        &small.outputs,
        3,
        &small.layout(),
        &small.schedule(),
    )
    .unwrap();
    assert!(Predictor::new(&database).with_criterion(&foreign).is_err());
}
