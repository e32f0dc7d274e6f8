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
        let timeout = self.timeout.max(Duration::from_secs(10));
        let per_chunk = (wire::EMPIRICAL_CAPACITY / k) * k;
        let mut combined: Option<Probability> = None;
        let mut request = Box::new(wire::EmpiricalRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: k as u32,
            verdict,
            samples: 0,
            criterion: *criterion,
            values: [0.0; wire::EMPIRICAL_CAPACITY],
        });
        for chunk in samples.chunks(per_chunk) {
            request.samples = (chunk.len() / k) as u32;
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
            let part = Probability::from_wire(&r)?;
            combined = Some(match combined {
                None => part,
                Some(a) => combine(&a, &part),
            });
        }
        let mut p = combined.expect("at least one chunk");
        // The binomial standard error of the whole set as a sample of the true density.
        p.standard_error = (p.probability * (1.0 - p.probability) / p.samples as f64).sqrt();
        Ok(p)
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
