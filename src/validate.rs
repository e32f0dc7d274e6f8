//! Validation against the real subtask, as in the paper's section 7: draw random perturbations
//! from a zero-mean normal distribution, simulate each for real, and compare with the database's
//! predictions: a confusion matrix per verdict, the accuracy of the predicted output error, and
//! the histogram of the signed distance to the conservative boundary per class (negative
//! inside, as in the paper).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::Serialize;

use crate::db::Database;
use crate::predict::{Predictor, Status, Verdict};
use crate::progress::Progress;
use crate::subtask::{Subtask, SubtaskError};

/// The knobs of a validation run.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidateParams {
    /// Number of perturbations (the paper: 4000).
    pub perturbations: usize,
    /// Standard deviation per error coordinate, physical units (metres, radians); with
    /// `uniform`, the semi-axes of the ellipsoid the perturbations fill.
    pub sigma: Vec<f64>,
    /// Draw the perturbations uniformly in the ellipsoid of semi-axes `sigma` (for example the
    /// sampled ball: D in every scaled coordinate) instead of from the normal distribution: a
    /// check of the whole database, no density favoured.
    pub uniform: bool,
    /// Seed of the perturbations.
    pub seed: u64,
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// A file of simulated ground truth to reuse (read when it holds these perturbations of
    /// this subtask, else simulated and written): the outcome of a perturbation does not depend
    /// on the database, so databases of one subtask (e.g. the rounds of a refinement) can be
    /// compared on the same held-out perturbations without simulating them again.
    pub truth: Option<std::path::PathBuf>,
    /// The boundary verdict reads the corners at `r sum(w)^corner_exponent` (0: at `r`, the
    /// default; for measuring the rule, see [`Predictor::boundary_at_corner_exponent`]).
    pub corner_exponent: f64,
}

/// Draws `n` perturbations of standard deviations `sigma` (physical units) with `seed`: a prefix
/// of a longer draw with the same seed, so a training set of n simulations is the first n of a
/// larger one.
pub fn perturbations(sigma: &[f64], seed: u64, n: usize) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            sigma
                .iter()
                .map(|s| s * rng.sample::<f64, _>(StandardNormal))
                .collect()
        })
        .collect()
}

/// Draws `n` perturbations uniformly in the ellipsoid of semi-axes `semi_axes` (physical
/// units) with `seed`: a direction uniform on the sphere, a radius of `U^(1/K)`.
pub fn uniform_perturbations(semi_axes: &[f64], seed: u64, n: usize) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let k = semi_axes.len() as f64;
    (0..n)
        .map(|_| {
            let v: Vec<f64> = semi_axes
                .iter()
                .map(|_| rng.sample::<f64, _>(StandardNormal))
                .collect();
            let norm = v
                .iter()
                .map(|x| x * x)
                .sum::<f64>()
                .sqrt()
                .max(f64::MIN_POSITIVE);
            let radius = rng.gen::<f64>().powf(1.0 / k);
            v.iter()
                .zip(semi_axes)
                .map(|(x, a)| x / norm * radius * a)
                .collect()
        })
        .collect()
}

/// The ground truth of a validation run, as cached by [`ValidateParams::truth`].
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
struct Truth {
    subtask: String,
    subtask_parameters: serde_json::Value,
    sigma: Vec<f64>,
    /// Uniform perturbations, not normal ones.
    #[serde(default)]
    uniform: bool,
    seed: u64,
    /// (subtask success, flags) per perturbation.
    outcomes: Vec<(bool, u32)>,
    /// The simulated output error per perturbation.
    outputs: Vec<Vec<f64>>,
}

