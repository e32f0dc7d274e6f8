//! Conversions between the library's types and the daemon's wire types
//! (`latticedb-ipc-types`), both directions, in one place. The daemon answers with it, the
//! command line asks with it, and each code of the wire has one name here.
//!
//! Requests coming in are untrusted (shared memory any client can write): every conversion
//! from the wire checks what it reads and says what is wrong with a [`wire::Status`].

use latticedb_ipc_types as wire;

use crate::criterion::{Criterion, OutputBounds};
use crate::db::Database;
use crate::integrate::{Density, Estimator, Gaussian, Integral, IntegrateError, IntegrationParams};
use crate::predict::{
    Prediction, Status as PredictionStatus, Verdict, DEFAULT_PROBABILITY_VERDICT, DEFAULT_VERDICT,
};
use crate::subtask::Unit;

/// The wire code of a unit.
pub fn unit_code(unit: Unit) -> u32 {
    match unit {
        Unit::Dimensionless => wire::unit::DIMENSIONLESS,
        Unit::Metre => wire::unit::METRE,
        Unit::Radian => wire::unit::RADIAN,
        Unit::Newton => wire::unit::NEWTON,
    }
}

/// The wire code of a verdict.
pub fn verdict_code(v: Verdict) -> u32 {
    match v {
        Verdict::Cautious => wire::verdict::CAUTIOUS,
        Verdict::Boundary => wire::verdict::BOUNDARY,
        Verdict::Conservative => wire::verdict::CONSERVATIVE,
        Verdict::Interpolated => wire::verdict::INTERPOLATED,
        Verdict::Optimistic => wire::verdict::OPTIMISTIC,
        Verdict::Smooth => wire::verdict::SMOOTH,
    }
}

/// The verdict of a wire code.
pub fn verdict_from_code(code: u32) -> Option<Verdict> {
    Some(match code {
        wire::verdict::CAUTIOUS => Verdict::Cautious,
        wire::verdict::BOUNDARY => Verdict::Boundary,
        wire::verdict::CONSERVATIVE => Verdict::Conservative,
        wire::verdict::INTERPOLATED => Verdict::Interpolated,
        wire::verdict::OPTIMISTIC => Verdict::Optimistic,
        wire::verdict::SMOOTH => Verdict::Smooth,
        _ => return None,
    })
}

/// The wire code of an estimator.
pub fn estimator_code(e: Estimator) -> u32 {
    match e {
        Estimator::QuasiMonteCarlo => wire::estimator::QUASI_MONTE_CARLO,
        Estimator::Directional => wire::estimator::DIRECTIONAL,
    }
}

/// The estimator of a wire code.
pub fn estimator_from_code(code: u32) -> Option<Estimator> {
    Some(match code {
        wire::estimator::QUASI_MONTE_CARLO => Estimator::QuasiMonteCarlo,
        wire::estimator::DIRECTIONAL => Estimator::Directional,
        _ => return None,
    })
}

/// Why a library value does not fit the wire.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    /// More values than the wire type holds.
    #[error("{what} has {got} values; at most {limit} fit a request")]
    TooLong {
        /// What.
        what: &'static str,
        /// How many.
        got: usize,
        /// The wire's room.
        limit: usize,
    },
    /// An empirical density or a weighted particle set goes through its own service, as
    /// chunks of samples (`Client::success_probability_empirical`, `..._particles`).
    #[error(
        "an empirical error set or a weighted particle set is sent as samples, not as a density"
    )]
    Empirical,
}

/// The wire form of a library criterion (`None`: the one recorded at build time).
pub fn criterion_to_wire(c: Option<&Criterion>) -> Result<wire::Criterion, WireError> {
    let mut w = wire::Criterion::RECORDED;
    let Some(c) = c else {
        return Ok(w);
    };
    w.required_flags = c.required_flags;
    w.forbidden_flags = c.forbidden_flags;
    let (kind, a, b) = match &c.bounds {
        OutputBounds::None => (wire::criterion::FLAGS, &[][..], &[][..]),
        OutputBounds::Box { lower, upper } => (wire::criterion::BOX, &lower[..], &upper[..]),
        OutputBounds::Ellipsoid { centre, semi_axes } => {
            (wire::criterion::ELLIPSOID, &centre[..], &semi_axes[..])
        }
    };
    for (what, v) in [("the criterion's first bound", a), ("its second", b)] {
        if v.len() > wire::MAX_OUTPUTS {
            return Err(WireError::TooLong {
                what,
                got: v.len(),
                limit: wire::MAX_OUTPUTS,
            });
        }
    }
    w.kind = kind;
    w.a[..a.len()].copy_from_slice(a);
    w.b[..b.len()].copy_from_slice(b);
    Ok(w)
}

