//! Success probability (paper eq. 5): `s = integral of rho(e_x) 1[outcome(e_x) in S_Y] de_x`,
//! evaluated through the database's interpolant for a user's error density `rho`.
//!
//! Densities ([`Density`]), all in physical units: a Gaussian (mean and full covariance), a
//! uniform box, or an empirical set of error samples (e.g. measured pose errors of a vision
//! system). Success is judged by a [`Predictor`] (optionally built with a user's criterion, see
//! [`crate::criterion`]) with any of its verdicts ([`Verdict`]; the default is the unbiased
//! [`crate::predict::DEFAULT_PROBABILITY_VERDICT`]). Every estimate also reports the probability under the
//! conservative and the optimistic verdicts, the bracket the representation allows: the
//! estimator's standard error says how precisely the interpolant was integrated, the bracket
//! how far the interpolant itself can be from the truth.
//!
//! Estimators ([`Estimator`]):
//! - Quasi-Monte Carlo: Owen-scrambled Sobol points (the `sobol_burley` crate) mapped through the
//!   density. The standard error comes from independent scramblings (at least
//!   [`MIN_REPLICATES`], each of at most 2^16 points), the textbook randomised-QMC estimate.
//! - Directional (Gaussians only): in whitened coordinates `e_x = mean + L z`, `|z|^2` is
//!   chi-square with K degrees of freedom independently of the direction `z / |z|`. For each
//!   (scrambled Sobol) direction the ray is marched in steps of a quarter radial step `epsilon`
//!   and every change of any verdict is bisected; the chi-square mass of the successful
//!   stretches is that direction's probability. Consecutive evaluations along a ray start their
//!   cell search at the previous one's cell, so most cost one solve. This integrates the radial part exactly, so its standard error
//!   is far smaller per evaluation than QMC's when the boundary is smooth.
//!
//! Inputs beyond the sampled radius D are never counted as successes: their probability mass is
//! reported separately as `mass_beyond`, so a user sees when the database does not cover their
//! density.

use rayon::prelude::*;
use sobol_burley::parts::{self, Int4};
use statrs::distribution::{ChiSquared, ContinuousCDF};
use wide::f64x2;

use crate::cells::GROUP;
use crate::lattice::MAX_DIMS;
pub use crate::predict::Verdict;
use crate::predict::{PredictError, Predictor, Verdicts};

/// Every randomised-QMC estimate uses at least this many independent scramblings, so that its
/// standard error is itself estimated from a reasonable number of replicates.
pub const MIN_REPLICATES: usize = 16;

/// Largest sample count accepted (points for QMC, directions for the directional estimator,
/// rows for an empirical set): bounds the time a single request can take.
pub const MAX_SAMPLES: usize = 1 << 26;

/// Points per scrambled Sobol sequence (the `sobol_burley` limit).
const POINTS_PER_SEQUENCE: usize = 1 << 16;

/// Points handled by one parallel task.
const CHUNK: usize = 1024;

/// Upper limit of the steps marched along one ray by the directional estimator.
const MAX_RAY_STEPS: usize = 20_000;

/// A multivariate Gaussian error density, kept as its mean and lower Cholesky factor.
#[derive(Debug, Clone, PartialEq)]
pub struct Gaussian {
    mean: Vec<f64>,
    /// Lower-triangular L with `L L^T = covariance`, K x K row-major.
    cholesky: Vec<f64>,
    /// Whether L is diagonal (an axis-aligned Gaussian, the usual one): see [`Self::transform`].
    diagonal: bool,
}

impl Gaussian {
    /// A Gaussian from its mean and its covariance (K x K row-major, physical units squared).
    /// The covariance must be symmetric and positive definite; otherwise an error says so and
    /// gives the smallest eigenvalue.
    pub fn new(mean: &[f64], covariance: &[f64]) -> Result<Gaussian, IntegrateError> {
        let k = mean.len();
        if !(1..=MAX_DIMS).contains(&k) {
            return Err(IntegrateError::BadDensity(format!(
                "the mean has {k} coordinates (1 to {MAX_DIMS} supported)"
            )));
        }
        if covariance.len() != k * k {
            return Err(IntegrateError::BadDensity(format!(
                "the covariance has {} entries, a {k}x{k} matrix needs {}",
                covariance.len(),
                k * k
            )));
        }
        if let Some(i) = mean.iter().position(|v| !v.is_finite()) {
            return Err(IntegrateError::BadDensity(format!(
                "mean[{i}] is not finite"
            )));
        }
        if let Some(i) = covariance.iter().position(|v| !v.is_finite()) {
            return Err(IntegrateError::BadDensity(format!(
                "covariance entry {i} is not finite"
            )));
        }
        let largest = covariance.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for i in 0..k {
            for j in 0..i {
                let (a, b) = (covariance[i * k + j], covariance[j * k + i]);
                if (a - b).abs() > 1e-12 * largest.max(f64::MIN_POSITIVE) {
                    return Err(IntegrateError::BadDensity(format!(
                        "the covariance is not symmetric: entry ({i},{j}) = {a}, ({j},{i}) = {b}"
                    )));
                }
            }
        }
        let matrix = faer::Mat::<f64>::from_fn(k, k, |i, j| covariance[i * k + j]);
        let smallest = matrix
            .self_adjoint_eigenvalues(faer::Side::Lower)
            .ok()
            .and_then(|e| e.first().copied())
            .unwrap_or(f64::NAN);
        let not_pd = IntegrateError::NotPositiveDefinite {
            smallest_eigenvalue: smallest,
        };
        // Eigenvalues tiny relative to the largest make the whitening meaningless as well.
        if smallest.is_nan() || smallest <= 1e-14 * largest {
            return Err(not_pd);
        }
        let llt = matrix.llt(faer::Side::Lower).map_err(|_| not_pd)?;
        let l = llt.L();
        let mut cholesky = vec![0.0; k * k];
        for i in 0..k {
            for j in 0..=i {
                cholesky[i * k + j] = l[(i, j)];
            }
        }
        let diagonal = (0..k).all(|i| (0..i).all(|j| cholesky[i * k + j] == 0.0));
        Ok(Gaussian {
            mean: mean.to_vec(),
            cholesky,
            diagonal,
        })
    }