/// One perturbation, simulated and predicted.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Perturbation {
    /// The input error, physical units.
    pub error: Vec<f64>,
    /// The simulated verdict.
    pub success: bool,
    /// The simulated status flags.
    pub flags: u32,
    /// The default (cautious) verdict.
    pub predicted_cautious: bool,
    /// The unbiased boundary verdict.
    pub predicted_boundary: bool,
    /// The paper's conservative polyhedral verdict.
    pub predicted_conservative: bool,
    /// The indicator at the corner radius, thresholded (false beyond D).
    pub predicted_interpolated: bool,
    /// The optimistic verdict.
    pub predicted_optimistic: bool,
    /// The smooth verdict.
    pub predicted_smooth: bool,
    /// Whether the error lies beyond the sampled radius D (prediction "unknown").
    pub beyond: bool,
    /// Signed distance to the estimated (conservative) boundary along the error's direction,
    /// `r - r*(u)`, scaled lattice units: negative inside.
    pub distance_lattice_units: f64,
}

impl Perturbation {
    /// The prediction of `verdict`.
    pub fn predicted(&self, verdict: Verdict) -> bool {
        match verdict {
            Verdict::Cautious => self.predicted_cautious,
            Verdict::Boundary => self.predicted_boundary,
            Verdict::Conservative => self.predicted_conservative,
            Verdict::Interpolated => self.predicted_interpolated,
            Verdict::Optimistic => self.predicted_optimistic,
            Verdict::Smooth => self.predicted_smooth,
        }
    }
}

/// How close the predicted output error comes to the simulated one, over the true successes
/// inside the sampled region whose corner radius is within D (where both readings interpolate):
/// the root mean square of the error per output coordinate, each coordinate normalised by the
/// root mean square of its simulated values, so 0 is exact and 1 as large as the outputs.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct OutputAccuracy {
    /// `e_y` read at the corner radius `R = r sum(w)` (what predictions do).
    pub relative_rmse_at_corner_radius: f64,
    /// `e_y` read at the error's own radius `r`.
    pub relative_rmse_at_own_radius: f64,
    /// Perturbations compared.
    pub compared: usize,
}

/// A confusion matrix.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize)]
pub struct Confusion {
    /// Predicted success, simulated success.
    pub true_positive: usize,
    /// Predicted success, simulated failure: the critical error.
    pub false_positive: usize,
    /// Predicted failure, simulated failure.
    pub true_negative: usize,
    /// Predicted failure, simulated success: a too strict region.
    pub false_negative: usize,
}

impl Confusion {
    fn add(&mut self, predicted: bool, actual: bool) {
        match (predicted, actual) {
            (true, true) => self.true_positive += 1,
            (true, false) => self.false_positive += 1,
            (false, false) => self.true_negative += 1,
            (false, true) => self.false_negative += 1,
        }
    }

    /// Total count.
    pub fn total(&self) -> usize {
        self.true_positive + self.false_positive + self.true_negative + self.false_negative
    }

    /// Share of correct predictions among all.
    pub fn accuracy(&self) -> f64 {
        (self.true_positive + self.true_negative) as f64 / self.total().max(1) as f64
    }

    /// A count as a share of all perturbations.
    pub fn share(&self, count: usize) -> f64 {
        count as f64 / self.total().max(1) as f64
    }

    /// False positives among the true failures.
    pub fn false_positive_rate(&self) -> f64 {
        let failures = self.false_positive + self.true_negative;
        if failures == 0 {
            0.0
        } else {
            self.false_positive as f64 / failures as f64
        }
    }

    /// False negatives among the true successes (the paper's "successful perturbations
    /// predicted as failures").
    pub fn false_negative_rate(&self) -> f64 {
        let successes = self.true_positive + self.false_negative;
        if successes == 0 {
            0.0
        } else {
            self.false_negative as f64 / successes as f64
        }
    }

    /// The figures for a report.
    pub fn summary(&self) -> serde_json::Value {
        serde_json::json!({
            "counts": self,
            "true_positive_share": self.share(self.true_positive),
            "false_positive_share": self.share(self.false_positive),
            "true_negative_share": self.share(self.true_negative),
            "false_negative_share": self.share(self.false_negative),
            "accuracy": self.accuracy(),
            "false_positive_rate_among_failures": self.false_positive_rate(),
            "false_negative_rate_among_successes": self.false_negative_rate(),
        })
    }
}

