//! Prediction on analytic subtasks: exactness where e_y is linear, the conservative verdict's
//! zero false positives on a convex region, the default verdict on a non-convex one, points
//! behind a hole, unknown beyond D, bad input.

mod common;

use common::{random_in_ball, to_physical};
use latticedb::lattice::{self, DirectionSet};
use latticedb::predict::{PredictError, Status};
use latticedb::subtask::analytic::{Ellipsoid, GroundTruth, Star};
use latticedb::subtask::Subtask;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

#[test]
fn interpolation_is_exact_where_the_output_is_linear() {
    // The ellipsoid's e_y is linear in e_x, so the interpolant must reproduce it everywhere
    // inside the sampled region, up to the f32 rounding of the stored samples.
    for (task, set) in [
        (
            Ellipsoid::standard(2).unwrap(),
            lattice::circle(12).unwrap(),
        ),
        (
            Ellipsoid::standard(3).unwrap(),
            lattice::geodesic(1).unwrap(),
        ),
        (
            Ellipsoid::standard(6).unwrap(),
            lattice::lovisolo(6, 0.8).unwrap(),
        ),
    ] {
        let model = common::model(&task, &set, common::schedule(0.1, 2.0));
        let predictor = model.predictor();
        // Exact up to the storage: each sample rounded to f32 (2^-24 relative), combined with
        // weights summing to 1; f32::EPSILON is twice that bound, plus f64's own rounding.
        let largest = model
            .contents
            .outputs
            .iter()
            .fold(0.0f64, |a, &y| a.max(f64::from(y).abs()));
        let tolerance = f64::from(f32::EPSILON) * largest + 1e-12;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut checked = 0;
        for _ in 0..2000 {
            let s = random_in_ball(&mut rng, task.error_dims(), 2.0);
            let x = to_physical(&task, &s);
            let (p, e_y) = predictor.predict(&x).unwrap();
            if p.status == Status::Unknown || p.e_y_extrapolated {
                continue;
            }
            let truth = task.simulate(&x).unwrap().output;
            for (a, b) in e_y.iter().zip(&truth) {
                assert!(
                    (a - b).abs() <= tolerance,
                    "{}: e_y {e_y:?} vs {truth:?} at {x:?} (tolerance {tolerance:e})",
                    task.name()
                );
            }
            checked += 1;
        }
        assert!(
            checked > 500,
            "{}: only {checked} points inside the sampled region",
            task.name()
        );
        // The origin and points on a lattice ray are exact too.
        let (_, e_y) = predictor.predict(&vec![0.0; task.error_dims()]).unwrap();
        assert!(e_y.iter().all(|y| y.abs() < 1e-15));
    }
}

/// Conservative false positives, conservative positives and the default verdict's accuracy
/// (among known errors) of `task` built on `set`, at `samples` random errors.
fn conservative_false_positives(
    task: &dyn GroundTruth,
    set: &DirectionSet,
    samples: usize,
) -> (usize, usize, f64) {
    let model = common::model(task, set, common::schedule(0.05, 3.0));
    let predictor = model.predictor();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut false_positives, mut inside, mut correct, mut known) = (0, 0, 0, 0);
    for _ in 0..samples {
        let s = random_in_ball(&mut rng, task.error_dims(), 3.0);
        let x = to_physical(task, &s);
        let (p, _) = predictor.predict(&x).unwrap();
        let truth = task.simulate(&x).unwrap().success();
        if p.success_conservative {
            inside += 1;
            if !truth {
                false_positives += 1;
            }
        }
        if p.status == Status::Ok {
            known += 1;
            correct += usize::from(p.success == truth);
        }
    }
    (false_positives, inside, correct as f64 / known as f64)
}

#[test]
fn conservative_verdict_has_no_false_positives_on_a_convex_region() {
    for (task, set) in [
        (Ellipsoid::standard(2).unwrap(), lattice::circle(6).unwrap()),
        (
            Ellipsoid::standard(3).unwrap(),
            lattice::geodesic(1).unwrap(),
        ),
        (
            Ellipsoid::standard(6).unwrap(),
            lattice::lovisolo(6, 0.8).unwrap(),
        ),
    ] {
        let (fp, inside, accuracy) = conservative_false_positives(&task, &set, 100_000);
        println!(
            "{}: {inside} of 100000 conservatively inside, default verdict's accuracy {accuracy:.4}",
            task.name()
        );
        assert!(
            inside > 1000,
            "{}: the conservative region is nearly empty ({inside})",
            task.name()
        );
        assert_eq!(fp, 0, "{}: {fp} conservative false positives", task.name());
    }
}

#[test]
fn the_default_verdict_is_mostly_right_on_the_non_convex_region() {
    for (task, set) in [
        (Star::standard(2).unwrap(), lattice::circle(12).unwrap()),
        (Star::standard(3).unwrap(), lattice::geodesic(1).unwrap()),
    ] {
        let (_, _, accuracy) = conservative_false_positives(&task, &set, 20_000);
        println!("{}: default verdict's accuracy {accuracy:.4}", task.name());
        assert!(accuracy > 0.9, "{}: accuracy {accuracy}", task.name());
    }
}