    /// An axis-aligned Gaussian with standard deviations `sigma` (physical units), each
    /// finite and positive.
    pub fn diagonal(mean: &[f64], sigma: &[f64]) -> Result<Gaussian, IntegrateError> {
        if sigma.len() != mean.len() {
            return Err(IntegrateError::BadDensity(format!(
                "{} standard deviations for a {}-dimensional mean",
                sigma.len(),
                mean.len()
            )));
        }
        if let Some(i) = sigma.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(IntegrateError::BadDensity(format!(
                "standard deviation {i} is {:?}; standard deviations must be positive",
                sigma[i]
            )));
        }
        // Beyond 1.3e154 a variance overflows, below 1.5e-154 it underflows to zero: say so
        // in the user's terms rather than with the covariance's.
        if let Some(i) = sigma
            .iter()
            .position(|s| !((s * s).is_finite() && s * s > 0.0))
        {
            return Err(IntegrateError::BadDensity(format!(
                "standard deviation {i} is {:?}; its square (the variance) is not a positive \
                 finite f64, so the density cannot be represented (are its units the database's?)",
                sigma[i]
            )));
        }
        let k = mean.len();
        let mut cov = vec![0.0; k * k];
        for i in 0..k {
            cov[i * k + i] = sigma[i] * sigma[i];
        }
        Gaussian::new(mean, &cov)
    }

    /// Dimension K.
    pub fn dims(&self) -> usize {
        self.mean.len()
    }

    /// The mean.
    pub fn mean(&self) -> &[f64] {
        &self.mean
    }

    /// The covariance `L L^T`, K x K row-major.
    pub fn covariance(&self) -> Vec<f64> {
        let k = self.mean.len();
        let mut c = vec![0.0; k * k];
        for i in 0..k {
            for j in 0..k {
                c[i * k + j] = (0..=i.min(j))
                    .map(|m| self.cholesky[i * k + m] * self.cholesky[j * k + m])
                    .sum();
            }
        }
        c
    }

    /// `x = mean + L z`.
    ///
    /// With a diagonal L, row i's sum is zeros (`0 z_j`, a signed zero for a finite `z_j`)
    /// and `L_ii z_i`, which a zero added to it leaves as it is, so for finite `z` and a nonzero
    /// `L_ii z_i` it is `mean_i + L_ii z_i`, the same number: K products instead of
    /// K (K + 1) / 2, and no row slices. A zero product (never from a QMC point, whose uniform
    /// is never one half) takes the full row, for its sign. A test compares both.
    #[inline]
    fn transform(&self, z: &[f64], x: &mut [f64]) {
        let k = self.mean.len();
        for (i, (xi, mean)) in x.iter_mut().zip(&self.mean).enumerate() {
            if self.diagonal {
                let product = self.cholesky[i * k + i] * z[i];
                if product != 0.0 {
                    *xi = mean + product;
                    continue;
                }
            }
            let row = &self.cholesky[i * k..i * k + i + 1];
            *xi = mean + row.iter().zip(z).map(|(l, z)| l * z).sum::<f64>();
        }
    }
}

/// An error density over the input error, in physical units.
#[derive(Debug, Clone, PartialEq)]
pub enum Density {
    /// A multivariate Gaussian.
    Gaussian(Gaussian),
    /// The uniform density on the box `lower <= e_x <= upper`.
    UniformBox {
        /// Lower corner.
        lower: Vec<f64>,
        /// Upper corner.
        upper: Vec<f64>,
    },
    /// Equally weighted error samples (rows of K coordinates, row-major).
    Empirical {
        /// K.
        dims: usize,
        /// n x K coordinates.
        samples: Vec<f64>,
    },
}

impl Density {
    /// Dimension K.
    pub fn dims(&self) -> usize {
        match self {
            Density::Gaussian(g) => g.dims(),
            Density::UniformBox { lower, .. } => lower.len(),
            Density::Empirical { dims, .. } => *dims,
        }
    }

    fn validate(&self) -> Result<(), IntegrateError> {
        match self {
            Density::Gaussian(_) => Ok(()),
            Density::UniformBox { lower, upper } => {
                if lower.len() != upper.len() || lower.is_empty() {
                    return Err(IntegrateError::BadDensity(format!(
                        "box corners have {} and {} coordinates",
                        lower.len(),
                        upper.len()
                    )));
                }
                for (i, (l, u)) in lower.iter().zip(upper).enumerate() {
                    if !(l.is_finite() && u.is_finite() && l < u) {
                        return Err(IntegrateError::BadDensity(format!(
                            "box coordinate {i}: need finite lower < upper, got {l:?} and {u:?}"
                        )));
                    }
                }
                Ok(())
            }
            Density::Empirical { dims, samples } => validate_empirical(*dims, samples),
        }
    }
}

