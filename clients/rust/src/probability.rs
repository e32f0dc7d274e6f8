//! Success probabilities: [`Client::success_probability`] for a density (a request made by
//! [`gaussian`], for example) and [`Client::success_probability_empirical`] for a set of
//! measured errors, sent in chunks whose answers [`combine`] exactly. Both compute for a while
//! in the daemon, so they wait at least 10 s and are never sent twice.

use std::time::Duration;

use latticedb_ipc_types as wire;

use crate::error::ipc;
use crate::{Client, ClientError, Probability, YIELD_FOR};

impl Client {
    /// Success probability for a raw wire request (see [`gaussian`] for the common case).
    pub fn success_probability(
        &self,
        request: &wire::ProbabilityRequest,
    ) -> Result<Probability, ClientError> {
        let request = *request;
        let timeout = self.timeout.max(Duration::from_secs(10));
        let r = self.call(
            timeout,
            timeout,
            YIELD_FOR,
            |c| {
                let port = c.probability_port()?;
                let pending = port
                    .send_copy(request)
                    .map_err(ipc("sending probability"))?;
                c.doorbell_probability()?
                    .notify()
                    .map_err(ipc("ringing the doorbell"))?;
                Ok(pending)
            },
            |p| {
                Ok(p.receive()
                    .map_err(ipc("receiving probability"))?
                    .map(|r| *r.payload()))
            },
        )?;
        Probability::from_wire(&r)
    }

    /// Success probability of an empirical error set: `samples` holds K values per error
    /// (physical units), e.g. measured pose errors of a real camera. Sent in chunks of
    /// [`wire::EMPIRICAL_CAPACITY`] values; their answers are combined. `verdict` is a
    /// [`wire::verdict`] code.
    pub fn success_probability_empirical(
        &self,
        samples: &[f64],
        verdict: u32,
        criterion: &wire::Criterion,
    ) -> Result<Probability, ClientError> {
        let k = self.info.dims.max(1);
        Client::check_rows(samples, k)?;
        let mut combined: Option<Probability> = None;
        self.send_chunks(samples, k, false, verdict, criterion, |part, _| {
            combined = Some(match combined.take() {
                None => part,
                Some(a) => combine(&a, &part),
            });
        })?;
        let mut p = combined.expect("at least one chunk");
        // The binomial standard error of the whole set as a sample of the true density.
        p.standard_error = (p.probability * (1.0 - p.probability) / p.samples as f64).sqrt();
        Ok(p)
    }

