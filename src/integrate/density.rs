//! Error densities in physical units: a Gaussian (mean and Cholesky factor), a uniform box,
//! an empirical set of samples, and their checks.

use super::{IntegrateError, MAX_SAMPLES};
use crate::lattice::MAX_DIMS;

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
    pub(super) fn transform(&self, z: &[f64], x: &mut [f64]) {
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
    /// A Gaussian mixture: the weighted sum of Gaussians of one dimension (a pose estimator's
    /// multi-modal estimate, for a symmetric part say). Weights need not sum to 1: they are
    /// normalised.
    Mixture(Vec<(f64, Gaussian)>),
    /// A weighted particle set (a particle filter's estimate): rows of K coordinates, one
    /// non-negative weight per row, normalised.
    Particles {
        /// K.
        dims: usize,
        /// n x K coordinates.
        samples: Vec<f64>,
        /// n weights.
        weights: Vec<f64>,
    },
}

/// The most components a mixture may have.
pub const MAX_COMPONENTS: usize = 256;

impl Density {
    /// Dimension K.
    pub fn dims(&self) -> usize {
        match self {
            Density::Gaussian(g) => g.dims(),
            Density::UniformBox { lower, .. } => lower.len(),
            Density::Empirical { dims, .. } | Density::Particles { dims, .. } => *dims,
            Density::Mixture(components) => components.first().map_or(0, |(_, g)| g.dims()),
        }
    }

    pub(super) fn validate(&self) -> Result<(), IntegrateError> {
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
            Density::Mixture(components) => validate_mixture(components),
            Density::Particles {
                dims,
                samples,
                weights,
            } => {
                validate_empirical(*dims, samples)?;
                validate_weights("a particle set", weights, samples.len() / dims)
            }
        }
    }
}

/// The checks of a mixture: one to [`MAX_COMPONENTS`] components of one dimension, weights
/// finite, non-negative and not all zero.
fn validate_mixture(components: &[(f64, Gaussian)]) -> Result<(), IntegrateError> {
    if components.is_empty() || components.len() > MAX_COMPONENTS {
        return Err(IntegrateError::BadDensity(format!(
            "a mixture needs 1 to {MAX_COMPONENTS} components, got {}",
            components.len()
        )));
    }
    let dims = components[0].1.dims();
    if let Some(i) = components.iter().position(|(_, g)| g.dims() != dims) {
        return Err(IntegrateError::BadDensity(format!(
            "mixture component {i} has {} coordinates, component 0 {dims}",
            components[i].1.dims()
        )));
    }
    let weights: Vec<f64> = components.iter().map(|(w, _)| *w).collect();
    validate_weights("a mixture", &weights, components.len())
}

/// Weights of `what`: `count` of them, finite, non-negative, with a positive sum.
fn validate_weights(what: &str, weights: &[f64], count: usize) -> Result<(), IntegrateError> {
    if weights.len() != count {
        return Err(IntegrateError::BadDensity(format!(
            "{what} needs {count} weights, got {}",
            weights.len()
        )));
    }
    if let Some(i) = weights.iter().position(|w| !(w.is_finite() && *w >= 0.0)) {
        return Err(IntegrateError::BadDensity(format!(
            "{what}: weight {i} is {}, not a finite non-negative number",
            weights[i]
        )));
    }
    if weights.iter().all(|w| *w == 0.0) {
        return Err(IntegrateError::BadDensity(format!(
            "{what}: the weights sum to zero"
        )));
    }
    Ok(())
}

/// The checks of an empirical sample set: a whole number of rows, not too many, all finite.
pub(super) fn validate_empirical(dims: usize, samples: &[f64]) -> Result<(), IntegrateError> {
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrate::normal_quantile;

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
}