/// The library criterion of a wire criterion for a database of `output_dims` outputs
/// (`None`: the recorded one), checked.
pub fn criterion_from_wire(
    c: &wire::Criterion,
    output_dims: usize,
) -> Result<Option<Criterion>, wire::Status> {
    if output_dims > wire::MAX_OUTPUTS {
        return Err(wire::Status::BadDimension);
    }
    let m = output_dims;
    let bounds = match c.kind {
        wire::criterion::RECORDED => return Ok(None),
        wire::criterion::FLAGS => OutputBounds::None,
        wire::criterion::BOX => OutputBounds::Box {
            lower: c.a[..m].to_vec(),
            upper: c.b[..m].to_vec(),
        },
        wire::criterion::ELLIPSOID => OutputBounds::Ellipsoid {
            centre: c.a[..m].to_vec(),
            semi_axes: c.b[..m].to_vec(),
        },
        _ => return Err(wire::Status::UnknownCriterion),
    };
    let criterion = Criterion {
        required_flags: c.required_flags,
        forbidden_flags: c.forbidden_flags,
        bounds,
    };
    criterion
        .validate(output_dims)
        .map_err(|_| wire::Status::UnknownCriterion)?;
    Ok(Some(criterion))
}

/// A success-probability question, as the library asks it: what `probability` computes in
/// process, and what a probability request carries.
#[derive(Debug, Clone, PartialEq)]
pub struct ProbabilityQuery {
    /// The error density (Gaussian or box; an empirical set travels as its samples).
    pub density: Density,
    /// Estimator, samples, verdict and seed.
    pub params: IntegrationParams,
    /// The user's criterion (`None`: the recorded one).
    pub criterion: Option<Criterion>,
    /// The standard error asked for (`None`: exactly `params.samples`); see
    /// [`integrate::integrate_to`](crate::integrate::integrate_to).
    pub standard_error: Option<f64>,
}

/// The wire request of a query (not of an empirical density).
pub fn probability_request(q: &ProbabilityQuery) -> Result<wire::ProbabilityRequest, WireError> {
    let k = q.density.dims();
    if k > wire::MAX_DIMS {
        return Err(WireError::TooLong {
            what: "the error density",
            got: k,
            limit: wire::MAX_DIMS,
        });
    }
    let mut r = wire::ProbabilityRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: k as u32,
        density: wire::density::GAUSSIAN,
        estimator: estimator_code(q.params.estimator),
        verdict: verdict_code(q.params.verdict),
        seed: q.params.seed,
        samples: q.params.samples as u64,
        standard_error: q.standard_error.unwrap_or(0.0),
        mean: [0.0; wire::MAX_DIMS],
        covariance: [0.0; wire::MAX_DIMS * wire::MAX_DIMS],
        lower: [0.0; wire::MAX_DIMS],
        upper: [0.0; wire::MAX_DIMS],
        criterion: criterion_to_wire(q.criterion.as_ref())?,
        components: 0,
        reserved: 0,
        weights: [0.0; wire::MIXTURE_CAPACITY],
        means: [0.0; wire::MIXTURE_CAPACITY * wire::MAX_DIMS],
        covariances: [0.0; wire::MIXTURE_CAPACITY * wire::MAX_DIMS * wire::MAX_DIMS],
    };
    match &q.density {
        Density::Gaussian(g) => {
            r.mean[..k].copy_from_slice(g.mean());
            r.covariance[..k * k].copy_from_slice(&g.covariance());
        }
        Density::UniformBox { lower, upper } => {
            r.density = wire::density::UNIFORM_BOX;
            r.lower[..k].copy_from_slice(lower);
            r.upper[..k].copy_from_slice(upper);
        }
        Density::Empirical { .. } => return Err(WireError::Empirical),
        Density::Mixture(components) => {
            if components.len() > wire::MIXTURE_CAPACITY {
                return Err(WireError::TooLong {
                    what: "the mixture's components",
                    got: components.len(),
                    limit: wire::MIXTURE_CAPACITY,
                });
            }
            r.density = wire::density::MIXTURE;
            r.components = components.len() as u32;
            for (c, (weight, g)) in components.iter().enumerate() {
                r.weights[c] = *weight;
                let (m, v) = (c * wire::MAX_DIMS, c * wire::MAX_DIMS * wire::MAX_DIMS);
                r.means[m..m + k].copy_from_slice(g.mean());
                r.covariances[v..v + k * k].copy_from_slice(&g.covariance());
            }
        }
        Density::Particles { .. } => return Err(WireError::Empirical),
    }
    Ok(r)
}