/// The checks of an empirical sample set: a whole number of rows, not too many, all finite.
fn validate_empirical(dims: usize, samples: &[f64]) -> Result<(), IntegrateError> {
    if dims == 0 || samples.is_empty() || samples.len() % dims != 0 {
        return Err(IntegrateError::BadDensity(format!(
                "an empirical set needs a whole, non-zero number of {dims}-coordinate rows, got {} values",
                samples.len()
            )));
    }
    if samples.len() / dims > MAX_SAMPLES {
        return Err(IntegrateError::TooManySamples {
            requested: samples.len() / dims,
            limit: MAX_SAMPLES,
        });
    }
    if let Some(i) = samples.iter().position(|v| !v.is_finite()) {
        return Err(IntegrateError::BadDensity(format!(
            "empirical sample {} coordinate {} is not finite",
            i / dims,
            i % dims
        )));
    }
    Ok(())
}

/// Which estimator to use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Estimator {
    /// Randomised (scrambled Sobol) quasi-Monte Carlo through the interpolant.
    #[default]
    QuasiMonteCarlo,
    /// Whitened directions with the radial chi-square mass integrated exactly (Gaussians only).
    Directional,
}

/// The knobs of one integration, in one place.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntegrationParams {
    /// Points (QMC) or directions (directional). Ignored for empirical densities, which use every
    /// row.
    pub samples: usize,
    /// The estimator.
    pub estimator: Estimator,
    /// The verdict integrated.
    pub verdict: Verdict,
    /// Seed of the scramblings: the same seed gives the same estimate.
    pub seed: u32,
}

impl Default for IntegrationParams {
    fn default() -> Self {
        IntegrationParams {
            samples: 1 << 18,
            estimator: Estimator::QuasiMonteCarlo,
            verdict: crate::predict::DEFAULT_PROBABILITY_VERDICT,
            seed: 0,
        }
    }
}

/// The result of an integration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Integral {
    /// Estimated success probability (mass beyond D excluded) under the requested verdict.
    pub probability: f64,
    /// Its standard error (of the estimator, not of the representation: see the bracket).
    pub standard_error: f64,
    /// The probability under the conservative verdict: the low end of what the database's
    /// representation allows (for success regions that are convex between corners).
    pub probability_conservative: f64,
    /// The probability under the optimistic verdict (every boundary at the far end of its
    /// bracket, success wherever a corner succeeds): the high end. A probability far from both
    /// ends says the interpolation decides much of it.
    pub probability_optimistic: f64,
    /// Estimated probability mass beyond the sampled radius D ("unknown", not success).
    pub mass_beyond: f64,
    /// Points, directions or rows evaluated.
    pub samples: usize,
    /// Independent scramblings the standard error was estimated from (1 for empirical sets).
    pub replicates: usize,
    /// Interpolant evaluations (predictions) spent: the samples for QMC and empirical sets, the
    /// ray probes and bisection steps for the directional estimator. What a throughput
    /// figure counts.
    pub evaluations: usize,
    /// The estimator used.
    pub estimator: Estimator,
}

