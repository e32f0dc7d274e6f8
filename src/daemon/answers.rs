//! The daemon's answers: from a wire request and the database being served to the wire response,
//! with no iceoryx2 in sight (so every refusal is unit-tested here, and the fuzz harness in
//! `fuzz/` and `tests/fuzz.rs` drives these functions with arbitrary requests). Another transport
//! could answer with them too.
//!
//! Every request is untrusted: it lies in shared memory its client can write at any time. Each
//! answer reads the request's fixed-size fields once, bounds every count by the request type's
//! own capacity and by the daemon's [`Limits`](super::Limits), and answers a contradiction with
//! an error status; nothing is read beyond the request.

use latticedb_ipc_types as wire;
use rayon::prelude::*;
use tracing::warn;

use crate::cells::GROUP;
use crate::criterion::Criterion;
use crate::db::Database;
use crate::predict::{PredictError, Prediction, Predictor, Verdict};

mod probabilities;
pub use probabilities::{empirical, probability};

pub use super::loaded::Loaded;

/// `info`.
pub fn info(db: &Database, request: &wire::InfoRequest) -> wire::InfoResponse {
    let mut response = crate::convert::info_response(db);
    if request.layout_version != wire::LAYOUT_VERSION {
        response.header.status = wire::Status::BadLayout as u32;
    }
    response
}

/// `predict` (no allocation).
pub fn predict(loaded: &Loaded, request: &wire::PredictRequest) -> wire::PredictResponse {
    predict_by(&loaded.db, request, |verdict| loaded.predictor_for(verdict))
}

/// [`predict`] with the predictor of each verdict from `predictor_for` (a local client keeps
/// them made): the same checks and the same answer.
pub fn predict_by<'a>(
    db: &Database,
    request: &wire::PredictRequest,
    predictor_for: impl FnOnce(Verdict) -> Option<Predictor<'a>>,
) -> wire::PredictResponse {
    let generation = db.generation();
    let error = |status| wire::PredictResponse::error(status, generation);
    if request.layout_version != wire::LAYOUT_VERSION {
        return error(wire::Status::BadLayout);
    }
    let k = db.dims();
    let m = db.output_dims();
    if request.dims as usize != k || m > wire::MAX_OUTPUTS {
        return error(wire::Status::BadDimension);
    }
    let Some(verdict) = crate::convert::verdict_from_code(request.verdict) else {
        return error(wire::Status::BadRequest);
    };
    let Some(predictor) = predictor_for(verdict) else {
        warn!("the smooth verdict was asked of a database whose smooth model cannot be fitted");
        return error(wire::Status::Internal);
    };
    let mut e_y = [0.0; wire::MAX_OUTPUTS];
    let answer = predictor.predict_into(&request.error[..k], &mut e_y[..m]);
    response(&answer, &e_y[..m], generation, verdict)
}

/// Batches at least this long are predicted on the batch pool (in chunks of this size): below
/// it, handing work to other threads costs more than it saves.
pub(super) const PARALLEL_BATCH: usize = 128;

/// `batch`: the answers of the request's `count` errors into `out` (cleared first; its capacity
/// is reused). A count of 0 or beyond the request's capacity or the daemon's limit is answered
/// with one element carrying [`wire::Status::OverLimit`]; a wrong layout with one carrying
/// [`wire::Status::BadLayout`].
pub fn batch(
    loaded: &Loaded,
    request: &wire::BatchRequest,
    max_batch: usize,
    out: &mut Vec<wire::PredictResponse>,
) {
    out.clear();
    let generation = loaded.db.generation();
    if request.layout_version != wire::LAYOUT_VERSION {
        out.push(wire::PredictResponse::error(
            wire::Status::BadLayout,
            generation,
        ));
        return;
    }
    let count = request.count as usize;
    if count == 0 || count > wire::BATCH_CAPACITY || count > max_batch {
        out.push(wire::PredictResponse::error(
            wire::Status::OverLimit,
            generation,
        ));
        return;
    }
    let requests = &request.requests[..count];
    out.resize(
        count,
        wire::PredictResponse::error(wire::Status::Ok, generation),
    );
    if count < PARALLEL_BATCH {
        predict_many(loaded, requests, out);
    } else {
        out.par_chunks_mut(PARALLEL_BATCH)
            .zip(requests.par_chunks(PARALLEL_BATCH))
            .for_each(|(slots, requests)| predict_many(loaded, requests, slots));
    }
}