/// The query of a wire request, checked against a database of `dims` error and `output_dims`
/// output coordinates and the daemon's sample limit.
pub fn probability_query(
    r: &wire::ProbabilityRequest,
    dims: usize,
    output_dims: usize,
    max_samples: usize,
) -> Result<ProbabilityQuery, wire::Status> {
    if r.layout_version != wire::LAYOUT_VERSION {
        return Err(wire::Status::BadLayout);
    }
    if r.dims as usize != dims || dims > wire::MAX_DIMS {
        return Err(wire::Status::BadDimension);
    }
    if r.samples == 0 || r.samples > max_samples as u64 {
        return Err(wire::Status::OverLimit);
    }
    let standard_error = match r.standard_error {
        se if !se.is_finite() => return Err(wire::Status::NonFinite),
        se if se < 0.0 => return Err(wire::Status::BadRequest),
        se => (se > 0.0).then_some(se),
    };
    let k = dims;
    let density = match r.density {
        wire::density::GAUSSIAN => {
            let (mean, cov) = (&r.mean[..k], &r.covariance[..k * k]);
            if mean.iter().chain(cov).any(|v| !v.is_finite()) {
                return Err(wire::Status::NonFinite);
            }
            match Gaussian::new(mean, cov) {
                Ok(g) => Density::Gaussian(g),
                // Asymmetric or not positive definite.
                Err(_) => return Err(wire::Status::NotPositiveDefinite),
            }
        }
        wire::density::UNIFORM_BOX => {
            let (lower, upper) = (&r.lower[..k], &r.upper[..k]);
            if lower.iter().chain(upper).any(|v| !v.is_finite()) {
                return Err(wire::Status::NonFinite);
            }
            Density::UniformBox {
                lower: lower.to_vec(),
                upper: upper.to_vec(),
            }
        }
        wire::density::MIXTURE => mixture_from_wire(r, k)?,
        _ => return Err(wire::Status::BadRequest),
    };
    let estimator = estimator_from_code(r.estimator).ok_or(wire::Status::BadRequest)?;
    let verdict = verdict_from_code(r.verdict).ok_or(wire::Status::BadRequest)?;
    Ok(ProbabilityQuery {
        density,
        params: IntegrationParams {
            samples: r.samples as usize,
            estimator,
            verdict,
            seed: r.seed,
        },
        criterion: criterion_from_wire(&r.criterion, output_dims)?,
        standard_error,
    })
}

/// The mixture of a request: `components` (1 to the capacity, status 5 otherwise) finite
/// weights, means and covariances (status 2 otherwise), each covariance symmetric positive
/// definite (status 3); the weights' own rules are the library's (status 6).
fn mixture_from_wire(r: &wire::ProbabilityRequest, k: usize) -> Result<Density, wire::Status> {
    let n = r.components as usize;
    if n == 0 || n > wire::MIXTURE_CAPACITY {
        return Err(wire::Status::OverLimit);
    }
    let mut components = Vec::with_capacity(n);
    for c in 0..n {
        let (m, v) = (c * wire::MAX_DIMS, c * wire::MAX_DIMS * wire::MAX_DIMS);
        let (mean, cov) = (&r.means[m..m + k], &r.covariances[v..v + k * k]);
        if !r.weights[c].is_finite() || mean.iter().chain(cov).any(|v| !v.is_finite()) {
            return Err(wire::Status::NonFinite);
        }
        let g = Gaussian::new(mean, cov).map_err(|_| wire::Status::NotPositiveDefinite)?;
        components.push((r.weights[c], g));
    }
    Ok(Density::Mixture(components))
}

/// The wire response of an integration (or of the refusal before it).
pub fn probability_response(
    result: Result<Result<Integral, IntegrateError>, wire::Status>,
    generation: u64,
) -> wire::ProbabilityResponse {
    let fail = |status| wire::ProbabilityResponse::error(status, generation);
    let result = match result {
        Ok(r) => r,
        Err(status) => return fail(status),
    };
    match result {
        Ok(r) => wire::ProbabilityResponse {
            header: wire::ResponseHeader::new(wire::Status::Ok, generation),
            probability: r.probability,
            standard_error: r.standard_error,
            probability_conservative: r.probability_conservative,
            probability_optimistic: r.probability_optimistic,
            mass_beyond: r.mass_beyond,
            samples: r.samples as u64,
            replicates: r.replicates as u32,
            estimator: estimator_code(r.estimator),
        },
        Err(e) => fail(integrate_status(&e)),
    }
}

