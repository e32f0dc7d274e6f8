//! Success probability (paper eq. 5): `s = integral of rho(e_x) 1[outcome(e_x) in S_Y] de_x`,
//! evaluated through the database's interpolant for a user's error density `rho`.
//!
//! Densities ([`Density`]), all in physical units: a Gaussian (mean and full covariance), a
//! uniform box, or an empirical set of error samples (e.g. measured pose errors of a vision
//! system). Success is judged by a [`Predictor`] (optionally built with a user's criterion, see
//! [`crate::criterion`]) with either the interpolated verdict or the paper's conservative one
//! ([`Verdict`]).
//!
//! Estimators ([`Estimator`]):
//! - Quasi-Monte Carlo: Owen-scrambled Sobol points (the `sobol_burley` crate) mapped through the
//!   density. The standard error comes from independent scramblings (at least
//!   [`MIN_REPLICATES`], each of at most 2^16 points), the textbook randomised-QMC estimate.
//! - Directional (Gaussians only): in whitened coordinates `e_x = mean + L z`, `|z|^2` is
//!   chi-square with K degrees of freedom independently of the direction `z / |z|`. For each
//!   (scrambled Sobol) direction the ray is marched in steps of a quarter radial step `epsilon`
//!   and every change of verdict is bisected; the chi-square mass of the successful stretches is
//!   that direction's probability. This integrates the radial part exactly, so its standard error
//!   is far smaller per evaluation than QMC's when the boundary is smooth.
//!
//! Inputs beyond the sampled radius D are never counted as successes: their probability mass is
//! reported separately as `mass_beyond`, so a user sees when the database does not cover their
//! density.

use rayon::prelude::*;
use statrs::distribution::{ChiSquared, ContinuousCDF, Normal};

