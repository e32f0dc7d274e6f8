//! The smooth boundary (src/smooth.rs) on analytic regions with exact ground truth: it follows a
//! curved boundary closer than the corner interpolation of the boundary verdict, and the success
//! probability it integrates is closer to the truth.

mod common;

use common::{model, normal, random_direction, schedule};
use latticedb::integrate::{integrate, Density, Estimator, Gaussian, IntegrationParams};
use latticedb::predict::Verdict;
use latticedb::smooth::SmoothBoundary;
use latticedb::subtask::analytic::{Ellipsoid, GroundTruth, Star};
use rand::SeedableRng;

#[test]
fn the_smooth_boundary_follows_a_curved_boundary_closer_than_the_corners() {
    let task = Ellipsoid::standard(3).unwrap();
    let model = model(
        &task,
        &latticedb::lattice::geodesic(1).unwrap(),
        schedule(0.02, 2.0),
    );
    let predictor = model.predictor();
    let model = predictor.fit_smooth().unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (mut smooth, mut corners, mut n) = (0.0, 0.0, 0);
    while n < 400 {
        let u = random_direction(&mut rng, 3);
        let truth = task.boundary_radius(&u);
        if truth > 1.9 {
            continue; // beyond D the rays have no boundary to interpolate
        }
        let probe: Vec<f64> = u.iter().map(|x| 0.5 * x).collect();
        let (p, _) = predictor.predict(&probe).unwrap();
        smooth += (model.radius(&u) - truth).powi(2);
        corners += (p.unbiased_boundary_radius_lattice_units - truth).powi(2);
        n += 1;
    }
    let (smooth, corners) = ((smooth / n as f64).sqrt(), (corners / n as f64).sqrt());
    assert!(
        smooth < 0.7 * corners,
        "rms error of the boundary radius: smooth {smooth}, corners {corners}"
    );
}

#[test]
fn the_smooth_probability_is_closer_to_the_truth_on_the_6d_star() {
    // The paper's 6D case with the 1004-direction lattice: cells some 35 degrees across, over
    // which the star's lobes curve (docs/validation.md measures the same at 2^20 points).
    let task = Star::standard(6).unwrap();
    let set = latticedb::lattice::lovisolo_with_count(6, 1004).unwrap();
    let model = model(&task, &set, schedule(0.1, 2.0));
    let predictor = model.predictor();
    let sigma = 0.6;
    let gaussian = Gaussian::diagonal(&[0.0; 6], &[sigma; 6]).unwrap();
    let at = |verdict| {
        integrate(
            &predictor,
            &Density::Gaussian(gaussian.clone()),
            &IntegrationParams {
                samples: 1 << 17,
                estimator: Estimator::QuasiMonteCarlo,
                verdict,
                seed: 1,
            },
        )
        .unwrap()
    };
    let (smooth, boundary) = (at(Verdict::Smooth), at(Verdict::Boundary));
    // The truth, over the same sampled ball (mass beyond D excluded, as the estimate does).
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let (mut inside, mut total) = (0usize, 0usize);
    for _ in 0..400_000 {
        let x: Vec<f64> = (0..6).map(|_| sigma * normal(&mut rng)).collect();
        let r = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        if r > 2.0 {
            continue;
        }
        total += 1;
        let u: Vec<f64> = x.iter().map(|v| v / r).collect();
        inside += (r <= task.boundary_radius(&u)) as usize;
    }
    let beyond_mass = 1.0 - total as f64 / 400_000.0;
    let truth = inside as f64 / 400_000.0;
    let (e_smooth, e_boundary) = (smooth.probability - truth, boundary.probability - truth);
    assert!(
        e_smooth.abs() < 0.5 * e_boundary.abs() && e_smooth.abs() < 0.005,
        "truth {truth} (beyond D {beyond_mass}): smooth {} ({e_smooth:+}), boundary {} ({e_boundary:+})",
        smooth.probability,
        boundary.probability
    );
    // The model fitted by integration is the one a caller can attach.
    let model: SmoothBoundary = predictor.fit_smooth().unwrap();
    assert_eq!(model.len(), set.len());
    let attached = integrate(
        &predictor.with_smooth(&model),
        &Density::Gaussian(gaussian),
        &IntegrationParams {
            samples: 1 << 17,
            estimator: Estimator::QuasiMonteCarlo,
            verdict: Verdict::Smooth,
            seed: 1,
        },
    )
    .unwrap();
    assert_eq!(attached.probability, smooth.probability);
}

#[test]
fn the_smooth_verdict_never_claims_what_every_corner_has_ruled_out() {
    // A narrow failure wedge on the coarse 6D lattice: the global fit overshoots beside it
    // (unlimited, it claimed successes beyond every corner's simulated failure here), and the
    // corners' own simulations limit it.
    let task =
        latticedb::subtask::suite::Region::new(latticedb::subtask::suite::Family::Wedge, 6, 0)
            .unwrap();
    let model = model(
        &task,
        &latticedb::lattice::lovisolo_with_count(6, 98).unwrap(),
        schedule(0.1, 2.0),
    );
    let predictor = model.predictor();
    let smooth = predictor.fit_smooth().unwrap();
    let predictor = predictor.with_smooth(&smooth);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let mut checked = 0;
    for _ in 0..20_000 {
        let e: Vec<f64> = predictor
            .scales()
            .iter()
            .map(|s| 0.5 * s * normal(&mut rng))
            .collect();
        let (p, _) = predictor.predict(&e).unwrap();
        if p.success_smooth == Some(true) {
            assert!(
                p.success_optimistic,
                "smooth success beyond every corner at {e:?}"
            );
            checked += 1;
        }
    }
    assert!(checked > 1000, "{checked} smooth successes");
}