/// The answers of `requests` into `slots`, [`GROUP`] at a time through
/// [`Predictor::predict_group`] (the same answers as [`predict`], their cell searches
/// interleaved); a request with a wrong layout or dimension gets its error status.
pub fn predict_many(
    loaded: &Loaded,
    requests: &[wire::PredictRequest],
    slots: &mut [wire::PredictResponse],
) {
    let db = &loaded.db;
    let generation = db.generation();
    let (k, m) = (db.dims(), db.output_dims());
    if m > wire::MAX_OUTPUTS {
        slots.fill(wire::PredictResponse::error(
            wire::Status::BadDimension,
            generation,
        ));
        return;
    }
    // The smooth model only where a request of the chunk asks for it (it costs a sum over
    // every direction per answer).
    let any_smooth = requests.iter().any(|r| r.verdict == wire::verdict::SMOOTH);
    let predictor = match loaded.predictor_for(if any_smooth {
        Verdict::Smooth
    } else {
        Verdict::Cautious
    }) {
        Some(p) => p,
        None => {
            slots.fill(wire::PredictResponse::error(
                wire::Status::Internal,
                generation,
            ));
            return;
        }
    };
    let mut errors = [[0.0f64; wire::MAX_DIMS]; GROUP];
    let mut e_y = [0.0f64; GROUP * wire::MAX_OUTPUTS];
    let mut answers: [Result<Prediction, PredictError>; GROUP] =
        std::array::from_fn(|_| Err(PredictError::NonFinite { index: 0 }));
    for (requests, slots) in requests.chunks(GROUP).zip(slots.chunks_mut(GROUP)) {
        // Requests that pass the checks `predict` makes go into the group; the rest are
        // answered with their status and left out.
        let mut members = [(0usize, Verdict::Cautious); GROUP];
        let mut n = 0;
        for (i, r) in requests.iter().enumerate() {
            let verdict = crate::convert::verdict_from_code(r.verdict);
            let status = if r.layout_version != wire::LAYOUT_VERSION {
                wire::Status::BadLayout
            } else if r.dims as usize != k {
                wire::Status::BadDimension
            } else if verdict.is_none() {
                wire::Status::BadRequest
            } else {
                errors[n] = r.error;
                members[n] = (i, verdict.unwrap_or_default());
                n += 1;
                continue;
            };
            slots[i] = wire::PredictResponse::error(status, generation);
        }
        predictor.predict_group(&errors[..n], &mut e_y[..n * m], &mut answers[..n]);
        for (q, &(i, verdict)) in members[..n].iter().enumerate() {
            slots[i] = response(&answers[q], &e_y[q * m..(q + 1) * m], generation, verdict);
        }
    }
}

/// The wire answer of one prediction (or of its error).
fn response(
    answer: &Result<Prediction, PredictError>,
    e_y: &[f64],
    generation: u64,
    verdict: Verdict,
) -> wire::PredictResponse {
    let error = |status| wire::PredictResponse::error(status, generation);
    match answer {
        Ok(p) => crate::convert::predict_response(p, e_y, generation, verdict),
        Err(PredictError::NonFinite { .. } | PredictError::TooLarge) => {
            error(wire::Status::NonFinite)
        }
        Err(PredictError::WrongDims { .. } | PredictError::WrongOutputDims { .. }) => {
            error(wire::Status::BadDimension)
        }
        Err(e) => {
            warn!("predict failed: {e}");
            error(wire::Status::Internal)
        }
    }
}