/// The classes of the histogram, in the order of [`Histogram::counts`].
pub const CLASSES: [&str; 4] = [
    "true positive",
    "false positive",
    "true negative",
    "false negative",
];

/// Counts of signed boundary distances per class (conservative verdict).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Histogram {
    /// Bin edges, scaled lattice units (bins + 1 values).
    pub edges: Vec<f64>,
    /// Per class (see [`CLASSES`]), the count in each bin.
    pub counts: [Vec<usize>; 4],
}

/// A finished validation.
#[derive(Debug, Clone, Serialize)]
pub struct Validation {
    /// The subtask validated.
    pub subtask: String,
    /// Directions of the database.
    pub directions: usize,
    /// Standard deviations, physical units.
    pub sigma: Vec<f64>,
    /// Seed.
    pub seed: u64,
    /// Every perturbation.
    pub perturbations: Vec<Perturbation>,
    /// Confusion matrix of the default (cautious) verdict.
    pub cautious: Confusion,
    /// Confusion matrix of the unbiased boundary verdict.
    pub boundary: Confusion,
    /// Confusion matrix of the conservative verdict (the paper's figures).
    pub conservative: Confusion,
    /// Confusion matrix of the interpolated verdict (the indicator at the corner radius).
    pub interpolated: Confusion,
    /// Confusion matrix of the optimistic verdict.
    pub optimistic: Confusion,
    /// Confusion matrix of the smooth verdict.
    pub smooth: Confusion,
    /// The accuracy of the predicted output error (`None` when the ground truth was read from
    /// a file without outputs).
    pub outputs: Option<OutputAccuracy>,
    /// Perturbations beyond the sampled radius (predicted failures).
    pub beyond: usize,
    /// Histogram of the signed distance per class (conservative verdict).
    pub histogram: Histogram,
    /// Wall time of the simulations, s.
    pub simulation_seconds: f64,
}