#[test]
fn beyond_the_sampled_radius_is_unknown() {
    let task = Star::standard(3).unwrap();
    let model = common::coarse_star_3d();
    let predictor = model.predictor();
    let (p, e_y) = predictor
        .predict(&to_physical(&task, &[2.5, 0.0, 0.0]))
        .unwrap();
    assert_eq!(p.status, Status::Unknown);
    assert!(!p.success_conservative);
    assert!(e_y.iter().all(|y| y.is_nan()));
    assert!((p.radius_lattice_units - 2.5).abs() < 1e-12);
}

#[test]
fn bad_input_is_an_error() {
    let model = common::coarse_star_3d();
    let predictor = model.predictor();
    assert_eq!(
        predictor.predict(&[0.0, 0.0]).unwrap_err(),
        PredictError::WrongDims {
            expected: 3,
            got: 2
        }
    );
    assert_eq!(
        predictor.predict(&[0.0, f64::NAN, 0.0]).unwrap_err(),
        PredictError::NonFinite { index: 1 }
    );
    // Finite, but the squared radius overflows: an error, not an answer with an infinite
    // radius (and not, as it once was, "coordinate 0 is not finite"). Just below, an answer.
    assert_eq!(
        predictor.predict(&[0.0, 1e300, 0.0]).unwrap_err(),
        PredictError::TooLarge
    );
    let (p, _) = predictor.predict(&[0.0, 1e150, 0.0]).unwrap();
    assert_eq!(p.status, Status::Unknown);
    let mut line = predictor.line(&[0.0; 3], &[1.0, 0.0, 0.0]).unwrap();
    assert_eq!(
        predictor.verdicts_on_line(&mut line, 1e300).unwrap_err(),
        PredictError::TooLarge
    );
    let mut short = [0.0; 2];
    assert!(matches!(
        predictor.predict_into(&[0.0; 3], &mut short),
        Err(PredictError::WrongOutputDims { .. })
    ));
}

#[test]
fn points_behind_a_hole_are_predicted_successes_and_integration_counts_them() {
    use latticedb::integrate::{integrate, Density, Gaussian, IntegrationParams};
    use latticedb::predict::Verdict;
    use latticedb::subtask::analytic::Holed;
    // A ball of radius 1.5 with a hole of radius 0.35 at 0.8 along x: rays near +x succeed up
    // to about 0.45, fail through the hole, and succeed again from about 1.15 to 1.5.
    let task = Holed::standard(3).unwrap();
    let set = lattice::geodesic(3).unwrap();
    let model = common::model(&task, &set, common::schedule(0.05, 2.0));
    // The rays through the hole keep all three boundaries.
    let rays = &model.contents.rays;
    let holed_rays = (0..rays.offsets.len() - 1)
        .filter(|&k| rays.ray(k).len() == 3)
        .count();
    assert!(holed_rays >= 5, "{holed_rays} rays see the hole");
    let predictor = model.predictor();
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut behind, mut found, mut conservative) = (0, 0, 0);
    for _ in 0..200_000 {
        let x: Vec<f64> = (0..3).map(|_| rng.gen_range(-1.6..1.6)).collect();
        let r = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        // Behind the hole: in the cone around +x that the hole shadows, beyond it, inside the
        // ball, with some room from every boundary.
        let cos = x[0] / r;
        if !(cos > 0.97 && r > 1.25 && r < 1.4 && task.inside(&x)) {
            continue;
        }
        behind += 1;
        let (p, _) = predictor.predict(&x).unwrap();
        found += p.verdict(Verdict::Boundary) as usize;
        conservative += p.success_conservative as usize;
    }
    assert!(behind > 200, "{behind} points behind the hole");
    let share = found as f64 / behind as f64;
    eprintln!("behind the hole: {behind} points, boundary verdict finds {share:.3}, conservative {conservative}");
    assert!(share > 0.95, "only {share} of the points behind the hole");
    // The paper's conservative test stops at the first failure along every ray.
    assert_eq!(conservative, 0);
    // Integration counts them: a Gaussian centred behind the hole, against a plain Monte Carlo
    // of the subtask itself, and far above what the first interval alone would give.
    let mean = [1.3, 0.0, 0.0];
    let sigma = [0.1, 0.1, 0.1];
    let density = Density::Gaussian(Gaussian::diagonal(&mean, &sigma).unwrap());
    let estimate = integrate(
        &predictor,
        &density,
        &IntegrationParams {
            samples: 1 << 16,
            ..Default::default()
        },
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let n = 200_000;
    let mut hits = 0;
    for _ in 0..n {
        let x: Vec<f64> = (0..3)
            .map(|i| mean[i] + sigma[i] * common::normal(&mut rng))
            .collect();
        hits += task.simulate(&x).unwrap().success() as usize;
    }
    let truth = hits as f64 / n as f64;
    eprintln!(
        "behind the hole: probability {:.4} (bracket {:.4}..{:.4}), Monte Carlo {truth:.4}",
        estimate.probability, estimate.probability_conservative, estimate.probability_optimistic
    );
    assert!(truth > 0.3, "the density is behind the hole ({truth})");
    assert!((estimate.probability - truth).abs() < 0.05);
    assert!(estimate.probability_conservative < 0.01);
    assert!(estimate.probability_optimistic >= truth - 0.01);
}
