//! The verdicts along a ray from the origin in closed form (`Predictor::verdict_radii`) against
//! the pointwise verdicts, the directional estimator's closed-form rays against its marched
//! ones, and success probabilities to a requested standard error.

mod common;

use common::{model, schedule, Model};
use latticedb::integrate::{
    integrate, integrate_to, Density, Estimator, Gaussian, IntegrateError, IntegrationParams,
    Verdict,
};
use latticedb::lattice;
use latticedb::subtask::analytic::{Ellipsoid, Holed, Star};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The databases every test runs on: a star in 2D, 3D and 6D, an ellipsoid in 3D, and a holed
/// region in 3D (whose cells with holes have no closed form).
fn models() -> Vec<(&'static str, Model)> {
    vec![
        (
            "star 2D",
            model(
                &Star::standard(2).unwrap(),
                &lattice::circle(24).unwrap(),
                schedule(0.1, 2.0),
            ),
        ),
        (
            "star 3D",
            model(
                &Star::standard(3).unwrap(),
                &lattice::geodesic(2).unwrap(),
                schedule(0.1, 2.0),
            ),
        ),
        (
            "ellipsoid 3D",
            model(
                &Ellipsoid::standard(3).unwrap(),
                &lattice::geodesic(1).unwrap(),
                schedule(0.1, 2.0),
            ),
        ),
        (
            "star 6D",
            model(
                &Star::standard(6).unwrap(),
                &lattice::lovisolo(6, 0.8).unwrap(),
                schedule(0.2, 2.0),
            ),
        ),
        (
            "holed 3D",
            model(
                &Holed::standard(3).unwrap(),
                &lattice::geodesic(2).unwrap(),
                schedule(0.1, 2.0),
            ),
        ),
    ]
}

fn unit(rng: &mut ChaCha8Rng, k: usize) -> Vec<f64> {
    let u: Vec<f64> = (0..k).map(|_| rng.gen_range(-1.0..1.0)).collect();
    let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
    u.into_iter().map(|x| x / norm).collect()
}

/// Each verdict's radius is where the pointwise verdict changes: it holds just inside, fails
/// just outside (or holds up to the sampled region's edge when the radius is beyond it).
#[test]
fn each_radius_is_where_its_verdict_changes() {
    for (label, m) in models() {
        let base = m.predictor();
        let model = base.fit_smooth().unwrap();
        let p = base.with_smooth(&model);
        let k = p.dims();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (mut closed, mut open) = (0, 0);
        for _ in 0..400 {
            let u = unit(&mut rng, k);
            let Some(radii) = p.verdict_radii(&u) else {
                open += 1;
                continue;
            };
            closed += 1;
            let checks = [
                (Verdict::Cautious, radii.cautious),
                (Verdict::Boundary, radii.boundary),
                (Verdict::Conservative, radii.conservative),
                (Verdict::Optimistic, radii.optimistic),
                (Verdict::Smooth, radii.smooth.unwrap()),
            ];
            let at = |r: f64| {
                let e: Vec<f64> = u.iter().zip(&m.scales).map(|(x, s)| x * r * s).collect();
                p.verdicts(&e, None).unwrap().0
            };
            for (verdict, radius) in checks {
                let edge = radii.outermost;
                if radius < 0.999 * edge {
                    assert!(
                        at(radius * (1.0 - 1e-9)).get(verdict),
                        "{label}: {} fails inside {radius} along {u:?}",
                        verdict.name()
                    );
                    assert!(
                        !at(radius * (1.0 + 1e-9)).get(verdict),
                        "{label}: {} holds outside {radius} along {u:?}",
                        verdict.name()
                    );
                } else if radius > edge {
                    assert!(at(0.999 * edge).get(verdict), "{label}: {}", verdict.name());
                }
            }
        }
        assert!(closed > 0, "{label}: no direction has a closed form");
        if label.starts_with("holed") {
            assert!(
                open > 0,
                "{label}: cells with holes cannot have a closed form"
            );
        } else {
            assert_eq!(
                open, 0,
                "{label}: every cell of a star-shaped region is simple"
            );
        }
    }
}