use crate::lattice::MAX_DIMS;
use crate::predict::{PredictError, Predictor, Status};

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
        Ok(Gaussian {
            mean: mean.to_vec(),
            cholesky,
        })
    }

    /// An axis-aligned Gaussian with standard deviations `sigma` (physical units).
    pub fn diagonal(mean: &[f64], sigma: &[f64]) -> Result<Gaussian, IntegrateError> {
        if sigma.len() != mean.len() {
            return Err(IntegrateError::BadDensity(format!(
                "{} standard deviations for a {}-dimensional mean",
                sigma.len(),
                mean.len()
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

    /// `x = mean + L z`.
    #[inline]
    fn transform(&self, z: &[f64], x: &mut [f64]) {
        let k = self.mean.len();
        for (i, (xi, mean)) in x.iter_mut().zip(&self.mean).enumerate() {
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
                            "box coordinate {i}: need finite lower < upper, got {l} and {u}"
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

/// Which verdict counts as success.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The thresholded interpolated success indicator: the best estimate.
    #[default]
    Interpolated,
    /// The paper's conservative polyhedral verdict: a lower bound for convex success regions.
    Conservative,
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
            verdict: Verdict::Interpolated,
            seed: 0,
        }
    }
}

/// The result of an integration.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Integral {
    /// Estimated success probability (mass beyond D excluded).
    pub probability: f64,
    /// Its standard error.
    pub standard_error: f64,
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
    empirical(predictor, dims, samples, verdict)
}

/// Success probability of `density` through `predictor` (see the module documentation).
pub fn integrate(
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
        (Estimator::QuasiMonteCarlo, Density::Gaussian(g)) => {
            let normal = standard_normal();
            qmc(predictor, params, |u, x| {
                let mut z = [0.0; MAX_DIMS];
                for (zi, ui) in z.iter_mut().zip(u) {
                    *zi = normal.inverse_cdf(*ui);
                }
                g.transform(&z[..u.len()], x);
            })
        }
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

fn standard_normal() -> Normal {
    Normal::new(0.0, 1.0).expect("unit normal")
}

/// What one evaluation found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum State {
    Fail,
    Success,
    Beyond,
}

#[inline]
fn judge(
    predictor: &Predictor<'_>,
    x: &[f64],
    e_y: &mut [f64],
    verdict: Verdict,
) -> Result<State, PredictError> {
    let p = predictor.predict_into(x, e_y)?;
    Ok(match (p.status, verdict) {
        (Status::Unknown, _) => State::Beyond,
        (Status::Ok, Verdict::Interpolated) if p.success => State::Success,
        (Status::Ok, Verdict::Conservative) if p.success_conservative => State::Success,
        _ => State::Fail,
    })
}

/// Scrambled Sobol point `index` of replicate `seed`, each coordinate strictly inside (0, 1).
#[inline]
fn sobol_point(index: usize, seed: u32, u: &mut [f64]) {
    for (d, ui) in u.iter_mut().enumerate() {
        // sobol_burley returns multiples of 2^-23; the half-step offset keeps 0 out (the normal
        // quantile of 0 is -infinity) and centres each point in its stratum.
        *ui = sobol_burley::sample(index as u32, d as u32, seed) as f64 + 0.5 / (1u64 << 23) as f64;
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
    let m = predictor.output_dims();
    let (replicates, per) = replicate_layout(params.samples);
    let chunks = per.div_ceil(CHUNK);
    let counts: Vec<(usize, usize, usize)> = (0..replicates * chunks)
        .into_par_iter()
        .map(|task| {
            let (r, c) = (task / chunks, task % chunks);
            let seed = replicate_seed(params.seed, r);
            let mut u = [0.0; MAX_DIMS];
            let mut x = [0.0; MAX_DIMS];
            let mut e_y = vec![0.0; m];
            let (mut success, mut beyond) = (0, 0);
            for i in c * CHUNK..((c + 1) * CHUNK).min(per) {
                sobol_point(i, seed, &mut u[..k]);
                map(&u[..k], &mut x[..k]);
                match judge(predictor, &x[..k], &mut e_y, params.verdict)? {
                    State::Success => success += 1,
                    State::Beyond => beyond += 1,
                    State::Fail => {}
                }
            }
            Ok((r, success, beyond))
        })
        .collect::<Result<_, PredictError>>()?;
    let mut success = vec![0.0; replicates];
    let mut beyond = vec![0.0; replicates];
    for (r, s, b) in counts {
        success[r] += s as f64 / per as f64;
        beyond[r] += b as f64 / per as f64;
    }
    let (probability, standard_error) = mean_and_error(&success);
    Ok(Integral {
        probability,
        standard_error,
        mass_beyond: beyond.iter().sum::<f64>() / replicates as f64,
        samples: replicates * per,
        replicates,
        evaluations: replicates * per,
        estimator: Estimator::QuasiMonteCarlo,
    })
}

fn empirical(
    predictor: &Predictor<'_>,
    dims: usize,
    samples: &[f64],
    verdict: Verdict,
) -> Result<Integral, IntegrateError> {
    let m = predictor.output_dims();
    let rows = samples.len() / dims;
    let (success, beyond) = samples
        .par_chunks(dims * CHUNK)
        .map(|chunk| {
            let mut e_y = vec![0.0; m];
            let (mut s, mut b) = (0usize, 0usize);
            for x in chunk.chunks_exact(dims) {
                match judge(predictor, x, &mut e_y, verdict)? {
                    State::Success => s += 1,
                    State::Beyond => b += 1,
                    State::Fail => {}
                }
            }
            Ok((s, b))
        })
        .try_reduce(|| (0, 0), |a, b| Ok((a.0 + b.0, a.1 + b.1)))
        .map_err(IntegrateError::Predict)?;
    let p = success as f64 / rows as f64;
    Ok(Integral {
        probability: p,
        // The binomial standard error of the set as a sample of the true density.
        standard_error: (p * (1.0 - p) / rows as f64).sqrt(),
        mass_beyond: beyond as f64 / rows as f64,
        samples: rows,
        replicates: 1,
        evaluations: rows,
        estimator: Estimator::QuasiMonteCarlo,
    })
}

fn directional(
    predictor: &Predictor<'_>,
    gaussian: &Gaussian,
    params: &IntegrationParams,
) -> Result<Integral, IntegrateError> {
    let k = predictor.dims();
    let m = predictor.output_dims();
    let chi2 = ChiSquared::new(k as f64).expect("k >= 1");
    // Beyond this whitened radius the remaining mass (1e-12) is negligible.
    let t_max = chi2.inverse_cdf(1.0 - 1e-12).sqrt();
    let normal = standard_normal();
    let scales = predictor.scales();
    let epsilon = predictor.epsilon();
    let (replicates, per) = replicate_layout(params.samples);
    let chunks = per.div_ceil(CHUNK);
    let mass = |t: f64| chi2.cdf(t * t);
    let sums: Vec<(usize, f64, f64, usize)> = (0..replicates * chunks)
        .into_par_iter()
        .map(|task| {
            let (r, c) = (task / chunks, task % chunks);
            let seed = replicate_seed(params.seed, r);
            let mut u = [0.0; MAX_DIMS];
            let mut v = [0.0; MAX_DIMS];
            let mut step = [0.0; MAX_DIMS];
            let mut x = [0.0; MAX_DIMS];
            let mut e_y = vec![0.0; m];
            let (mut success_sum, mut beyond_sum) = (0.0, 0.0);
            let mut evaluations = 0usize;
            for i in c * CHUNK..((c + 1) * CHUNK).min(per) {
                // A uniform direction: a normalised standard normal vector.
                sobol_point(i, seed, &mut u[..k]);
                let mut norm = 0.0;
                for d in 0..k {
                    v[d] = normal.inverse_cdf(u[d]);
                    norm += v[d] * v[d];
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
                let mut state_at = |t: f64| {
                    evaluations += 1;
                    for d in 0..k {
                        x[d] = gaussian.mean[d] + t * step[d];
                    }
                    judge(predictor, &x[..k], &mut e_y, params.verdict)
                };
                let (mut success, mut beyond) = (0.0, 0.0);
                let mut add = |state: State, from: f64, to: f64| {
                    let upper = if to.is_finite() { mass(to) } else { 1.0 };
                    let p = upper - mass(from);
                    match state {
                        State::Success => success += p,
                        State::Beyond => beyond += p,
                        State::Fail => {}
                    }
                };
                let mut t0 = 0.0;
                let mut s0 = state_at(0.0)?;
                let mut from = 0.0;
                let mut seen_inside = s0 != State::Beyond;
                while t0 < t_max {
                    let t1 = (t0 + h).min(t_max);
                    let s1 = state_at(t1)?;
                    if s1 != s0 {
                        // Bisect the change of verdict to 1e-10 of the whitened radius.
                        let (mut lo, mut hi) = (t0, t1);
                        while hi - lo > 1e-10 * t_max {
                            let mid = 0.5 * (lo + hi);
                            if state_at(mid)? == s0 {
                                lo = mid;
                            } else {
                                hi = mid;
                            }
                        }
                        let boundary = 0.5 * (lo + hi);
                        add(s0, from, boundary);
                        from = boundary;
                        s0 = s1;
                    }
                    t0 = t1;
                    if s0 != State::Beyond {
                        seen_inside = true;
                    } else if seen_inside {
                        // The sampled region is convex (the gauge of the lattice's hull): once
                        // a ray has left it, it never comes back.
                        break;
                    }
                }
                add(s0, from, f64::INFINITY);
                success_sum += success;
                beyond_sum += beyond;
            }
            Ok((r, success_sum, beyond_sum, evaluations))
        })
        .collect::<Result<_, PredictError>>()?;
    let mut success = vec![0.0; replicates];
    let mut beyond = vec![0.0; replicates];
    let mut evaluations = 0;
    for (r, s, b, e) in sums {
        success[r] += s / per as f64;
        beyond[r] += b / per as f64;
        evaluations += e;
    }
    let (probability, standard_error) = mean_and_error(&success);
    Ok(Integral {
        probability,
        standard_error,
        mass_beyond: beyond.iter().sum::<f64>() / replicates as f64,
        samples: replicates * per,
        replicates,
        evaluations,
        estimator: Estimator::Directional,
    })
}