/// Why no probability could be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntegrateError {
    /// The covariance is not positive definite.
    #[error(
        "the covariance is not positive definite (smallest eigenvalue {smallest_eigenvalue:e})"
    )]
    NotPositiveDefinite {
        /// Smallest eigenvalue (NaN if it could not be computed).
        smallest_eigenvalue: f64,
    },
    /// A density parameter is malformed.
    #[error("invalid error density: {0}")]
    BadDensity(String),
    /// The density and the database have different dimensions.
    #[error("the error density has {density} dimensions, the database {database}")]
    WrongDims {
        /// Database K.
        database: usize,
        /// Density K.
        density: usize,
    },
    /// Too many samples requested, or none.
    #[error("{requested} samples requested; between 1 and {limit} are supported")]
    TooManySamples {
        /// Requested.
        requested: usize,
        /// Limit.
        limit: usize,
    },
    /// The directional estimator needs a Gaussian.
    #[error("the directional estimator is defined for Gaussian densities only")]
    DirectionalNeedsGaussian,
    /// A prediction failed (e.g. an error vector overflowed to infinity).
    #[error(transparent)]
    Predict(#[from] PredictError),
    /// The smooth boundary model could not be fitted.
    #[error(transparent)]
    Smooth(#[from] crate::smooth::SmoothError),
}

/// Success probability of an empirical error set given as a borrowed slice (`dims` coordinates
/// per row): [`Density::Empirical`] without copying the samples, which is how the daemon
/// integrates samples lying in a client's shared memory.
pub fn integrate_empirical(
    predictor: &Predictor<'_>,
    dims: usize,
    samples: &[f64],
    verdict: Verdict,
) -> Result<Integral, IntegrateError> {
    validate_empirical(dims, samples)?;
    if dims != predictor.dims() {
        return Err(IntegrateError::WrongDims {
            database: predictor.dims(),
            density: dims,
        });
    }
    with_model(predictor, verdict, |p| empirical(p, dims, samples, verdict))
}

/// Runs `f` with `predictor` judging by `verdict` ([`Predictor::judging_by`]), the smooth
/// boundary model fitted and attached first when `verdict` needs it and the caller did not
/// attach one (a daemon keeps its own).
fn with_model<R>(
    predictor: &Predictor<'_>,
    verdict: Verdict,
    f: impl FnOnce(&Predictor<'_>) -> Result<R, IntegrateError>,
) -> Result<R, IntegrateError> {
    let predictor = predictor.judging_by(verdict);
    if verdict == Verdict::Smooth && !predictor.has_smooth() {
        let model = predictor.fit_smooth()?;
        f(&predictor.with_smooth(&model))
    } else {
        f(&predictor)
    }
}

/// Success probability of `density` through `predictor` (see the module documentation).
pub fn integrate(
    predictor: &Predictor<'_>,
    density: &Density,
    params: &IntegrationParams,
) -> Result<Integral, IntegrateError> {
    with_model(predictor, params.verdict, |p| {
        integrate_with(p, density, params)
    })
}

fn integrate_with(
    predictor: &Predictor<'_>,
    density: &Density,
    params: &IntegrationParams,
) -> Result<Integral, IntegrateError> {
    density.validate()?;
    if density.dims() != predictor.dims() {
        return Err(IntegrateError::WrongDims {
            database: predictor.dims(),
            density: density.dims(),
        });
    }
    if let Density::Empirical { dims, samples } = density {
        return empirical(predictor, *dims, samples, params.verdict);
    }
    if params.samples == 0 || params.samples > MAX_SAMPLES {
        return Err(IntegrateError::TooManySamples {
            requested: params.samples,
            limit: MAX_SAMPLES,
        });
    }
    match (params.estimator, density) {
        (Estimator::QuasiMonteCarlo, Density::Gaussian(g)) => qmc(predictor, params, |u, x| {
            let mut z = [0.0; MAX_DIMS];
            normal_quantiles(u, &mut z[..u.len()]);
            g.transform(&z[..u.len()], x);
        }),
        (Estimator::QuasiMonteCarlo, Density::UniformBox { lower, upper }) => {
            qmc(predictor, params, |u, x| {
                for i in 0..u.len() {
                    x[i] = lower[i] + u[i] * (upper[i] - lower[i]);
                }
            })
        }
        (Estimator::Directional, Density::Gaussian(g)) => directional(predictor, g, params),
        (Estimator::Directional, _) => Err(IntegrateError::DirectionalNeedsGaussian),
        (_, Density::Empirical { .. }) => unreachable!("handled above"),
    }
}

/// Coefficients of Wichura's AS 241 (PPND16), highest power first: numerator and denominator
/// of the central region (|p - 1/2| <= 0.425), the near tail (r <= 5) and the far tail.
#[allow(clippy::excessive_precision)]
const AS241: [[f64; 8]; 6] = [
    [
        2509.0809287301226727,
        33430.575583588128105,
        67265.770927008700853,
        45921.953931549871457,
        13731.693765509461125,
        1971.5909503065514427,
        133.14166789178437745,
        3.387132872796366608,
    ],
    [
        5226.495278852545925,
        28729.085735721942674,
        39307.89580009271061,
        21213.794301586595867,
        5394.1960214247511077,
        687.1870074920579083,
        42.313330701600911252,
        1.0,
    ],
    [
        7.7454501427834140764e-4,
        0.0227238449892691845833,
        0.24178072517745061177,
        1.27045825245236838258,
        3.64784832476320460504,
        5.7694972214606914055,
        4.6303378461565452959,
        1.42343711074968357734,
    ],
    [
        1.05075007164441684324e-9,
        5.475938084995344946e-4,
        0.0151986665636164571966,
        0.14810397642748007459,
        0.68976733498510000455,
        1.6763848301838038494,
        2.05319162663775882187,
        1.0,
    ],
    [
        2.01033439929228813265e-7,
        2.71155556874348757815e-5,
        0.0012426609473880784386,
        0.026532189526576123093,
        0.29656057182850489123,
        1.7848265399172913358,
        5.4637849111641143699,
        6.6579046435011037772,
    ],
    [
        2.04426310338993978564e-15,
        1.4215117583164458887e-7,
        1.8463183175100546818e-5,
        7.868691311456132591e-4,
        0.0148753612908506148525,
        0.13692988092273580531,
        0.59983220655588793769,
        1.0,
    ],
];

/// `sum c_i x^(7-i)` by Horner's rule.
#[inline]
fn horner(c: &[f64; 8], x: f64) -> f64 {
    c.iter().fold(0.0, |acc, &ci| acc * x + ci)
}

/// The standard normal quantile (inverse CDF) of `p` in (0, 1): Wichura's algorithm AS 241
/// (PPND16, Applied Statistics 37, 1988), accurate to about 1e-16 relative. A few dozen
/// flops, where a general-purpose inverse by root finding costs far more per QMC point.
pub fn normal_quantile(p: f64) -> f64 {
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q * horner(&AS241[0], r) / horner(&AS241[1], r);
    }
    let tail = if q < 0.0 { p } else { 1.0 - p };
    if tail <= 0.0 {
        return if q < 0.0 {
            f64::NEG_INFINITY
        } else {
            f64::INFINITY
        };
    }
    let r = (-tail.ln()).sqrt();
    let value = if r <= 5.0 {
        horner(&AS241[2], r - 1.6) / horner(&AS241[3], r - 1.6)
    } else {
        horner(&AS241[4], r - 5.0) / horner(&AS241[5], r - 5.0)
    };
    if q < 0.0 {
        -value
    } else {
        value
    }
}

/// [`normal_quantile`] of each of `p` into `out`, two at a time in f64 lanes where both are in
/// the central region (72 % of the pairs of uniform points): the same operations in the
/// same order, so the same bits (a test compares them). A pair with a tail takes the scalar
/// path for both.
fn normal_quantiles(p: &[f64], out: &mut [f64]) {
    let mut pairs = p.chunks_exact(2);
    let mut outs = out.chunks_exact_mut(2);
    for (pair, o) in (&mut pairs).zip(&mut outs) {
        let q = f64x2::from([pair[0], pair[1]]) - f64x2::splat(0.5);
        let [q0, q1] = q.to_array();
        if q0.abs() <= 0.425 && q1.abs() <= 0.425 {
            let r = f64x2::splat(0.180625) - q * q;
            let value = q * horner2(&AS241[0], r) / horner2(&AS241[1], r);
            o.copy_from_slice(&value.to_array());
        } else {
            o[0] = normal_quantile(pair[0]);
            o[1] = normal_quantile(pair[1]);
        }
    }
    for (pi, o) in pairs.remainder().iter().zip(outs.into_remainder()) {
        *o = normal_quantile(*pi);
    }
}

/// [`horner`] in two lanes.
#[inline]
fn horner2(c: &[f64; 8], x: f64x2) -> f64x2 {
    c.iter()
        .fold(f64x2::ZERO, |acc, &ci| acc * x + f64x2::splat(ci))
}

/// What one evaluation found, as bits: beyond D, then success under the requested verdict,
/// the conservative and the optimistic verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct State(u8);

impl State {
    const BEYOND: u8 = 1;
    const SUCCESS: u8 = 2;
    const CONSERVATIVE: u8 = 4;
    const OPTIMISTIC: u8 = 8;

    fn of(v: &Verdicts, verdict: Verdict) -> State {
        let mut bits = 0;
        if v.beyond {
            bits |= State::BEYOND;
        }
        if v.get(verdict) {
            bits |= State::SUCCESS;
        }
        if v.conservative {
            bits |= State::CONSERVATIVE;
        }
        if v.optimistic {
            bits |= State::OPTIMISTIC;
        }
        State(bits)
    }

    fn has(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
}

/// Probability mass (or counts) per outcome: requested verdict, conservative, optimistic,
/// beyond D.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Tally {
    success: f64,
    conservative: f64,
    optimistic: f64,
    beyond: f64,
}

impl Tally {
    fn add(&mut self, state: State, mass: f64) {
        if state.has(State::SUCCESS) {
            self.success += mass;
        }
        if state.has(State::CONSERVATIVE) {
            self.conservative += mass;
        }
        if state.has(State::OPTIMISTIC) {
            self.optimistic += mass;
        }
        if state.has(State::BEYOND) {
            self.beyond += mass;
        }
    }

    fn plus(self, o: Tally) -> Tally {
        Tally {
            success: self.success + o.success,
            conservative: self.conservative + o.conservative,
            optimistic: self.optimistic + o.optimistic,
            beyond: self.beyond + o.beyond,
        }
    }

    /// Counts divided by `n`: the fractions of `n`, exactly as a count over `n` is written.
    fn divided(self, n: f64) -> Tally {
        Tally {
            success: self.success / n,
            conservative: self.conservative / n,
            optimistic: self.optimistic / n,
            beyond: self.beyond / n,
        }
    }

    fn scaled(self, f: f64) -> Tally {
        Tally {
            success: self.success * f,
            conservative: self.conservative * f,
            optimistic: self.optimistic * f,
            beyond: self.beyond * f,
        }
    }
}

/// The verdicts of `x`, starting the cell search at `hint`; returns the state and the cell.
#[inline]
fn judge(
    predictor: &Predictor<'_>,
    x: &[f64],
    verdict: Verdict,
    hint: Option<u32>,
) -> Result<(State, u32), PredictError> {
    let (v, cell) = predictor.verdicts(x, hint)?;
    Ok((State::of(&v, verdict), cell))
}

/// One replicate's scrambled Sobol sequence (Burley's shuffled, Owen-scrambled Sobol, as
/// `sobol_burley::sample_4d` draws it). `sample_4d` hashes the seed into the index shuffle and
/// into each set of four dimensions' scramble on every call, and shuffles the index once per
/// set; those depend on the seed alone, or on the point alone, so they are done once here and
/// once per point, from the crate's own parts in the same order: the same bits as `sample_4d`
/// (a test compares them). callgrind, 6D/1004 QMC: 4 151 -> 4 092 instructions per point, then
/// 3 856 with the Sobol sum by table ([`sobol_nibbles`]) and the paired quantiles
/// ([`normal_quantiles`]), 3 627 with a diagonal Gaussian's transform by K products
/// ([`Gaussian::transform`]); about 800 of those are not the prediction, most of them the
/// scramble's multiplies (emulated in SSE2) and the quantiles.
struct SobolSequence {
    /// The index shuffle's scramble.
    index_scramble: u32,
    /// Each set of four dimensions' Owen scramble.
    scrambles: [Int4; SOBOL_SETS],
    /// The Sobol sums of every nibble of the index (see [`sobol_nibbles`]).
    nibbles: &'static SobolNibbles,
}

/// Sets of four dimensions a point can need.
const SOBOL_SETS: usize = MAX_DIMS.div_ceil(4);

/// For each set of four dimensions, each of the four nibbles of the 16 index bits that
/// `sobol_burley` reads, and each nibble value: the XOR of that set's direction vectors for the
/// nibble's bits.
type SobolNibbles = [[[[u32; 4]; 16]; 4]; SOBOL_SETS];

/// The unscrambled Sobol point of a (reversed, shuffled) index is the XOR of one direction
/// vector per set bit among its top 16 (`sobol_int4_rev` walks the set bits one at a time).
/// XOR being associative and commutative, four lookups of nibble sums give the same bits; the
/// tables (2 KB) are made once, from `sobol_int4_rev` of each single bit.
fn sobol_nibbles() -> &'static SobolNibbles {
    static TABLES: std::sync::OnceLock<SobolNibbles> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let mut tables = [[[[0u32; 4]; 16]; 4]; SOBOL_SETS];
        for (set, nibbles) in tables.iter_mut().enumerate() {
            for (nibble, sums) in nibbles.iter_mut().enumerate() {
                for (value, sum) in sums.iter_mut().enumerate() {
                    let mut acc = [0u32; 4];
                    for bit in 0..4 {
                        if value & (8 >> bit) != 0 {
                            let index_bit = 1u32 << (31 - (4 * nibble + bit));
                            let v: [u32; 4] = parts::sobol_int4_rev(index_bit, set as u32).into();
                            for (a, x) in acc.iter_mut().zip(v) {
                                *a ^= x;
                            }
                        }
                    }
                    *sum = acc;
                }
            }
        }
        tables
    })
}