/// A centred Gaussian's rays in closed form give the probability and the bracket of the same
/// rays marched (a mean off the origin by 1e-200 marches every ray), for every verdict, at a
/// small part of the evaluations.
#[test]
fn closed_form_rays_agree_with_marched_ones() {
    for (label, m) in models() {
        let p = m.predictor();
        let k = p.dims();
        let sigma: Vec<f64> = m.scales.iter().map(|s| 0.5 * s).collect();
        let mut nudged = vec![0.0; k];
        nudged[0] = 1e-200;
        let centred = Density::Gaussian(Gaussian::diagonal(&vec![0.0; k], &sigma).unwrap());
        let off = Density::Gaussian(Gaussian::diagonal(&nudged, &sigma).unwrap());
        for verdict in [
            Verdict::Cautious,
            Verdict::Boundary,
            Verdict::Conservative,
            Verdict::Optimistic,
            Verdict::Smooth,
        ] {
            let params = IntegrationParams {
                samples: 1024,
                estimator: Estimator::Directional,
                verdict,
                seed: 4,
            };
            let a = integrate(&p, &centred, &params).unwrap();
            let b = integrate(&p, &off, &params).unwrap();
            let what = format!("{label}, {}", verdict.name());
            for (x, y, name) in [
                (a.probability, b.probability, "probability"),
                (
                    a.probability_conservative,
                    b.probability_conservative,
                    "low end",
                ),
                (
                    a.probability_optimistic,
                    b.probability_optimistic,
                    "high end",
                ),
                (a.mass_beyond, b.mass_beyond, "mass beyond"),
            ] {
                assert!((x - y).abs() < 1e-8, "{what}: {name} {x} against {y}");
            }
            assert!(
                a.evaluations * 10 < b.evaluations,
                "{what}: {} evaluations closed, {} marched",
                a.evaluations,
                b.evaluations
            );
        }
    }
}

#[test]
fn a_requested_standard_error_is_reached() {
    let m = model(
        &Star::standard(3).unwrap(),
        &lattice::geodesic(2).unwrap(),
        schedule(0.1, 2.0),
    );
    let p = m.predictor();
    let gaussian = Density::Gaussian(Gaussian::diagonal(&[0.0; 3], &[0.6; 3]).unwrap());
    let boxed = Density::UniformBox {
        lower: vec![-1.0; 3],
        upper: vec![1.0; 3],
    };
    let params = IntegrationParams {
        samples: 256,
        ..Default::default()
    };
    for (density, estimator) in [
        (&gaussian, Estimator::Directional),
        (&boxed, Estimator::QuasiMonteCarlo),
    ] {
        let first = integrate(
            &p,
            density,
            &IntegrationParams {
                estimator,
                ..params
            },
        )
        .unwrap();
        for asked in [0.002, 0.0005] {
            let r = integrate_to(&p, density, &params, asked).unwrap();
            assert!(r.standard_error <= asked, "{asked}: {r:?}");
            assert_eq!(r.estimator, estimator);
            assert!(
                (r.probability - first.probability).abs()
                    < 4.0 * (first.standard_error + r.standard_error),
                "{asked}: {} against {}",
                r.probability,
                first.probability
            );
            if first.standard_error > asked {
                assert!(r.samples > 256, "{asked}: grew to {}", r.samples);
            }
        }
    }
    // Each round extends the last one's directions: the answer is that of one run at the
    // final count.
    let r = integrate_to(&p, &gaussian, &params, 0.0005).unwrap();
    let once = integrate(
        &p,
        &gaussian,
        &IntegrationParams {
            samples: r.samples,
            estimator: Estimator::Directional,
            ..params
        },
    )
    .unwrap();
    assert!((r.probability - once.probability).abs() < 1e-12);
    assert!((r.standard_error - once.standard_error).abs() < 1e-12);
    assert_eq!(r.evaluations, once.evaluations);
    for bad in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            integrate_to(&p, &gaussian, &params, bad),
            Err(IntegrateError::BadStandardError(_))
        ));
    }
    // A standard error no count within the limit can reach is refused after the first round,
    // not computed up to the limit: the error names the first round's count.
    for density in [&gaussian, &boxed] {
        match integrate_to(&p, density, &params, 1e-300) {
            Err(IntegrateError::StandardErrorNotReached { samples, .. }) => {
                assert_eq!(samples, params.samples, "refused after the first round")
            }
            other => panic!("{other:?}"),
        }
    }
}