    /// Success probability of a weighted particle set (a particle filter's estimate):
    /// `samples` holds K values per particle (physical units), `weights` one finite,
    /// non-negative weight per particle, not all 0 (they need not sum to 1). Sent in chunks of
    /// rows of K coordinates and a weight; the chunks' weighted fractions are combined by their
    /// sums of weights, and the standard error is the binomial one of the set's effective size
    /// `(sum w)^2 / sum w^2`, as the library computes it.
    pub fn success_probability_particles(
        &self,
        samples: &[f64],
        weights: &[f64],
        verdict: u32,
        criterion: &wire::Criterion,
    ) -> Result<Probability, ClientError> {
        let k = self.info.dims.max(1);
        Client::check_rows(samples, k)?;
        let rows = samples.len() / k;
        if weights.len() != rows {
            return Err(ClientError::BadInput(format!(
                "{rows} particles need {rows} weights (got {})",
                weights.len()
            )));
        }
        if let Some(w) = weights.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
            return Err(ClientError::BadInput(format!(
                "a particle weight must be finite and not negative (got {w})"
            )));
        }
        // Weights relative to the largest, so that no sum of finite weights overflows.
        let largest = weights.iter().fold(0.0f64, |m, w| m.max(*w));
        if largest == 0.0 {
            return Err(ClientError::BadInput("every particle weight is 0".into()));
        }
        if samples.iter().any(|v| !v.is_finite()) {
            return Err(ClientError::BadInput(
                "a particle's coordinates must be finite".into(),
            ));
        }
        // Particles of weight 0 count for nothing: they are not sent (so that no chunk is all
        // zeros, which the daemon refuses).
        let mut interleaved = Vec::with_capacity(rows * (k + 1));
        for (x, w) in samples
            .chunks_exact(k)
            .zip(weights)
            .filter(|(_, w)| **w > 0.0)
        {
            interleaved.extend_from_slice(x);
            interleaved.push(*w);
        }
        let mut parts: Vec<(f64, Probability)> = Vec::new();
        self.send_chunks(
            &interleaved,
            k + 1,
            true,
            verdict,
            criterion,
            |part, chunk| {
                let total = chunk.chunks_exact(k + 1).map(|r| r[k] / largest).sum();
                parts.push((total, part));
            },
        )?;
        let mut p = if parts.len() == 1 {
            parts.pop().expect("one chunk").1
        } else {
            weigh(&parts)
        };
        p.samples = rows as u64;
        let total: f64 = weights.iter().map(|w| w / largest).sum();
        let effective = total * total / weights.iter().map(|w| (w / largest).powi(2)).sum::<f64>();
        p.standard_error = (p.probability * (1.0 - p.probability) / effective).sqrt();
        Ok(p)
    }

    /// Sends `values` (rows of `row` values) in chunks of at most
    /// [`wire::EMPIRICAL_CAPACITY`] values, handing each answer and the chunk it answers to
    /// `each`.
    fn send_chunks(
        &self,
        values: &[f64],
        row: usize,
        weighted: bool,
        verdict: u32,
        criterion: &wire::Criterion,
        mut each: impl FnMut(Probability, &[f64]),
    ) -> Result<(), ClientError> {
        let timeout = self.timeout.max(Duration::from_secs(10));
        let per_chunk = (wire::EMPIRICAL_CAPACITY / row) * row;
        let mut request = Box::new(wire::EmpiricalRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: (row - usize::from(weighted)) as u32,
            verdict,
            samples: 0,
            weighted: u32::from(weighted),
            reserved: 0,
            criterion: *criterion,
            values: [0.0; wire::EMPIRICAL_CAPACITY],
        });
        for chunk in values.chunks(per_chunk) {
            request.samples = (chunk.len() / row) as u32;
            request.values[..chunk.len()].copy_from_slice(chunk);
            let r = self.call(
                timeout,
                timeout,
                YIELD_FOR,
                |c| {
                    let port = c.empirical_port()?;
                    let loan = port.loan_uninit().map_err(ipc("loaning samples"))?;
                    let pending = loan
                        .write_payload(*request)
                        .send()
                        .map_err(ipc("sending samples"))?;
                    c.doorbell_probability()?
                        .notify()
                        .map_err(ipc("ringing the doorbell"))?;
                    Ok(pending)
                },
                |p| {
                    Ok(p.receive()
                        .map_err(ipc("receiving a probability"))?
                        .map(|r| *r.payload()))
                },
            )?;
            each(Probability::from_wire(&r)?, chunk);
        }
        Ok(())
    }
}

/// The answer for the chunks of one weighted particle set, each with the sum of its weights:
/// every fraction weighted by its chunk's sum.
fn weigh(parts: &[(f64, Probability)]) -> Probability {
    let total: f64 = parts.iter().map(|(w, _)| w).sum();
    let mix = |f: fn(&Probability) -> f64| parts.iter().map(|(w, p)| w * f(p)).sum::<f64>() / total;
    let first = &parts[0].1;
    Probability {
        probability: mix(|p| p.probability),
        standard_error: f64::NAN,
        probability_conservative: mix(|p| p.probability_conservative),
        probability_optimistic: mix(|p| p.probability_optimistic),
        mass_beyond: mix(|p| p.mass_beyond),
        samples: parts.iter().map(|(_, p)| p.samples).sum(),
        replicates: 1,
        estimator: first.estimator,
        generation: parts.iter().map(|(_, p)| p.generation).max().unwrap_or(0),
        instance: parts.iter().map(|(_, p)| p.instance).max().unwrap_or(0),
    }
}

/// The answer for two chunks of one empirical set. Each fraction is a count over the chunk's
/// samples: the counts are recovered (rounded, exact for any count below 2^52) and divided
/// once, so the combined answer equals the whole set's, bit for bit.
fn combine(a: &Probability, b: &Probability) -> Probability {
    let (na, nb) = (a.samples as f64, b.samples as f64);
    let mix = |x: f64, y: f64| ((x * na).round() + (y * nb).round()) / (na + nb);
    Probability {
        probability: mix(a.probability, b.probability),
        standard_error: f64::NAN,
        probability_conservative: mix(a.probability_conservative, b.probability_conservative),
        probability_optimistic: mix(a.probability_optimistic, b.probability_optimistic),
        mass_beyond: mix(a.mass_beyond, b.mass_beyond),
        samples: a.samples + b.samples,
        replicates: 1,
        estimator: a.estimator,
        generation: a.generation.max(b.generation),
        instance: a.instance.max(b.instance),
    }
}