impl SobolSequence {
    fn new(seed: u32) -> SobolSequence {
        SobolSequence {
            index_scramble: parts::hash(seed ^ 0x79c68e4a),
            scrambles: std::array::from_fn(|set| {
                let seed: Int4 = [seed.wrapping_mul(0x9c8f2d3b); 4].into();
                let set: Int4 = [set as u32; 4].into();
                parts::hash_int4(
                    seed ^ set ^ [0x912f69ba, 0x174f18ab, 0x691e72ca, 0xb40cc1b8].into(),
                )
            }),
            nibbles: sobol_nibbles(),
        }
    }

    /// Point `index`, each coordinate strictly inside (0, 1).
    #[inline]
    fn point(&self, index: usize, u: &mut [f64]) {
        let shuffled = parts::owen_scramble_rev((index as u32).reverse_bits(), self.index_scramble);
        let nibble = |i: usize| (shuffled >> (28 - 4 * i)) as usize & 15;
        for (set, chunk) in u.chunks_mut(4).enumerate() {
            let sums = &self.nibbles[set];
            let sobol = Int4::from(sums[0][nibble(0)])
                ^ Int4::from(sums[1][nibble(1)])
                ^ Int4::from(sums[2][nibble(2)])
                ^ Int4::from(sums[3][nibble(3)]);
            let values = parts::owen_scramble_int4_rev(sobol, self.scrambles[set])
                .reverse_bits()
                .to_f32_norm();
            for (ui, v) in chunk.iter_mut().zip(values) {
                // The values are multiples of 2^-23; the half-step offset keeps 0 out (the
                // normal quantile of 0 is -infinity) and centres each point in its stratum.
                *ui = v as f64 + 0.5 / (1u64 << 23) as f64;
            }
        }
    }
}