/// Runs `f` with a predictor for `criterion` (the recorded one, or a cached table), with the
/// cached smooth model of that criterion attached when `verdict` is the smooth one.
fn with_predictor<R>(
    loaded: &Loaded,
    criterion: Option<&Criterion>,
    verdict: Verdict,
    f: impl FnOnce(&Predictor<'_>) -> R,
) -> Result<R, wire::Status> {
    let db = &loaded.db;
    let base = Predictor::new(db);
    match criterion {
        None => match loaded.smooth().filter(|_| verdict == Verdict::Smooth) {
            Some(model) => Ok(f(&base.with_smooth(model))),
            None => Ok(f(&base)),
        },
        Some(c) => {
            let table = loaded
                .criteria
                .get(c, db)
                .map_err(|_| wire::Status::UnknownCriterion)?;
            let predictor = base
                .with_criterion(&table)
                .map_err(|_| wire::Status::Internal)?;
            match (verdict == Verdict::Smooth)
                .then(|| loaded.smooth_for(c, &predictor))
                .flatten()
            {
                Some(model) => Ok(f(&predictor.with_smooth(&model))),
                None => Ok(f(&predictor)),
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::build::build;
    use crate::integrate;
    use crate::radial::RadialSchedule;
    use crate::subtask::analytic::Star;

    fn star() -> (tempfile::TempDir, Loaded) {
        let contents = build(
            &Star::standard(3).unwrap(),
            &crate::lattice::icosahedron(),
            RadialSchedule {
                epsilon: 0.25,
                max_radius: 2.0,
            },
        )
        .unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("star.ldb");
        crate::db::write_atomic(&path, &contents).unwrap();
        (dir, Loaded::new(Database::open(&path).unwrap()))
    }

    /// A QMC request of 4096 points for a centred 3D Gaussian of `variance` per axis.
    fn gaussian_request(verdict: u32, variance: f64) -> wire::ProbabilityRequest {
        let mut q = wire::ProbabilityRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: 3,
            density: wire::density::GAUSSIAN,
            estimator: wire::estimator::QUASI_MONTE_CARLO,
            verdict,
            seed: 0,
            samples: 1 << 12,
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
        for i in 0..3 {
            q.covariance[i * 3 + i] = variance;
        }
        q
    }

    fn predict_request(error: [f64; 3]) -> wire::PredictRequest {
        let mut r = wire::PredictRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: 3,
            verdict: wire::verdict::CAUTIOUS,
            reserved: 0,
            error: [0.0; wire::MAX_DIMS],
        };
        r.error[..3].copy_from_slice(&error);
        r
    }

    #[test]
    fn a_batch_answers_exactly_its_count_and_refuses_counts_beyond_its_capacity() {
        let (_dir, loaded) = star();
        let mut request = wire::BatchRequest {
            layout_version: wire::LAYOUT_VERSION,
            count: 0,
            requests: [predict_request([0.1, 0.2, -0.3]); wire::BATCH_CAPACITY],
        };
        let single = predict(&loaded, &request.requests[0]);
        let mut out = Vec::new();
        for count in [1, 7, wire::BATCH_CAPACITY] {
            request.count = count as u32;
            batch(&loaded, &request, 65_536, &mut out);
            assert_eq!(out.len(), count);
            // NaN fields (the unused outputs) compare unequal: compare what they print.
            assert!(out
                .iter()
                .all(|r| format!("{r:?}") == format!("{single:?}")));
        }
        for forged in [0, wire::BATCH_CAPACITY as u32 + 1, u32::MAX] {
            request.count = forged;
            batch(&loaded, &request, 65_536, &mut out);
            assert_eq!(out.len(), 1);
            assert_eq!(out[0].header.status, wire::Status::OverLimit as u32);
        }
        // The daemon's own limit below the capacity holds too.
        request.count = 8;
        batch(&loaded, &request, 4, &mut out);
        assert_eq!(out[0].header.status, wire::Status::OverLimit as u32);
        request.layout_version = 99;
        batch(&loaded, &request, 65_536, &mut out);
        assert_eq!(out[0].header.status, wire::Status::BadLayout as u32);
    }

    #[test]
    fn each_request_answers_its_verdict_as_the_library_does_alone_or_in_a_batch() {
        let (_dir, loaded) = star();
        let model = Predictor::new(&loaded.db).fit_smooth().unwrap();
        let library = Predictor::new(&loaded.db).with_smooth(&model);
        let errors = [
            [0.1, 0.2, -0.3],
            [0.5, -0.4, 0.2],
            [0.0, 0.9, 0.1],
            [0.7, 0.7, 0.0],
        ];
        let mut request = wire::BatchRequest {
            layout_version: wire::LAYOUT_VERSION,
            count: 0,
            requests: [predict_request([0.0; 3]); wire::BATCH_CAPACITY],
        };
        let mut out = Vec::new();
        for verdict in Verdict::ALL {
            let code = crate::convert::verdict_code(verdict);
            for (i, e) in errors.iter().enumerate() {
                let mut r = predict_request(*e);
                r.verdict = code;
                request.requests[i] = r;
                let single = predict(&loaded, &r);
                let (p, _) = library.predict(e).unwrap();
                assert_eq!(single.verdict, code);
                assert_eq!(
                    single.success == 1,
                    p.verdict(verdict),
                    "{verdict:?} at {e:?}"
                );
            }
            request.count = errors.len() as u32;
            batch(&loaded, &request, 65_536, &mut out);
            for (i, answer) in out.iter().enumerate() {
                let single = predict(&loaded, &request.requests[i]);
                assert_eq!(format!("{answer:?}"), format!("{single:?}"));
            }
        }
        let mut unknown = predict_request(errors[0]);
        unknown.verdict = 99;
        assert_eq!(
            predict(&loaded, &unknown).header.status,
            wire::Status::BadRequest as u32
        );
    }

    #[test]
    fn an_empirical_chunk_is_bounded_by_its_capacity_for_the_dimension() {
        let (_dir, loaded) = star();
        let mut request = wire::EmpiricalRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: 3,
            verdict: wire::verdict::BOUNDARY,
            samples: 2,
            weighted: 0,
            reserved: 0,
            criterion: wire::Criterion::RECORDED,
            values: [0.0; wire::EMPIRICAL_CAPACITY],
        };
        request.values[..6].copy_from_slice(&[0.1, 0.0, 0.0, 5.0, 5.0, 5.0]);
        let r = empirical(&loaded, &request);
        assert_eq!(r.header.status, wire::Status::Ok as u32);
        assert_eq!(r.samples, 2);
        assert_eq!(r.probability, 0.5);
        assert_eq!(r.mass_beyond, 0.5);
        let max = (wire::EMPIRICAL_CAPACITY / 3) as u32;
        for (samples, status) in [
            (0, wire::Status::OverLimit),
            (max + 1, wire::Status::OverLimit),
            (u32::MAX, wire::Status::OverLimit),
            (max, wire::Status::Ok),
        ] {
            request.samples = samples;
            assert_eq!(empirical(&loaded, &request).header.status, status as u32);
        }
        request.samples = 2;
        request.dims = 4;
        assert_eq!(
            empirical(&loaded, &request).header.status,
            wire::Status::BadDimension as u32
        );
        request.dims = 3;
        request.values[1] = f64::NAN;
        assert_eq!(
            empirical(&loaded, &request).header.status,
            wire::Status::NonFinite as u32
        );
        request.values[1] = 0.0;
        request.verdict = 17;
        assert_eq!(
            empirical(&loaded, &request).header.status,
            wire::Status::BadRequest as u32
        );
    }

    /// A weighted chunk: rows of K coordinates and a weight, answered as the library answers the
    /// particle set; weights that are no density, a row count past the weighted capacity and an
    /// unknown `weighted` code are refused.
    #[test]
    fn a_weighted_chunk_is_the_library_particle_set() {
        let (_dir, loaded) = star();
        let mut request = Box::new(wire::EmpiricalRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: 3,
            verdict: wire::verdict::BOUNDARY,
            samples: 3,
            weighted: 1,
            reserved: 0,
            criterion: wire::Criterion::RECORDED,
            values: [0.0; wire::EMPIRICAL_CAPACITY],
        });
        // A success of weight 3, a failure beyond D of weight 1, a success of weight 0.
        request.values[..12]
            .copy_from_slice(&[0.1, 0.0, 0.0, 3.0, 5.0, 5.0, 5.0, 1.0, 0.0, 0.1, 0.0, 0.0]);
        let r = empirical(&loaded, &request);
        assert_eq!(r.header.status, wire::Status::Ok as u32, "{r:?}");
        let particles = integrate::Density::Particles {
            dims: 3,
            samples: vec![0.1, 0.0, 0.0, 5.0, 5.0, 5.0, 0.0, 0.1, 0.0],
            weights: vec![3.0, 1.0, 0.0],
        };
        let params = integrate::IntegrationParams {
            verdict: Verdict::Boundary,
            ..Default::default()
        };
        let library =
            integrate::integrate(&Predictor::new(&loaded.db), &particles, &params).unwrap();
        assert_eq!(r.probability.to_bits(), library.probability.to_bits());
        assert_eq!(r.probability, 0.75);
        assert_eq!(r.mass_beyond, 0.25);
        let status = |r: &wire::EmpiricalRequest| empirical(&loaded, r).header.status;
        for (row, weight, expected) in [
            (1, -1.0, wire::Status::BadRequest),
            (1, f64::NAN, wire::Status::NonFinite),
        ] {
            let mut bad = request.clone();
            bad.values[row * 4 + 3] = weight;
            assert_eq!(status(&bad), expected as u32, "weight {weight}");
        }
        let mut zero = request.clone();
        for row in 0..3 {
            zero.values[row * 4 + 3] = 0.0;
        }
        assert_eq!(status(&zero), wire::Status::BadRequest as u32);
        let mut many = request.clone();
        many.samples = (wire::EMPIRICAL_CAPACITY / 4 + 1) as u32;
        assert_eq!(status(&many), wire::Status::OverLimit as u32);
        let mut code = request.clone();
        code.weighted = 2;
        assert_eq!(status(&code), wire::Status::BadRequest as u32);
    }

    #[test]
    fn the_smooth_verdict_through_the_daemon_equals_the_library_and_its_models_are_reused() {
        let (_dir, loaded) = star();
        let mut q = gaussian_request(wire::verdict::SMOOTH, 0.5);
        let query =
            crate::convert::probability_query(&q, 3, loaded.db.output_dims(), 1 << 20).unwrap();
        assert_eq!(query.params.verdict, Verdict::Smooth);
        let library =
            integrate::integrate(&Predictor::new(&loaded.db), &query.density, &query.params)
                .unwrap()
                .probability;
        for _ in 0..2 {
            assert_eq!(probability(&loaded, &q, 1 << 20).probability, library);
        }
        // A user criterion (flags only, the recorded rule): its own model, fitted once.
        q.criterion.kind = wire::criterion::FLAGS;
        q.criterion.required_flags = wire::flag::SUCCESS;
        q.criterion.forbidden_flags = wire::flag::SIMULATION_FAILED;
        let first = probability(&loaded, &q, 1 << 20);
        assert_eq!(first.header.status, wire::Status::Ok as u32);
        assert_eq!(loaded.smooth_by_criterion.len(), 1);
        assert_eq!(
            probability(&loaded, &q, 1 << 20).probability,
            first.probability
        );
        assert_eq!(loaded.smooth_by_criterion.len(), 1);
        assert_eq!(first.probability, library);
    }

    #[test]
    fn forged_predict_and_probability_fields_get_their_status() {
        let (_dir, loaded) = star();
        let mut r = predict_request([0.1, 0.0, 0.0]);
        r.dims = 9;
        assert_eq!(
            predict(&loaded, &r).header.status,
            wire::Status::BadDimension as u32
        );
        r.dims = 3;
        r.error[2] = f64::INFINITY;
        assert_eq!(
            predict(&loaded, &r).header.status,
            wire::Status::NonFinite as u32
        );
        let q = gaussian_request(wire::verdict::BOUNDARY, 0.25);
        assert_eq!(
            probability(&loaded, &q, 1 << 20).header.status,
            wire::Status::Ok as u32
        );
        for (edit, status) in [
            (
                (|q: &mut wire::ProbabilityRequest| q.samples = 0) as fn(&mut _),
                wire::Status::OverLimit,
            ),
            (|q| q.samples = u64::MAX, wire::Status::OverLimit),
            (|q| q.density = 9, wire::Status::BadRequest),
            (|q| q.estimator = 9, wire::Status::BadRequest),
            (|q| q.verdict = 9, wire::Status::BadRequest),
            (|q| q.covariance[1] = 0.2, wire::Status::NotPositiveDefinite),
            (|q| q.mean[0] = f64::NAN, wire::Status::NonFinite),
            (|q| q.criterion.kind = 77, wire::Status::UnknownCriterion),
            (|q| q.dims = 8, wire::Status::BadDimension),
            (|q| q.layout_version = 1, wire::Status::BadLayout),
        ] {
            let mut forged = q;
            edit(&mut forged);
            assert_eq!(
                probability(&loaded, &forged, 1 << 20).header.status,
                status as u32
            );
        }
    }
}