/// A probability request for a Gaussian error density (mean, full covariance K x K row-major,
/// physical units) under the recorded success criterion, by quasi-Monte Carlo, with the
/// smooth boundary verdict (the daemon's default of probabilities).
pub fn gaussian(
    mean: &[f64],
    covariance: &[f64],
    samples: u64,
) -> Result<wire::ProbabilityRequest, ClientError> {
    let k = mean.len();
    if k > wire::MAX_DIMS || covariance.len() != k * k {
        return Err(ClientError::BadInput(format!(
            "a {k}-dimensional mean needs a {k}x{k} covariance (got {} values)",
            covariance.len()
        )));
    }
    let mut request = wire::ProbabilityRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: k as u32,
        density: wire::density::GAUSSIAN,
        estimator: wire::estimator::QUASI_MONTE_CARLO,
        verdict: wire::verdict::SMOOTH,
        seed: 0,
        samples,
        standard_error: 0.0,
        mean: [0.0; wire::MAX_DIMS],
        covariance: [0.0; wire::MAX_DIMS * wire::MAX_DIMS],
        lower: [0.0; wire::MAX_DIMS],
        upper: [0.0; wire::MAX_DIMS],
        criterion: wire::Criterion::RECORDED,
        components: 0,
        reserved: 0,
        weights: [0.0; wire::MIXTURE_CAPACITY],
        means: [0.0; wire::MIXTURE_CAPACITY * wire::MAX_DIMS],
        covariances: [0.0; wire::MIXTURE_CAPACITY * wire::MAX_DIMS * wire::MAX_DIMS],
    };
    request.mean[..k].copy_from_slice(mean);
    request.covariance[..k * k].copy_from_slice(covariance);
    Ok(request)
}

/// The first round's directions of [`gaussian_to`]: 256 for each of the 16 scramblings the
/// daemon's estimators use at least (the library's `integrate::FIRST_SAMPLES`).
pub const FIRST_SAMPLES: u64 = 4096;

/// A request for the success probability of a Gaussian error density to a standard error of
/// at most `standard_error`: the daemon integrates it directionally, starting from
/// [`FIRST_SAMPLES`] directions and adding more until the estimate is that precise (within its
/// `--max-samples`), in one round trip. Otherwise as [`gaussian`].
pub fn gaussian_to(
    mean: &[f64],
    covariance: &[f64],
    standard_error: f64,
) -> Result<wire::ProbabilityRequest, ClientError> {
    if !(standard_error.is_finite() && standard_error > 0.0) {
        return Err(ClientError::BadInput(format!(
            "a standard error must be a positive number (got {standard_error})"
        )));
    }
    let mut request = gaussian(mean, covariance, FIRST_SAMPLES)?;
    request.estimator = wire::estimator::DIRECTIONAL;
    request.standard_error = standard_error;
    Ok(request)
}

/// A probability request for a Gaussian mixture (a pose estimator's multi-modal estimate):
/// `weights` (n finite, non-negative values, not all 0; normalised by the daemon), `means`
/// (n x K, row-major) and `covariances` (n matrices K x K row-major, one after the other),
/// physical units, at most [`wire::MIXTURE_CAPACITY`] components, each integrated by
/// quasi-Monte Carlo with `samples` points, smooth verdict, recorded criterion.
pub fn mixture(
    weights: &[f64],
    means: &[f64],
    covariances: &[f64],
    samples: u64,
) -> Result<wire::ProbabilityRequest, ClientError> {
    let n = weights.len();
    if n == 0 || n > wire::MIXTURE_CAPACITY || means.len() % n != 0 {
        return Err(ClientError::BadInput(format!(
            "a mixture needs 1 to {} components with a mean each (got {n} weights, {} mean \
             values)",
            wire::MIXTURE_CAPACITY,
            means.len()
        )));
    }
    let k = means.len() / n;
    if k == 0 || k > wire::MAX_DIMS || covariances.len() != n * k * k {
        return Err(ClientError::BadInput(format!(
            "{n} components of {k} coordinates need {} covariance values (got {})",
            n * k * k,
            covariances.len()
        )));
    }
    let mut request = gaussian(&means[..k], &covariances[..k * k], samples)?;
    request.density = wire::density::MIXTURE;
    request.components = n as u32;
    for c in 0..n {
        request.weights[c] = weights[c];
        let (m, v) = (c * wire::MAX_DIMS, c * wire::MAX_DIMS * wire::MAX_DIMS);
        request.means[m..m + k].copy_from_slice(&means[c * k..(c + 1) * k]);
        request.covariances[v..v + k * k].copy_from_slice(&covariances[c * k * k..(c + 1) * k * k]);
    }
    Ok(request)
}
