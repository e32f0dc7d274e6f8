//! Success probability: the QMC and directional estimators against plain Monte Carlo run on the
//! analytic subtask itself (10^6 samples) and against closed-form truth, for isotropic,
//! anisotropic and off-centre Gaussians in 2D, 3D and 6D; bad densities.

mod common;

use common::{model, normal, schedule};
use latticedb::integrate::{
    integrate, Density, Estimator, Gaussian, Integral, IntegrateError, IntegrationParams, Verdict,
};
use latticedb::lattice::{self, DirectionSet};
use latticedb::predict::Predictor;
use latticedb::subtask::analytic::{Ellipsoid, Polytope};
use latticedb::subtask::{unit_axes, StatusFlags, Subtask};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF};

const MC_SAMPLES: usize = 1_000_000;

/// Plain Monte Carlo of `P(success)` under N(mean, L L^T) by running the subtask itself: the
/// reference the database's estimators are judged against. Returns (p, standard error).
fn monte_carlo(task: &dyn Subtask, mean: &[f64], chol: &[f64], n: usize, seed: u64) -> (f64, f64) {
    let k = mean.len();
    let chunks = 100;
    let successes: usize = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed * 1000 + c as u64);
            let mut count = 0;
            for _ in 0..n / chunks {
                let z: Vec<f64> = (0..k).map(|_| normal(&mut rng)).collect();
                let x: Vec<f64> = (0..k)
                    .map(|i| mean[i] + (0..=i).map(|j| chol[i * k + j] * z[j]).sum::<f64>())
                    .collect();
                if task
                    .simulate(&x)
                    .unwrap()
                    .flags
                    .contains(StatusFlags::SUCCESS)
                {
                    count += 1;
                }
            }
            count
        })
        .sum();
    let p = successes as f64 / n as f64;
    (p, (p * (1.0 - p) / n as f64).sqrt())
}