fn replicate_seed(seed: u32, replicate: usize) -> u32 {
    seed.wrapping_mul(0x9E37_79B9) ^ (replicate as u32).wrapping_mul(0x85EB_CA6B)
}

/// Replicate count and points per replicate for `n` requested points.
fn replicate_layout(n: usize) -> (usize, usize) {
    let replicates = MIN_REPLICATES.max(n.div_ceil(POINTS_PER_SEQUENCE));
    let per = n.div_ceil(replicates).max(1);
    (replicates, per)
}

/// Mean and standard error of per-replicate values.
fn mean_and_error(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, f64::NAN);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

fn qmc<F>(
    predictor: &Predictor<'_>,
    params: &IntegrationParams,
    map: F,
) -> Result<Integral, IntegrateError>
where
    F: Fn(&[f64], &mut [f64]) + Sync,
{
    let k = predictor.dims();
    let (replicates, per) = replicate_layout(params.samples);
    let chunks = per.div_ceil(CHUNK);
    let counts: Vec<(usize, Tally)> = (0..replicates * chunks)
        .into_par_iter()
        .map(|task| {
            let (r, c) = (task / chunks, task % chunks);
            let sequence = SobolSequence::new(replicate_seed(params.seed, r));
            let mut u = [0.0; MAX_DIMS];
            // The chunk's points in Sobol order, judged a group at a time with their cell
            // searches interleaved. (They were once sorted by direction, for when each search
            // started from the previous point's cell; the groups start from the guide, and the
            // sort cost 8 % of the instructions and measured slower, with as many last-level
            // misses under a 4 MB cache: bench/README.md, figures of 2026-12-17 afternoon.)
            let range = c * CHUNK..((c + 1) * CHUNK).min(per);
            let mut tally = Tally::default();
            let mut group = [[0.0f64; MAX_DIMS]; GROUP];
            let mut answers: [Result<(Verdicts, u32), PredictError>; GROUP] =
                std::array::from_fn(|_| Err(PredictError::NonFinite { index: 0 }));
            let end = range.end;
            for first in range.step_by(GROUP) {
                let n = GROUP.min(end - first);
                for (q, point) in group[..n].iter_mut().enumerate() {
                    sequence.point(first + q, &mut u[..k]);
                    map(&u[..k], &mut point[..k]);
                }
                predictor.verdicts_group(&group[..n], &mut answers[..n]);
                for answer in &answers[..n] {
                    let (v, _) = answer.clone()?;
                    tally.add(State::of(&v, params.verdict), 1.0);
                }
            }
            Ok((r, tally))
        })
        .collect::<Result<_, PredictError>>()?;
    let mut tallies = vec![Tally::default(); replicates];
    for (r, t) in counts {
        tallies[r] = tallies[r].plus(t.scaled(1.0 / per as f64));
    }
    Ok(summarise(
        &tallies,
        replicates * per,
        replicates * per,
        Estimator::QuasiMonteCarlo,
    ))
}