/// The status of an integration failure.
pub fn integrate_status(e: &IntegrateError) -> wire::Status {
    use crate::predict::PredictError;
    match e {
        IntegrateError::NotPositiveDefinite { .. } => wire::Status::NotPositiveDefinite,
        IntegrateError::TooManySamples { .. } => wire::Status::OverLimit,
        IntegrateError::DirectionalNeedsGaussian
        | IntegrateError::BadDensity(_)
        | IntegrateError::BadStandardError(_) => wire::Status::BadRequest,
        IntegrateError::StandardErrorNotReached { .. } => wire::Status::OverLimit,
        IntegrateError::WrongDims { .. } => wire::Status::BadDimension,
        IntegrateError::Predict(PredictError::NonFinite { .. } | PredictError::TooLarge) => {
            wire::Status::NonFinite
        }
        IntegrateError::Predict(_) | IntegrateError::Smooth(_) => wire::Status::Internal,
    }
}

/// The wire answer for one prediction (`e_y`: its M outputs).
pub fn predict_response(
    p: &Prediction,
    e_y: &[f64],
    generation: u64,
    verdict: Verdict,
) -> wire::PredictResponse {
    let mut r = wire::PredictResponse::error(wire::Status::Ok, generation);
    r.known = (p.status == PredictionStatus::Ok) as u32;
    r.verdict = verdict_code(verdict);
    r.success = p.verdict(verdict) as u32;
    r.success_boundary = p.success_boundary as u32;
    r.success_conservative = p.success_conservative as u32;
    r.success_optimistic = p.success_optimistic as u32;
    r.e_y_extrapolated = p.e_y_extrapolated as u32;
    r.success_interpolated = p.success_interpolated;
    r.radius_lattice_units = p.radius_lattice_units;
    r.boundary_radius_lattice_units = p.boundary_radius_lattice_units;
    r.margin_lattice_units = p.margin_lattice_units;
    r.unbiased_boundary_radius_lattice_units = p.unbiased_boundary_radius_lattice_units;
    r.conservative_boundary_radius_lattice_units = p.conservative_boundary_radius_lattice_units;
    r.cell = p.cell;
    let m = e_y.len().min(wire::MAX_OUTPUTS);
    r.output_dims = m as u32;
    r.e_y[..m].copy_from_slice(&e_y[..m]);
    r
}

/// The wire description of a database.
pub fn info_response(db: &Database) -> wire::InfoResponse {
    let mut response = wire::InfoResponse {
        header: wire::ResponseHeader::new(wire::Status::Ok, db.generation()),
        dims: db.dims() as u32,
        output_dims: db.output_dims() as u32,
        directions: db.direction_count() as u32,
        radial_steps: db.radial_steps() as u32,
        samples: db.sample_count() as u64,
        simulations: db.simulations(),
        epsilon_lattice_units: db.epsilon(),
        max_radius_lattice_units: db.max_radius(),
        scales: [0.0; wire::MAX_DIMS],
        units: [0; wire::MAX_DIMS],
        default_verdict: verdict_code(DEFAULT_VERDICT),
        default_probability_verdict: verdict_code(DEFAULT_PROBABILITY_VERDICT),
        subtask: [0; wire::NAME_BYTES],
    };
    for (i, (scale, axis)) in db
        .scales()
        .iter()
        .zip(&db.metadata().error_axes)
        .enumerate()
        .take(wire::MAX_DIMS)
    {
        response.scales[i] = *scale;
        response.units[i] = unit_code(axis.unit);
    }
    let name = db.metadata().subtask.as_bytes();
    let n = name.len().min(wire::NAME_BYTES);
    response.subtask[..n].copy_from_slice(&name[..n]);
    response
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::subtask::StatusFlags;

    /// The contract's code sets are what this adapter converts: every listed verdict and
    /// estimator code maps to a library value and back, every unit has its code, and the
    /// outcome flag bits are the library's.
    #[test]
    fn the_contract_codes_are_the_libraries_values() {
        for c in wire::verdict::codes() {
            assert_eq!(verdict_code(verdict_from_code(c.value).unwrap()), c.value);
        }
        assert!(verdict_from_code(wire::verdict::codes().len() as u32).is_none());
        for c in wire::estimator::codes() {
            assert_eq!(
                estimator_code(estimator_from_code(c.value).unwrap()),
                c.value
            );
        }
        let units = [Unit::Dimensionless, Unit::Metre, Unit::Radian, Unit::Newton];
        let codes: Vec<u32> = units.iter().map(|&u| unit_code(u)).collect();
        let listed: Vec<u32> = wire::unit::codes().iter().map(|c| c.value).collect();
        assert_eq!(codes, listed);
        assert_eq!(wire::flag::SUCCESS, StatusFlags::SUCCESS.0);
        assert_eq!(
            wire::flag::SIMULATION_FAILED,
            StatusFlags::SIMULATION_FAILED.0
        );
        assert_eq!(wire::flag::UNSIMULATED, StatusFlags::UNSIMULATED.0);
        assert_eq!(StatusFlags::FIRST_SUBTASK_BIT, 8);
    }
}