/// (label, mean, covariance, lower Cholesky factor), all row-major.
type Case = (&'static str, Vec<f64>, Vec<f64>, Vec<f64>);

/// The three Gaussians of every dimension: isotropic centred, anisotropic correlated centred,
/// and off-centre. Returns (label, mean, covariance, Cholesky factor).
fn gaussians(k: usize) -> Vec<Case> {
    // Build covariances from Cholesky factors so the reference sampler uses the same L.
    let iso: Vec<f64> = (0..k * k)
        .map(|i| if i % (k + 1) == 0 { 0.5 } else { 0.0 })
        .collect();
    let mut aniso = vec![0.0; k * k];
    for i in 0..k {
        aniso[i * k + i] = [0.7, 0.3, 0.5][i % 3];
        if i > 0 {
            aniso[i * k + i - 1] = 0.2;
        }
    }
    let off = iso.iter().map(|v| v * 0.8).collect::<Vec<_>>();
    let cov = |l: &[f64]| -> Vec<f64> {
        (0..k * k)
            .map(|ij| {
                let (i, j) = (ij / k, ij % k);
                (0..k).map(|m| l[i * k + m] * l[j * k + m]).sum()
            })
            .collect()
    };
    let off_mean: Vec<f64> = (0..k).map(|i| [0.5, -0.3, 0.2][i % 3]).collect();
    vec![
        ("isotropic", vec![0.0; k], cov(&iso), iso.clone()),
        ("anisotropic", vec![0.0; k], cov(&aniso), aniso.clone()),
        ("off-centre", off_mean, cov(&off), off),
    ]
}

fn run(
    predictor: &Predictor<'_>,
    density: &Density,
    estimator: Estimator,
    n: usize,
    verdict: Verdict,
) -> Integral {
    integrate(
        predictor,
        density,
        &IntegrationParams {
            samples: n,
            estimator,
            verdict,
            seed: 7,
        },
    )
    .unwrap()
}

fn within(estimate: &Integral, reference: (f64, f64), label: &str) {
    let combined = (estimate.standard_error.powi(2) + reference.1.powi(2)).sqrt();
    let diff = (estimate.probability - reference.0).abs();
    eprintln!(
        "{label}: {:?} p = {:.5} +- {:.2e} (beyond D {:.2e}), reference {:.5} +- {:.2e}, |diff| = {:.2} SE",
        estimate.estimator,
        estimate.probability,
        estimate.standard_error,
        estimate.mass_beyond,
        reference.0,
        reference.1,
        diff / combined
    );
    assert!(
        estimate.standard_error > 0.0 && estimate.standard_error.is_finite(),
        "{label}: standard error {}",
        estimate.standard_error
    );
    assert!(
        diff <= 3.0 * combined,
        "{label}: {:?} estimate {} differs from reference {} by {:.2} standard errors",
        estimate.estimator,
        estimate.probability,
        reference.0,
        diff / combined
    );
}

#[test]
fn estimators_agree_with_monte_carlo_on_an_exactly_represented_region() {
    // The polytope region is represented exactly by the database's interpolated verdict (see
    // `Polytope`), so any disagreement beyond the standard errors is an error in prediction,
    // whitening or the estimators.
    let epsilon = 0.1;
    let gauge = 12.5 * epsilon;
    let cases: Vec<(DirectionSet, usize)> = vec![
        (lattice::circle(16).unwrap(), 2),
        (lattice::geodesic(1).unwrap(), 3),
        (lattice::lovisolo(6, 0.8).unwrap(), 6),
    ];
    for (set, k) in cases {
        let task = Polytope::new(&set, gauge).unwrap();
        let model = model(&task, &set, schedule(epsilon, 4.0));
        let predictor = model.predictor();
        for (label, mean, cov, chol) in gaussians(k) {
            let label = format!("polytope-{k}d {label}");
            let reference = monte_carlo(&task, &mean, &chol, MC_SAMPLES, k as u64);
            let density = Density::Gaussian(Gaussian::new(&mean, &cov).unwrap());
            // The interpolated verdict is the one that represents the polytope exactly.
            let verdict = Verdict::Interpolated;
            let qmc = run(
                &predictor,
                &density,
                Estimator::QuasiMonteCarlo,
                1 << 18,
                verdict,
            );
            within(&qmc, reference, &label);
            let directional = run(&predictor, &density, Estimator::Directional, 4096, verdict);
            within(&directional, reference, &label);
            assert_eq!(qmc.samples, 1 << 18);
            assert!(qmc.replicates >= 16);
        }
    }
}

#[test]
fn a_ball_matches_the_chi_square_truth() {
    // Success inside a disc of radius 1.25 = 12.5 eps. Under the interpolated verdict the
    // database's region is the inscribed 512-gon with vertices on the circle, so the exact
    // truth brackets the estimate between the chi-square mass of the inscribed circle of the
    // polygon and that of the disc. The boundary verdict reads every ray at the error's own
    // radius, where the bracket midpoint 12.5 eps is the disc's radius: it is exact.
    let (rho, n, sigma) = (1.25, 512, 0.8);
    let task = Ellipsoid::new(unit_axes(2), vec![rho, rho]).unwrap();
    let set = lattice::circle(n).unwrap();
    let model = model(&task, &set, schedule(0.1, 3.0));
    let predictor = model.predictor();
    let chi2 = ChiSquared::new(2.0).unwrap();
    let upper = chi2.cdf((rho / sigma).powi(2));
    let lower = chi2.cdf((rho * (std::f64::consts::PI / n as f64).cos() / sigma).powi(2));
    let density = Density::Gaussian(Gaussian::diagonal(&[0.0, 0.0], &[sigma, sigma]).unwrap());
    for (estimator, samples) in [
        (Estimator::QuasiMonteCarlo, 1 << 18),
        (Estimator::Directional, 4096),
    ] {
        let est = run(
            &predictor,
            &density,
            estimator,
            samples,
            Verdict::Interpolated,
        );
        eprintln!(
            "disc: {estimator:?} {} +- {:.1e}, truth in [{lower}, {upper}]",
            est.probability, est.standard_error
        );
        assert!(est.probability >= lower - 3.0 * est.standard_error);
        assert!(est.probability <= upper + 3.0 * est.standard_error);
        let exact = run(&predictor, &density, estimator, samples, Verdict::Boundary);
        eprintln!(
            "disc: {estimator:?} boundary verdict {} +- {:.1e}, truth {upper}",
            exact.probability, exact.standard_error
        );
        assert!((exact.probability - upper).abs() <= 3.0 * exact.standard_error + 1e-9);
        // The bracket holds the truth.
        assert!(exact.probability_conservative <= upper);
        assert!(exact.probability_optimistic >= upper - 3.0 * exact.standard_error);
    }
}

#[test]
fn estimators_agree_with_the_predictor_s_monte_carlo_on_a_curved_region() {
    // On the ellipsoid the database differs from the truth by its discretisation; the estimators
    // must still agree with a plain Monte Carlo run through the same predictor, and the bias
    // against the subtask is reported (not asserted: it is a property of the lattice).
    let task = Ellipsoid::standard(3).unwrap();
    let set = lattice::geodesic(2).unwrap();
    let model = model(&task, &set, schedule(0.05, 3.0));
    let predictor = model.predictor();
    for (label, mean, cov, chol) in gaussians(3) {
        let density = Density::Gaussian(Gaussian::new(&mean, &cov).unwrap());
        // Plain MC through the predictor, with the same L.
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let n = 200_000;
        let mut hits = 0;
        for _ in 0..n {
            let z: Vec<f64> = (0..3).map(|_| normal(&mut rng)).collect();
            let x: Vec<f64> = (0..3)
                .map(|i| mean[i] + (0..=i).map(|j| chol[i * 3 + j] * z[j]).sum::<f64>())
                .collect();
            if predictor.predict(&x).unwrap().0.verdict(Verdict::default()) {
                hits += 1;
            }
        }
        let p = hits as f64 / n as f64;
        let through = (p, (p * (1.0 - p) / n as f64).sqrt());
        let label = format!("ellipsoid-3d/geo162 {label}");
        let verdict = Verdict::default();
        let qmc = run(
            &predictor,
            &density,
            Estimator::QuasiMonteCarlo,
            1 << 18,
            verdict,
        );
        within(&qmc, through, &label);
        let directional = run(&predictor, &density, Estimator::Directional, 4096, verdict);
        within(&directional, through, &label);
        let truth = monte_carlo(&task, &mean, &chol, MC_SAMPLES, 3);
        eprintln!(
            "{label}: representation bias {:+.4} (truth {:.4} +- {:.1e})",
            qmc.probability - truth.0,
            truth.0,
            truth.1
        );
    }
}

#[test]
fn conservative_verdict_gives_a_lower_probability_on_a_convex_region() {
    let task = Ellipsoid::standard(3).unwrap();
    let set = lattice::geodesic(1).unwrap();
    let model = model(&task, &set, schedule(0.1, 3.0));
    let predictor = model.predictor();
    let density = Density::Gaussian(Gaussian::diagonal(&[0.0; 3], &[0.6; 3]).unwrap());
    let mut params = IntegrationParams {
        samples: 1 << 16,
        ..Default::default()
    };
    let by_default = integrate(&predictor, &density, &params).unwrap();
    params.verdict = Verdict::Conservative;
    let conservative = integrate(&predictor, &density, &params).unwrap();
    let truth = {
        let chol = [0.6, 0.0, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0, 0.6];
        monte_carlo(&task, &[0.0; 3], &chol, 200_000, 9)
    };
    assert!(conservative.probability < by_default.probability);
    assert!(
        conservative.probability <= truth.0 + 3.0 * truth.1,
        "conservative {} above truth {}",
        conservative.probability,
        truth.0
    );
}

#[test]
fn mass_beyond_the_sampled_radius_is_reported_not_counted() {
    let task = Ellipsoid::standard(2).unwrap();
    let set = lattice::circle(24).unwrap();
    let model = model(&task, &set, schedule(0.1, 1.0));
    let predictor = model.predictor();
    // A wide Gaussian: most mass lies beyond D = 1.
    let density = Density::Gaussian(Gaussian::diagonal(&[0.0; 2], &[2.0; 2]).unwrap());
    let chi2 = ChiSquared::new(2.0).unwrap();
    let inside_d_at_most = chi2.cdf((1.0f64 / 2.0).powi(2));
    for estimator in [Estimator::QuasiMonteCarlo, Estimator::Directional] {
        let est = run(&predictor, &density, estimator, 1 << 14, Verdict::default());
        assert!(est.mass_beyond > 1.0 - inside_d_at_most - 0.01, "{est:?}");
        // Every direction succeeds up to D here, so the boundary verdict integrates exactly
        // the mass inside D (to the bisection's resolution, 1e-10 of the whitened radius).
        assert!(
            est.probability <= inside_d_at_most + 3.0 * est.standard_error + 1e-9,
            "{est:?}"
        );
    }
    // An empirical set and a box work the same way.
    let rows: Vec<f64> = vec![0.0, 0.0, 5.0, 5.0, 0.2, -0.1, 0.9, 0.9];
    let est = integrate(
        &predictor,
        &Density::Empirical {
            dims: 2,
            samples: rows,
        },
        &IntegrationParams::default(),
    )
    .unwrap();
    assert_eq!(est.samples, 4);
    assert_eq!(est.mass_beyond, 0.5, "(5, 5) and (0.9, 0.9) lie beyond D");
    assert_eq!(est.probability, 0.5);
    let boxed = integrate(
        &predictor,
        &Density::UniformBox {
            lower: vec![-0.3, -0.3],
            upper: vec![0.3, 0.3],
        },
        &IntegrationParams::default(),
    )
    .unwrap();
    assert_eq!(boxed.probability, 1.0, "the box lies inside the ellipsoid");
    assert_eq!(boxed.mass_beyond, 0.0);
}

#[test]
fn bad_gaussians_are_errors_not_nans() {
    let not_pd = Gaussian::new(&[0.0, 0.0], &[1.0, 2.0, 2.0, 1.0]);
    match not_pd {
        Err(IntegrateError::NotPositiveDefinite {
            smallest_eigenvalue,
        }) => assert!((smallest_eigenvalue + 1.0).abs() < 1e-9),
        other => panic!("{other:?}"),
    }
    assert!(matches!(
        Gaussian::new(&[0.0, 0.0], &[1.0, 0.0, 0.0, 0.0]),
        Err(IntegrateError::NotPositiveDefinite { .. })
    ));
    assert!(matches!(
        Gaussian::new(&[0.0, f64::NAN], &[1.0, 0.0, 0.0, 1.0]),
        Err(IntegrateError::BadDensity(_))
    ));
    assert!(matches!(
        Gaussian::new(&[0.0, 0.0], &[1.0, 0.5, 0.4, 1.0]),
        Err(IntegrateError::BadDensity(_))
    ));
    assert!(matches!(
        Gaussian::new(&[0.0, 0.0], &[1.0, 0.0, 0.0]),
        Err(IntegrateError::BadDensity(_))
    ));
    // Standard deviations whose squares overflow or vanish are named as such, not as a
    // covariance the user never wrote.
    for sigma in [1e300, 1e-300] {
        match Gaussian::diagonal(&[0.0, 0.0], &[1.0, sigma]) {
            Err(IntegrateError::BadDensity(m)) => {
                assert!(
                    m.contains("standard deviation 1") && m.contains("variance"),
                    "{m}"
                )
            }
            other => panic!("{sigma}: {other:?}"),
        }
    }
}

#[test]
fn densities_that_do_not_fit_are_errors_not_nans() {
    let task = Ellipsoid::standard(2).unwrap();
    let model = model(&task, &lattice::circle(8).unwrap(), schedule(0.5, 2.0));
    let predictor = model.predictor();
    let g3 = Density::Gaussian(Gaussian::diagonal(&[0.0; 3], &[1.0; 3]).unwrap());
    assert!(matches!(
        integrate(&predictor, &g3, &IntegrationParams::default()),
        Err(IntegrateError::WrongDims {
            database: 2,
            density: 3
        })
    ));
    let g2 = Density::Gaussian(Gaussian::diagonal(&[0.0; 2], &[1.0; 2]).unwrap());
    for samples in [0, usize::MAX] {
        let params = IntegrationParams {
            samples,
            ..Default::default()
        };
        assert!(matches!(
            integrate(&predictor, &g2, &params),
            Err(IntegrateError::TooManySamples { .. })
        ));
    }
    let flat_box = Density::UniformBox {
        lower: vec![0.0, 1.0],
        upper: vec![1.0, 1.0],
    };
    assert!(matches!(
        integrate(&predictor, &flat_box, &IntegrationParams::default()),
        Err(IntegrateError::BadDensity(_))
    ));
    let good_box = Density::UniformBox {
        lower: vec![0.0, 0.0],
        upper: vec![1.0, 1.0],
    };
    let directional = IntegrationParams {
        estimator: Estimator::Directional,
        ..Default::default()
    };
    assert_eq!(
        integrate(&predictor, &good_box, &directional),
        Err(IntegrateError::DirectionalNeedsGaussian)
    );
    let ragged = Density::Empirical {
        dims: 2,
        samples: vec![0.0, 1.0, 2.0],
    };
    assert!(matches!(
        integrate(&predictor, &ragged, &IntegrationParams::default()),
        Err(IntegrateError::BadDensity(_))
    ));
}
