//! What a success probability to a standard error of 0.001 costs, in units of one in-process
//! prediction of the same run: in process (the smooth model fitted once beforehand, as a
//! daemon keeps it) and through the daemon (asked again with more directions until precise).

use std::time::Instant;

use anyhow::Result;
use latticedb::db::Database;
use latticedb::integrate::{self, Density, Gaussian, IntegrationParams, Verdict};
use latticedb::predict::Predictor;
use latticedb_ipc_types as wire;
use serde_json::{json, Value};

/// The standard error asked for.
const STANDARD_ERROR: f64 = 0.001;

/// Timed runs of each way; the median is reported.
const RUNS: usize = 5;

/// The cost of a probability to [`STANDARD_ERROR`] for a centred Gaussian of 0.3 D per axis
/// (the density of the estimators' rates), smooth verdict, beside the time of one in-process
/// prediction measured in the same run.
pub fn cost(db: &Database, client: &latticedb_client::Client) -> Result<Value> {
    let predictor = Predictor::new(db);
    let model = predictor.fit_smooth()?;
    let predictor = predictor.with_smooth(&model);
    let k = db.dims();
    let sigma: Vec<f64> = db
        .scales()
        .iter()
        .map(|s| 0.3 * db.max_radius() * s)
        .collect();
    let density = Density::Gaussian(Gaussian::diagonal(&vec![0.0; k], &sigma)?);
    let params = IntegrationParams {
        samples: integrate::FIRST_SAMPLES,
        verdict: Verdict::Smooth,
        ..Default::default()
    };
    let prediction_s = prediction_seconds(db)?;
    let (local, answer) = in_process(&predictor, &density, &params)?;
    let (served, served_answer) = through_daemon(client, k, &sigma, params.samples)?;
    let (local_s, served_s) = (median(&local), median(&served));
    Ok(json!({
        "standard_error_asked": STANDARD_ERROR,
        "verdict": "smooth",
        "sigma_per_axis_in_d": 0.3,
        "in_process_prediction_ns": prediction_s * 1e9,
        "in_process": {
            "elapsed_s": local_s,
            "elapsed_s_runs": local,
            "directions": answer.samples,
            "probability": answer.probability,
            "standard_error": answer.standard_error,
            "in_predictions": local_s / prediction_s,
        },
        "daemon": {
            "elapsed_s": served_s,
            "elapsed_s_runs": served,
            "directions": served_answer.samples,
            "probability": served_answer.probability,
            "standard_error": served_answer.standard_error,
            "in_predictions": served_s / prediction_s,
        },
    }))
}

/// [`RUNS`] timed runs of the precision run in process, and the last answer.
fn in_process(
    predictor: &Predictor<'_>,
    density: &Density,
    params: &IntegrationParams,
) -> Result<(Vec<f64>, integrate::Integral)> {
    let mut runs = Vec::new();
    let mut answer = None;
    for _ in 0..RUNS {
        let started = Instant::now();
        answer = Some(integrate::integrate_to(
            predictor,
            density,
            params,
            STANDARD_ERROR,
        )?);
        runs.push(started.elapsed().as_secs_f64());
    }
    Ok((runs, answer.expect("at least one run")))
}

/// [`RUNS`] timed runs through the daemon: the directional estimator asked again with more
/// directions until precise, and the last answer.
fn through_daemon(
    client: &latticedb_client::Client,
    k: usize,
    sigma: &[f64],
    first: usize,
) -> Result<(Vec<f64>, latticedb_client::Probability)> {
    let covariance: Vec<f64> = (0..k * k)
        .map(|ij| {
            if ij / k == ij % k {
                sigma[ij / k].powi(2)
            } else {
                0.0
            }
        })
        .collect();
    let mut request = latticedb_client::gaussian(&vec![0.0; k], &covariance, first as u64)?;
    request.estimator = wire::estimator::DIRECTIONAL;
    request.verdict = wire::verdict::SMOOTH;
    let mut runs = Vec::new();
    let mut answer = None;
    for _ in 0..RUNS {
        let started = Instant::now();
        let mut asked = request;
        let r = loop {
            let r = client.success_probability(&asked)?;
            if r.standard_error <= STANDARD_ERROR {
                break r;
            }
            asked.samples =
                integrate::next_samples(asked.samples as usize, r.standard_error, STANDARD_ERROR)?
                    as u64;
        };
        runs.push(started.elapsed().as_secs_f64());
        answer = Some(r);
    }
    Ok((runs, answer.expect("at least one run")))
}

/// Seconds per in-process 6D prediction (default verdict, one thread, one `predict_into` per
/// error, as the batch table's single calls): the median of 50 passes over the 4096 random
/// errors of the batch rates.
fn prediction_seconds(db: &Database) -> Result<f64> {
    let errors = crate::setup::random_errors(db, 4096, 7);
    let plain = Predictor::new(db);
    let mut e_y = vec![0.0; db.output_dims()];
    let mut passes = Vec::new();
    for _ in 0..50 {
        let started = Instant::now();
        for e in &errors {
            std::hint::black_box(plain.predict_into(e, &mut e_y)?);
        }
        passes.push(started.elapsed().as_secs_f64() / errors.len() as f64);
    }
    Ok(median(&passes))
}

fn median(v: &[f64]) -> f64 {
    let mut sorted = v.to_vec();
    sorted.sort_by(f64::total_cmp);
    sorted[sorted.len() / 2]
}
