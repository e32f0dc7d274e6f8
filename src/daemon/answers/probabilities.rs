//! The answers to success-probability requests: a parametric density (`probability`) and a
//! chunk of an empirical or weighted particle set (`probability-empirical`).

use latticedb_ipc_types as wire;

use super::{with_predictor, Loaded};
use crate::integrate;

/// `probability`: a parametric density.
pub fn probability(
    loaded: &Loaded,
    request: &wire::ProbabilityRequest,
    max_samples: usize,
) -> wire::ProbabilityResponse {
    let db = &loaded.db;
    let result =
        crate::convert::probability_query(request, db.dims(), db.output_dims(), max_samples)
            .and_then(|query| {
                with_predictor(
                    loaded,
                    query.criterion.as_ref(),
                    query.params.verdict,
                    |predictor| match query.standard_error {
                        None => integrate::integrate(predictor, &query.density, &query.params),
                        Some(asked) => integrate::integrate_to_at_most(
                            predictor,
                            &query.density,
                            &query.params,
                            asked,
                            max_samples,
                        ),
                    },
                )
            });
    crate::convert::probability_response(result, db.generation())
}

/// `probability-empirical`: a chunk of an empirical error set (or, `weighted`, of a weighted
/// particle set), read where the client wrote it.
pub fn empirical(loaded: &Loaded, request: &wire::EmpiricalRequest) -> wire::ProbabilityResponse {
    let db = &loaded.db;
    let generation = db.generation();
    let fail = |status| wire::ProbabilityResponse::error(status, generation);
    if request.layout_version != wire::LAYOUT_VERSION {
        return fail(wire::Status::BadLayout);
    }
    let k = db.dims();
    if request.dims as usize != k || k == 0 {
        return fail(wire::Status::BadDimension);
    }
    let row = match request.weighted {
        0 => k,
        1 => k + 1,
        _ => return fail(wire::Status::BadRequest),
    };
    let samples = request.samples as usize;
    if samples == 0 || samples > wire::EMPIRICAL_CAPACITY / row {
        return fail(wire::Status::OverLimit);
    }
    let values = &request.values[..samples * row];
    if values.iter().any(|v| !v.is_finite()) {
        return fail(wire::Status::NonFinite);
    }
    let Some(verdict) = crate::convert::verdict_from_code(request.verdict) else {
        return fail(wire::Status::BadRequest);
    };
    let result = crate::convert::criterion_from_wire(&request.criterion, db.output_dims())
        .and_then(|criterion| {
            with_predictor(loaded, criterion.as_ref(), verdict, |predictor| {
                if row == k {
                    return integrate::integrate_empirical(predictor, k, values, verdict);
                }
                let particles = integrate::Density::Particles {
                    dims: k,
                    samples: values
                        .chunks_exact(row)
                        .flat_map(|r| &r[..k])
                        .copied()
                        .collect(),
                    weights: values.chunks_exact(row).map(|r| r[k]).collect(),
                };
                let params = integrate::IntegrationParams {
                    verdict,
                    ..Default::default()
                };
                integrate::integrate(predictor, &particles, &params)
            })
        });
    crate::convert::probability_response(result, generation)
}