/// Why a validation could not run.
#[derive(Debug, thiserror::Error)]
pub enum ValidateError {
    /// Bad parameters.
    #[error("{0}")]
    BadParams(String),
    /// The subtask failed.
    #[error("simulating perturbation {index}: {cause}")]
    Simulation {
        /// Which perturbation.
        index: usize,
        /// The cause (named so that it is printed once: a source would be printed again).
        cause: SubtaskError,
    },
    /// Prediction failed.
    #[error(transparent)]
    Predict(#[from] crate::predict::PredictError),
}

/// Validates `db` against `subtask` (which must be the one it was built with).
pub fn validate(
    db: &Database,
    subtask: &dyn Subtask,
    params: &ValidateParams,
) -> Result<Validation, ValidateError> {
    check_params(db, subtask, params)?;
    let errors = if params.uniform {
        uniform_perturbations(&params.sigma, params.seed, params.perturbations)
    } else {
        perturbations(&params.sigma, params.seed, params.perturbations)
    };
    let started = std::time::Instant::now();
    let (truths, outputs) = ground_truth(subtask, params, &errors)?;
    let simulation_seconds = started.elapsed().as_secs_f64();
    let base = Predictor::new(db);
    let model = base
        .fit_smooth()
        .map_err(|e| ValidateError::BadParams(format!("the smooth boundary: {e}")))?;
    let predictor = base.with_smooth(&model);
    let mut perturbations = Vec::with_capacity(errors.len());
    let mut confusions = [Confusion::default(); Verdict::ALL.len()];
    let mut beyond = 0;
    let mut outputs_seen = OutputErrors::new(db.output_dims());
    for ((error, (success, flags)), output) in errors.into_iter().zip(truths).zip(&outputs) {
        let (p, e_y) = predictor.predict(&error)?;
        let is_beyond = p.status == Status::Unknown;
        beyond += is_beyond as usize;
        let boundary = if params.corner_exponent == 0.0 {
            p.verdict(Verdict::Boundary)
        } else {
            base.boundary_at_corner_exponent(&error, params.corner_exponent)?
        };
        let predicted = |v: Verdict| {
            if v == Verdict::Boundary {
                boundary
            } else {
                p.verdict(v)
            }
        };
        for (c, v) in confusions.iter_mut().zip(Verdict::ALL) {
            c.add(predicted(v), success);
        }
        if success && !is_beyond && !p.e_y_extrapolated && output.len() == e_y.len() {
            outputs_seen.add(&e_y, &base.e_y_at_own_radius(&error)?, output);
        }
        perturbations.push(Perturbation {
            error,
            success,
            flags,
            predicted_cautious: predicted(Verdict::Cautious),
            predicted_boundary: predicted(Verdict::Boundary),
            predicted_conservative: predicted(Verdict::Conservative),
            predicted_interpolated: predicted(Verdict::Interpolated),
            predicted_optimistic: predicted(Verdict::Optimistic),
            predicted_smooth: predicted(Verdict::Smooth),
            beyond: is_beyond,
            distance_lattice_units: -p.conservative_margin_lattice_units(),
        });
    }
    let histogram = histogram(&perturbations, 40);
    let [cautious, boundary, conservative, interpolated, optimistic, smooth] = confusions;
    Ok(Validation {
        subtask: subtask.name().to_string(),
        directions: db.direction_count(),
        sigma: params.sigma.clone(),
        seed: params.seed,
        perturbations,
        cautious,
        boundary,
        conservative,
        interpolated,
        optimistic,
        smooth,
        outputs: outputs_seen.accuracy(),
        beyond,
        histogram,
        simulation_seconds,
    })
}

/// Refuses a subtask of another dimension, unusable standard deviations or perturbation
/// counts.
fn check_params(
    db: &Database,
    subtask: &dyn Subtask,
    params: &ValidateParams,
) -> Result<(), ValidateError> {
    let k = db.dims();
    if subtask.error_dims() != k {
        return Err(ValidateError::BadParams(format!(
            "the subtask has {} error coordinates, the database {k}",
            subtask.error_dims()
        )));
    }
    if params.sigma.len() != k || params.sigma.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
        return Err(ValidateError::BadParams(format!(
            "need {k} positive standard deviations (one per error coordinate), got {:?}",
            params.sigma
        )));
    }
    if params.perturbations == 0 || params.perturbations > 10_000_000 {
        return Err(ValidateError::BadParams(format!(
            "{} perturbations requested; 1 to 10 000 000 are supported",
            params.perturbations
        )));
    }
    Ok(())
}

/// Ground truth per perturbation: (success, flags) and the simulated output, from the cache
/// file when it holds these perturbations of this subtask, else simulated (and cached).
type Outcomes = (Vec<(bool, u32)>, Vec<Vec<f64>>);

fn ground_truth(
    subtask: &dyn Subtask,
    params: &ValidateParams,
    errors: &[Vec<f64>],
) -> Result<Outcomes, ValidateError> {
    let cached = params.truth.as_ref().and_then(|path| {
        let text = crate::input::read_text(path).ok()?;
        let t: Truth = serde_json::from_str(&text).ok()?;
        (t.subtask == subtask.name()
            && t.subtask_parameters == subtask.parameters()
            && t.sigma == params.sigma
            && t.uniform == params.uniform
            && t.seed == params.seed
            && t.outcomes.len() == params.perturbations
            && t.outputs.len() == params.perturbations)
            .then_some((t.outcomes, t.outputs))
    });
    if let Some(cached) = cached {
        return Ok(cached);
    }
    let bar = Progress::new(
        "validate",
        "simulations",
        errors.len() as u64,
        0,
        params.progress,
    );
    let simulated = simulate_all(subtask, errors, &bar)?;
    bar.finish();
    let truths: Vec<(bool, u32)> = simulated.iter().map(|(s, f, _)| (*s, *f)).collect();
    let outputs: Vec<Vec<f64>> = simulated.into_iter().map(|(_, _, y)| y).collect();
    if let Some(path) = &params.truth {
        let t = Truth {
            subtask: subtask.name().to_string(),
            subtask_parameters: subtask.parameters(),
            sigma: params.sigma.clone(),
            uniform: params.uniform,
            seed: params.seed,
            outcomes: truths.clone(),
            outputs: outputs.clone(),
        };
        let bytes = serde_json::to_vec(&t).map_err(|e| ValidateError::BadParams(e.to_string()))?;
        crate::db::write_bytes_atomic(path, &bytes)
            .map_err(|e| ValidateError::BadParams(format!("writing the ground truth: {e}")))?;
    }
    Ok((truths, outputs))
}