/// The integral of per-replicate tallies.
fn summarise(
    tallies: &[Tally],
    samples: usize,
    evaluations: usize,
    estimator: Estimator,
) -> Integral {
    let mean = |f: fn(&Tally) -> f64| tallies.iter().map(f).sum::<f64>() / tallies.len() as f64;
    let success: Vec<f64> = tallies.iter().map(|t| t.success).collect();
    let (probability, standard_error) = mean_and_error(&success);
    Integral {
        probability,
        standard_error,
        probability_conservative: mean(|t| t.conservative),
        probability_optimistic: mean(|t| t.optimistic),
        mass_beyond: mean(|t| t.beyond),
        samples,
        replicates: tallies.len(),
        evaluations,
        estimator,
    }
}

fn empirical(
    predictor: &Predictor<'_>,
    dims: usize,
    samples: &[f64],
    verdict: Verdict,
) -> Result<Integral, IntegrateError> {
    let rows = samples.len() / dims;
    let tally = samples
        .par_chunks(dims * CHUNK)
        .map(|chunk| {
            let mut t = Tally::default();
            for x in chunk.chunks_exact(dims) {
                t.add(judge(predictor, x, verdict, None)?.0, 1.0);
            }
            Ok(t)
        })
        .try_reduce(Tally::default, |a, b| Ok(a.plus(b)))
        .map_err(IntegrateError::Predict)?
        .divided(rows as f64);
    let p = tally.success;
    let mut integral = summarise(&[tally], rows, rows, Estimator::QuasiMonteCarlo);
    // The binomial standard error of the set as a sample of the true density.
    integral.standard_error = (p * (1.0 - p) / rows as f64).sqrt();
    Ok(integral)
}

