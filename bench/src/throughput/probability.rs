//! Interpolant evaluations per second of both success-probability estimators, in process.

use std::time::Instant;

use anyhow::Result;
use latticedb::db::Database;
use latticedb::integrate::{self, Density, Estimator, Gaussian, IntegrationParams};
use latticedb::predict::{Predictor, Verdict};
use serde_json::{json, Value};

/// Timed runs of each success-probability estimate; the median is reported.
const PROBABILITY_RUNS: usize = 5;

/// The estimates timed, by their name in the report. The corner interpolation (`boundary`)
/// measures the interpolant itself; `smooth`, the default of probabilities, adds the smooth
/// model's kernel sums.
const ESTIMATES: [(&str, Estimator, Verdict); 4] = [
    ("qmc", Estimator::QuasiMonteCarlo, Verdict::Boundary),
    ("directional", Estimator::Directional, Verdict::Boundary),
    ("qmc_smooth", Estimator::QuasiMonteCarlo, Verdict::Smooth),
    (
        "directional_smooth",
        Estimator::Directional,
        Verdict::Smooth,
    ),
];

/// The samples of an estimate: QMC points, or directions.
fn samples(estimator: Estimator, quick: bool) -> usize {
    match (estimator, quick) {
        (Estimator::QuasiMonteCarlo, true) => 1 << 16,
        (Estimator::QuasiMonteCarlo, false) => 1 << 20,
        (Estimator::Directional, true) => 1 << 10,
        (Estimator::Directional, false) => 1 << 13,
    }
}

/// Every estimate's rates, for a Gaussian that keeps most of its mass inside the sampled
/// region (centred: the directional estimator's rays are in closed form, one evaluation
/// each); the rate per core divides by the `threads` the estimators run on.
pub fn rates(db: &Database, quick: bool, threads: usize) -> Result<Value> {
    let plain = Predictor::new(db);
    // Fitted once beforehand, as a daemon keeps it: the rates are of evaluations, not of fits.
    let model = plain.fit_smooth()?;
    let with_model = plain.with_smooth(&model);
    let density = centred_gaussian(db)?;
    let mut out = serde_json::Map::new();
    for (name, estimator, verdict) in ESTIMATES {
        let params = IntegrationParams {
            samples: samples(estimator, quick),
            estimator,
            verdict,
            ..Default::default()
        };
        let predictor = if verdict == Verdict::Smooth {
            &with_model
        } else {
            &plain
        };
        out.insert(name.into(), timed(predictor, &density, &params, threads)?);
    }
    Ok(Value::Object(out))
}

/// A Gaussian at the origin with 0.3 D per axis (in each axis's units), independent axes.
fn centred_gaussian(db: &Database) -> Result<Density> {
    let cov = diagonal_covariance(&centred_sigma(db));
    Ok(Density::Gaussian(Gaussian::new(
        &vec![0.0; db.dims()],
        &cov,
    )?))
}

/// The standard deviations of the bench's Gaussian: 0.3 D per axis, in each axis's units.
pub(super) fn centred_sigma(db: &Database) -> Vec<f64> {
    db.scales()
        .iter()
        .map(|s| 0.3 * db.max_radius() * s)
        .collect()
}

/// The K x K covariance (row-major) of independent axes with standard deviations `sigma`.
pub(super) fn diagonal_covariance(sigma: &[f64]) -> Vec<f64> {
    let k = sigma.len();
    (0..k * k)
        .map(|ij| {
            if ij / k == ij % k {
                sigma[ij / k].powi(2)
            } else {
                0.0
            }
        })
        .collect()
}

/// One estimate warmed up on at most 4096 samples, then timed [`PROBABILITY_RUNS`] times: the
/// median run, because one run of the boundary verdict is short enough for a host's hiccup to
/// halve its rate.
fn timed(
    predictor: &Predictor<'_>,
    density: &Density,
    params: &IntegrationParams,
    threads: usize,
) -> Result<Value> {
    integrate::integrate(
        predictor,
        density,
        &IntegrationParams {
            samples: params.samples.min(4096),
            ..*params
        },
    )?;
    let mut runs = Vec::with_capacity(PROBABILITY_RUNS);
    let mut r = None;
    for _ in 0..PROBABILITY_RUNS {
        let started = Instant::now();
        r = Some(integrate::integrate(predictor, density, params)?);
        runs.push(started.elapsed().as_secs_f64());
    }
    let r = r.expect("at least one run");
    runs.sort_by(f64::total_cmp);
    let s = runs[runs.len() / 2];
    Ok(json!({
        "samples": r.samples,
        "evaluations": r.evaluations,
        "elapsed_s": s,
        "elapsed_s_runs": runs,
        "evaluations_per_s": r.evaluations as f64 / s,
        "evaluations_per_s_per_core": r.evaluations as f64 / s / threads as f64,
        "probability": r.probability,
        "standard_error": r.standard_error,
    }))
}
