//! Densities made of parts: a Gaussian mixture, integrated component by component, and a
//! weighted particle set, each particle judged once.
//!
//! A mixture's probability is the weighted sum of its components' (exactly, not by sampling
//! which component each point comes from), each integrated with its share of the points, so
//! that the standard errors combine as independent estimates do.

use rayon::prelude::*;

use super::tally::{judge, summarise, Tally};
use super::{
    integrate_with, Density, Gaussian, Integral, IntegrateError, IntegrationParams, CHUNK,
};
use crate::predict::{Predictor, Verdict};

/// The fewest points (or directions) a component is integrated with, however small its weight.
const MIN_COMPONENT_SAMPLES: usize = 1 << 10;

/// The success probability of the mixture `components` (weights not yet normalised).
pub(super) fn mixture(
    predictor: &Predictor<'_>,
    components: &[(f64, Gaussian)],
    params: &IntegrationParams,
) -> Result<Integral, IntegrateError> {
    // Weights relative to the largest, so that no sum of finite weights overflows.
    let largest = components.iter().fold(0.0f64, |m, (w, _)| m.max(*w));
    let total: f64 = components.iter().map(|(w, _)| w / largest).sum();
    let mut sum = Integral {
        probability: 0.0,
        standard_error: 0.0,
        probability_conservative: 0.0,
        probability_optimistic: 0.0,
        mass_beyond: 0.0,
        samples: 0,
        replicates: usize::MAX,
        evaluations: 0,
        estimator: params.estimator,
    };
    let mut variance = 0.0;
    for (weight, gaussian) in components {
        let w = weight / largest / total;
        if w == 0.0 {
            continue;
        }
        let share = IntegrationParams {
            samples: ((params.samples as f64 * w) as usize).max(MIN_COMPONENT_SAMPLES),
            ..*params
        };
        let part = integrate_with(predictor, &Density::Gaussian(gaussian.clone()), &share)?;
        sum.probability += w * part.probability;
        variance += (w * part.standard_error).powi(2);
        sum.probability_conservative += w * part.probability_conservative;
        sum.probability_optimistic += w * part.probability_optimistic;
        sum.mass_beyond += w * part.mass_beyond;
        sum.samples += part.samples;
        sum.replicates = sum.replicates.min(part.replicates);
        sum.evaluations += part.evaluations;
    }
    sum.standard_error = variance.sqrt();
    Ok(sum)
}

/// The success probability of a weighted particle set: the weighted share of particles
/// judged successes, with the binomial standard error of `n_eff = (sum w)^2 / sum w^2`
/// particles (the set as a weighted sample of the true density).
pub(super) fn particles(
    predictor: &Predictor<'_>,
    dims: usize,
    samples: &[f64],
    weights: &[f64],
    verdict: Verdict,
) -> Result<Integral, IntegrateError> {
    let rows = samples.len() / dims;
    // Weights relative to the largest, so that no sum of finite weights overflows.
    let largest = weights.iter().fold(0.0f64, |m, w| m.max(*w));
    let total: f64 = weights.iter().map(|w| w / largest).sum();
    let tally = samples
        .par_chunks(dims * CHUNK)
        .zip(weights.par_chunks(CHUNK))
        .map(|(chunk, w)| {
            let mut t = Tally::default();
            for (x, &w) in chunk.chunks_exact(dims).zip(w) {
                t.add(judge(predictor, x, verdict, None)?.0, w / largest);
            }
            Ok(t)
        })
        .try_reduce(Tally::default, |a, b| Ok(a.plus(b)))
        .map_err(IntegrateError::Predict)?
        .divided(total);
    let p = tally.success;
    let effective = total * total / weights.iter().map(|w| (w / largest).powi(2)).sum::<f64>();
    let mut integral = summarise(&[tally], rows, rows, super::Estimator::QuasiMonteCarlo);
    integral.standard_error = (p * (1.0 - p) / effective).sqrt();
    Ok(integral)
}