fn directional(
    predictor: &Predictor<'_>,
    gaussian: &Gaussian,
    params: &IntegrationParams,
) -> Result<Integral, IntegrateError> {
    let k = predictor.dims();
    let chi2 = ChiSquared::new(k as f64).expect("k >= 1");
    // Beyond this whitened radius the remaining mass (1e-12) is negligible.
    let t_max = chi2.inverse_cdf(1.0 - 1e-12).sqrt();
    let scales = predictor.scales();
    let epsilon = predictor.epsilon();
    let (replicates, per) = replicate_layout(params.samples);
    let chunks = per.div_ceil(CHUNK);
    let mass = |t: f64| chi2.cdf(t * t);
    let sums: Vec<(usize, Tally, usize)> = (0..replicates * chunks)
        .into_par_iter()
        .map(|task| {
            let (r, c) = (task / chunks, task % chunks);
            let sequence = SobolSequence::new(replicate_seed(params.seed, r));
            let mut u = [0.0; MAX_DIMS];
            let mut v = [0.0; MAX_DIMS];
            let mut step = [0.0; MAX_DIMS];
            let mut tally = Tally::default();
            let mut evaluations = 0usize;
            for i in c * CHUNK..((c + 1) * CHUNK).min(per) {
                // A uniform direction: a normalised standard normal vector.
                sequence.point(i, &mut u[..k]);
                normal_quantiles(&u[..k], &mut v[..k]);
                let mut norm = 0.0;
                for vd in &v[..k] {
                    norm += vd * vd;
                }
                let norm = norm.sqrt();
                for vd in v[..k].iter_mut() {
                    *vd /= norm;
                }
                // Physical displacement per unit of whitened radius, and its scaled length.
                let mut a = [0.0; MAX_DIMS];
                gaussian.transform(&v[..k], &mut a[..k]);
                for d in 0..k {
                    step[d] = a[d] - gaussian.mean[d];
                }
                let speed = (0..k)
                    .map(|d| (step[d] / scales[d]).powi(2))
                    .sum::<f64>()
                    .sqrt();
                let h = (0.25 * epsilon / speed).max(t_max / MAX_RAY_STEPS as f64);
                let mut line = predictor.line(&gaussian.mean[..k], &step[..k])?;
                let mut state_at = |t: f64| -> Result<State, PredictError> {
                    evaluations += 1;
                    let (v, _) = predictor.verdicts_on_line(&mut line, t)?;
                    Ok(State::of(&v, params.verdict))
                };
                let mut ray = Tally::default();
                let mut t0 = 0.0;
                let mut s0 = state_at(0.0)?;
                let mut from = 0.0;
                let mut seen_inside = !s0.has(State::BEYOND);
                let mut changes = 0usize;
                while t0 < t_max {
                    let t1 = (t0 + h).min(t_max);
                    let s1 = state_at(t1)?;
                    if s1 != s0 && changes < MAX_RAY_STEPS {
                        // Bisect the first change of any verdict to 1e-10 of the whitened
                        // radius, then go on from it (another may follow within the step).
                        changes += 1;
                        let (mut lo, mut hi) = (t0, t1);
                        let mut s_hi = s1;
                        while hi - lo > 1e-10 * t_max {
                            let mid = 0.5 * (lo + hi);
                            let s_mid = state_at(mid)?;
                            if s_mid == s0 {
                                lo = mid;
                            } else {
                                hi = mid;
                                s_hi = s_mid;
                            }
                        }
                        ray.add(s0, mass(hi) - mass(from));
                        from = hi;
                        s0 = s_hi;
                        t0 = hi;
                    } else {
                        t0 = t1;
                    }
                    if !s0.has(State::BEYOND) {
                        seen_inside = true;
                    } else if seen_inside {
                        // The sampled region is a ball: once a line has left it, it never
                        // comes back.
                        break;
                    }
                }
                ray.add(s0, 1.0 - mass(from));
                tally = tally.plus(ray);
            }
            Ok((r, tally, evaluations))
        })
        .collect::<Result<_, PredictError>>()?;
    let mut tallies = vec![Tally::default(); replicates];
    let mut evaluations = 0;
    for (r, t, e) in sums {
        tallies[r] = tallies[r].plus(t.scaled(1.0 / per as f64));
        evaluations += e;
    }
    Ok(summarise(
        &tallies,
        replicates * per,
        evaluations,
        Estimator::Directional,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A diagonal Gaussian's transform is the full lower-triangular product's, bit for bit,
    /// signed zeros included; a correlated one takes the full product.
    #[test]
    fn diagonal_transform_is_the_full_product() {
        let g = Gaussian::diagonal(
            &[0.1, -2.0, 0.0, 3e-3, 1e5, -0.0],
            &[0.5, 1e-2, 2.0, 7.0, 30.0, 0.25],
        )
        .unwrap();
        assert!(g.diagonal);
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut draw = || {
            state = state
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            normal_quantile(((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64)
        };
        for case in 0..5000 {
            let mut z: Vec<f64> = (0..6).map(|_| draw()).collect();
            if case % 7 == 0 {
                z[case % 6] = if case % 2 == 0 { 0.0 } else { -0.0 };
            }
            let mut fast = [0.0; 6];
            g.transform(&z, &mut fast);
            for (i, fast) in fast.iter().enumerate() {
                let full = g.mean[i]
                    + g.cholesky[i * 6..i * 6 + i + 1]
                        .iter()
                        .zip(&z)
                        .map(|(l, z)| l * z)
                        .sum::<f64>();
                assert_eq!(fast.to_bits(), full.to_bits(), "{z:?} {i}");
            }
        }
        let correlated = Gaussian::new(&[0.0; 2], &[1.0, 0.5, 0.5, 1.0]).unwrap();
        assert!(!correlated.diagonal);
    }

    /// The paired quantiles are the scalar ones, bit for bit, in the central region, both
    /// tails and across the region's edges, for odd and even counts.
    #[test]
    fn paired_quantiles_are_the_scalar_ones() {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut p: Vec<f64> = (0..20_000)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            })
            .collect();
        for edge in [0.075f64, 0.925] {
            for ulps in -3i64..=3 {
                p.push(f64::from_bits(edge.to_bits().wrapping_add_signed(ulps)));
            }
        }
        p.extend([
            1e-300,
            1e-20,
            1e-8,
            0.5,
            1.0 - 1e-8,
            1.0 - 1e-16,
            0.074,
            0.926,
        ]);
        for len in [p.len(), p.len() - 1] {
            let mut out = vec![0.0; len];
            normal_quantiles(&p[..len], &mut out);
            for (pi, o) in p[..len].iter().zip(&out) {
                assert_eq!(o.to_bits(), normal_quantile(*pi).to_bits(), "p = {pi:e}");
            }
        }
    }

    /// The sequence's points are `sobol_burley::sample_4d`'s, bit for bit, in every dimension
    /// count and for seeds of several replicates, at the first and the last index.
    #[test]
    fn sobol_sequence_is_sample_4d() {
        for seed in [0, 1, 0x7fff_ffff, u32::MAX, replicate_seed(42, 3)] {
            let sequence = SobolSequence::new(seed);
            for index in (0..4096).chain(POINTS_PER_SEQUENCE - 64..POINTS_PER_SEQUENCE) {
                for k in 1..=MAX_DIMS {
                    let mut u = [0.0; MAX_DIMS];
                    sequence.point(index, &mut u[..k]);
                    for (d, &ud) in u[..k].iter().enumerate() {
                        let v = sobol_burley::sample_4d(index as u32, (d / 4) as u32, seed)[d % 4];
                        let expected = v as f64 + 0.5 / (1u64 << 23) as f64;
                        assert_eq!(
                            ud.to_bits(),
                            expected.to_bits(),
                            "seed {seed} index {index} dim {d}"
                        );
                        assert!(ud > 0.0 && ud < 1.0);
                    }
                }
            }
        }
    }
}
