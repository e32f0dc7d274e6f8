//! What a success probability to a standard error of 0.001 costs, in units of one in-process
//! prediction of the same run: in process (the smooth model fitted once beforehand, as a
//! daemon keeps it) and through the daemon (one request carrying the standard error asked).

use std::time::Instant;

use anyhow::Result;
use latticedb::db::Database;
use latticedb::integrate::{self, Density, Gaussian, IntegrationParams, Verdict};
use latticedb::predict::Predictor;
use latticedb_ipc_types as wire;
use serde_json::{json, Value};

/// The standard error asked for.
const STANDARD_ERROR: f64 = 0.001;

/// Rounds of the three timings; the medians are reported.
const RUNS: usize = 7;

/// The cost of a probability to [`STANDARD_ERROR`] for a centred Gaussian of 0.3 D per axis
/// (the density of the estimators' rates), smooth verdict, beside the time of one in-process
/// prediction measured in the same run.
pub fn cost(db: &Database, client: &latticedb_client::Client) -> Result<Value> {
    let predictor = Predictor::new(db);
    let model = predictor.fit_smooth()?;
    let predictor = predictor.with_smooth(&model);
    let k = db.dims();
    let sigma = super::probability::centred_sigma(db);
    let density = Density::Gaussian(Gaussian::diagonal(&vec![0.0; k], &sigma)?);
    let params = IntegrationParams {
        samples: integrate::FIRST_SAMPLES,
        verdict: Verdict::Smooth,
        ..Default::default()
    };
    // Rounds alternate a pass of predictions, a run in process and one through the daemon, so
    // that the ratios compare times of the same moments of a drifting host.
    let request = served_request(&sigma)?;
    let (mut prediction, mut local, mut served) = (Vec::new(), Vec::new(), Vec::new());
    let (mut local_ratio, mut served_ratio) = (Vec::new(), Vec::new());
    let (mut answer, mut served_answer) = (None, None);
    for _ in 0..RUNS {
        let p = prediction_seconds(db)?;
        let (l, a) = in_process(&predictor, &density, &params)?;
        let (d, b) = through_daemon(client, &request)?;
        (answer, served_answer) = (Some(a), Some(b));
        prediction.push(p);
        local.push(l);
        served.push(d);
        local_ratio.push(l / p);
        served_ratio.push(d / p);
    }
    let (answer, served_answer) = (
        answer.expect("at least one run"),
        served_answer.expect("at least one run"),
    );
    let (local_s, served_s, prediction_s) = (median(&local), median(&served), median(&prediction));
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
            "in_predictions": median(&local_ratio),
        },
        "daemon": {
            "elapsed_s": served_s,
            "elapsed_s_runs": served,
            "directions": served_answer.samples,
            "probability": served_answer.probability,
            "standard_error": served_answer.standard_error,
            "in_predictions": median(&served_ratio),
        },
    }))
}

/// One timed precision run in process, and its answer.
fn in_process(
    predictor: &Predictor<'_>,
    density: &Density,
    params: &IntegrationParams,
) -> Result<(f64, integrate::Integral)> {
    let started = Instant::now();
    let answer = integrate::integrate_to(predictor, density, params, STANDARD_ERROR)?;
    Ok((started.elapsed().as_secs_f64(), answer))
}

/// The daemon's request: the centred Gaussian, smooth (the client's default), to
/// [`STANDARD_ERROR`] from the same first directions as in process
/// (`ProbabilityRequest.standard_error`: the daemon grows them itself).
fn served_request(sigma: &[f64]) -> Result<wire::ProbabilityRequest> {
    let covariance = super::probability::diagonal_covariance(sigma);
    Ok(latticedb_client::gaussian_to(
        &vec![0.0; sigma.len()],
        &covariance,
        STANDARD_ERROR,
    )?)
}

/// One timed precision run through the daemon (one request, which the daemon answers to the
/// standard error asked), and its answer.
fn through_daemon(
    client: &latticedb_client::Client,
    request: &wire::ProbabilityRequest,
) -> Result<(f64, latticedb_client::Probability)> {
    let started = Instant::now();
    let r = client.success_probability(request)?;
    anyhow::ensure!(
        r.standard_error <= STANDARD_ERROR,
        "the daemon answered a standard error of {} where {STANDARD_ERROR} was asked",
        r.standard_error
    );
    Ok((started.elapsed().as_secs_f64(), r))
}

/// Seconds per in-process 6D prediction (default verdict, one thread, one `predict_into` per
/// error, as the batch table's single calls): the median of 5 passes over the 4096 random
/// errors of the batch rates.
fn prediction_seconds(db: &Database) -> Result<f64> {
    let errors = crate::setup::random_errors(db, 4096, 7);
    let plain = Predictor::new(db);
    let mut e_y = vec![0.0; db.output_dims()];
    let mut passes = Vec::new();
    for _ in 0..5 {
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