/// Sums of squares of the predicted outputs' errors (read at the corner radius and at the own
/// radius) and of the simulated outputs, per output coordinate.
struct OutputErrors {
    corner: Vec<f64>,
    own: Vec<f64>,
    simulated: Vec<f64>,
    compared: usize,
}

impl OutputErrors {
    fn new(m: usize) -> OutputErrors {
        OutputErrors {
            corner: vec![0.0; m],
            own: vec![0.0; m],
            simulated: vec![0.0; m],
            compared: 0,
        }
    }

    fn add(&mut self, at_corner: &[f64], at_own: &[f64], simulated: &[f64]) {
        for i in 0..simulated.len() {
            self.corner[i] += (at_corner[i] - simulated[i]).powi(2);
            self.own[i] += (at_own[i] - simulated[i]).powi(2);
            self.simulated[i] += simulated[i].powi(2);
        }
        self.compared += 1;
    }

    fn accuracy(&self) -> Option<OutputAccuracy> {
        let relative = |errors: &[f64]| {
            let per_axis: Vec<f64> = errors
                .iter()
                .zip(&self.simulated)
                .filter(|(_, t)| **t > 0.0)
                .map(|(e, t)| e / t)
                .collect();
            (per_axis.iter().sum::<f64>() / per_axis.len().max(1) as f64).sqrt()
        };
        (self.compared > 0).then(|| OutputAccuracy {
            relative_rmse_at_corner_radius: relative(&self.corner),
            relative_rmse_at_own_radius: relative(&self.own),
            compared: self.compared,
        })
    }
}

/// Simulates every perturbation on the rayon pool.
fn simulate_all(
    subtask: &dyn Subtask,
    errors: &[Vec<f64>],
    bar: &Progress,
) -> Result<Vec<(bool, u32, Vec<f64>)>, ValidateError> {
    errors
        .par_iter()
        .enumerate()
        .map(|(index, e)| {
            let o = subtask
                .simulate(e)
                .map_err(|source| ValidateError::Simulation {
                    index,
                    cause: source,
                })?;
            bar.inc(1);
            Ok((o.success(), o.flags.0, o.output))
        })
        .collect()
}

/// The class index of a perturbation under the conservative verdict.
pub fn class(p: &Perturbation) -> usize {
    match (p.predicted_conservative, p.success) {
        (true, true) => 0,
        (true, false) => 1,
        (false, false) => 2,
        (false, true) => 3,
    }
}

fn histogram(perturbations: &[Perturbation], bins: usize) -> Histogram {
    let finite: Vec<f64> = perturbations
        .iter()
        .map(|p| p.distance_lattice_units)
        .filter(|d| d.is_finite())
        .collect();
    let lo = finite.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = finite.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let (lo, hi) = if lo.is_finite() && hi > lo {
        (lo, hi)
    } else {
        (-1.0, 1.0)
    };
    let width = (hi - lo) / bins as f64;
    let edges = (0..=bins).map(|i| lo + i as f64 * width).collect();
    let mut counts: [Vec<usize>; 4] = std::array::from_fn(|_| vec![0; bins]);
    for p in perturbations {
        let d = p.distance_lattice_units;
        if !d.is_finite() {
            continue;
        }
        let bin = (((d - lo) / width) as usize).min(bins - 1);
        counts[class(p)][bin] += 1;
    }
    Histogram { edges, counts }
}
