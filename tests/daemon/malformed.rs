//! Malformed requests get their status, never a panic or `Internal`, and the daemon goes on
//! answering: predictions of the wrong dimension or not finite, success probabilities with bad
//! densities, counts or criteria, batches and empirical sets past the limits.

use latticedb::db::Database;
use latticedb_client::{gaussian, Client, ClientError, Status};
use latticedb_ipc_types as wire;

use crate::common::{assert_answer, Daemon};

/// An error that succeeds on the 2D grasp.
const GOOD: [f64; 2] = [0.01, 0.005];

/// A daemon serving the 2D grasp with limits of 100 errors a batch and 4096 samples, the file
/// it serves, and a client.
fn limited(test: &str) -> (Daemon, Database, Client) {
    let daemon = Daemon::start(
        "grasp-2d-12.ldb",
        test,
        &["--max-batch", "100", "--max-samples", "4096"],
    );
    let db = daemon.database();
    let client = daemon.connect();
    (daemon, db, client)
}

/// The status a refused request got.
fn refused<T: std::fmt::Debug>(r: Result<T, ClientError>) -> Status {
    match r {
        Err(ClientError::Refused(s)) => s,
        other => panic!("expected a refusal, got {other:?}"),
    }
}

/// A Gaussian the 2D grasp's daemon accepts.
fn ok_gaussian() -> wire::ProbabilityRequest {
    gaussian(&[0.0; 2], &[1e-4, 0.0, 0.0, 1e-4], 4096).unwrap()
}

/// A criterion of an unknown kind.
fn unknown_criterion() -> wire::Criterion {
    wire::Criterion {
        kind: 9,
        ..ok_gaussian().criterion
    }
}

#[test]
fn malformed_predictions_get_their_status_and_the_daemon_goes_on() {
    let (daemon, db, client) = limited("bad");
    let predict = |e: &[f64]| refused(client.predict(e));
    assert_eq!(predict(&[0.01]), Status::BadDimension);
    assert_eq!(predict(&[0.01, 0.0, 0.0]), Status::BadDimension);
    assert_eq!(predict(&[f64::NAN, 0.0]), Status::NonFinite);
    assert_eq!(predict(&[0.0, f64::INFINITY]), Status::NonFinite);
    // Finite coordinates whose radius overflows in lattice units: the same status, never
    // `Internal` (which only a daemon bug may cause).
    assert_eq!(predict(&[1e300, 1e300]), Status::NonFinite);
    assert_answer(&db, &GOOD, &client.predict(&GOOD).unwrap());
    daemon.terminate();
}

#[test]
fn malformed_probability_requests_get_their_status() {
    let (daemon, db, client) = limited("badp");
    let probability = |r: wire::ProbabilityRequest| refused(client.success_probability(&r));
    let ok = ok_gaussian();
    let not_pd = gaussian(&[0.0; 2], &[1e-4, 2e-4, 2e-4, 1e-4], 4096).unwrap();
    assert_eq!(probability(not_pd), Status::NotPositiveDefinite);
    assert_eq!(
        probability(wire::ProbabilityRequest { samples: 0, ..ok }),
        Status::OverLimit
    );
    assert_eq!(
        probability(wire::ProbabilityRequest {
            samples: u64::MAX,
            ..ok
        }),
        Status::OverLimit
    );
    let unknown = wire::ProbabilityRequest {
        criterion: unknown_criterion(),
        ..ok
    };
    assert_eq!(probability(unknown), Status::UnknownCriterion);
    let mut inverted = ok;
    inverted.criterion.kind = 2;
    inverted.criterion.a = [1.0; wire::MAX_OUTPUTS];
    inverted.criterion.b = [-1.0; wire::MAX_OUTPUTS];
    assert_eq!(probability(inverted), Status::UnknownCriterion);
    assert_eq!(
        probability(wire::ProbabilityRequest { dims: 3, ..ok }),
        Status::BadDimension
    );
    assert_eq!(
        probability(wire::ProbabilityRequest { density: 7, ..ok }),
        Status::BadRequest
    );
    let mut nan = ok;
    nan.mean[0] = f64::NAN;
    assert_eq!(probability(nan), Status::NonFinite);
    // A standard error that is no number, negative, or beyond reach of the daemon's maximum of
    // samples.
    for (standard_error, status) in [
        (f64::NAN, Status::NonFinite),
        (f64::INFINITY, Status::NonFinite),
        (-0.001, Status::BadRequest),
        (1e-12, Status::OverLimit),
    ] {
        let asked = wire::ProbabilityRequest {
            standard_error,
            ..ok
        };
        assert_eq!(
            probability(asked),
            status,
            "standard error {standard_error}"
        );
    }
    // A user criterion that is valid is answered, and cannot raise the probability.
    let base = client.success_probability(&ok).unwrap();
    let mut strict = ok;
    strict.criterion = wire::Criterion {
        kind: 2,
        required_flags: 1,
        forbidden_flags: 2,
        reserved: 0,
        a: [-0.005; wire::MAX_OUTPUTS],
        b: [0.005; wire::MAX_OUTPUTS],
    };
    let strict = client.success_probability(&strict).unwrap();
    assert!(
        strict.probability <= base.probability,
        "{strict:?} vs {base:?}"
    );

    assert_answer(&db, &GOOD, &client.predict(&GOOD).unwrap());
    daemon.terminate();
}

#[test]
fn batches_and_empirical_sets_past_the_limits_get_their_status() {
    let (daemon, db, client) = limited("badb");
    let good = GOOD;
    // Batches: over the limit is refused as a whole; at the limit it is answered.
    let over: Vec<f64> = (0..101).flat_map(|_| good).collect();
    match client.predict_batch(&over) {
        Err(ClientError::Refused(Status::OverLimit)) => {}
        other => panic!("{other:?}"),
    }
    let at: Vec<f64> = (0..100).flat_map(|_| good).collect();
    assert_eq!(client.predict_batch(&at).unwrap().len(), 100);

    // Empirical sets: non-finite samples, bad codes and criteria, too many samples.
    let empirical = |samples: &[f64], verdict: u32, criterion: &wire::Criterion| {
        refused(client.success_probability_empirical(samples, verdict, criterion))
    };
    let recorded = wire::Criterion::RECORDED;
    assert_eq!(
        empirical(&[0.0, f64::NAN], wire::verdict::INTERPOLATED, &recorded),
        Status::NonFinite
    );
    assert_eq!(empirical(&at, 9, &recorded), Status::BadRequest);
    assert_eq!(
        empirical(&at, wire::verdict::INTERPOLATED, &unknown_criterion()),
        Status::UnknownCriterion
    );
    // A set larger than a request holds goes in chunks, combined exactly.
    let many: Vec<f64> = (0..5000).flat_map(|_| good).collect();
    let p = client
        .success_probability_empirical(&many, wire::verdict::INTERPOLATED, &recorded)
        .unwrap();
    assert_eq!((p.samples, p.probability), (5000, 1.0));
    assert!(matches!(
        client.success_probability_empirical(&[0.0; 3], wire::verdict::INTERPOLATED, &recorded),
        Err(ClientError::BadInput(_))
    ));
    let p = client
        .success_probability_empirical(&at, wire::verdict::INTERPOLATED, &recorded)
        .unwrap();
    assert_eq!(p.samples, 100);
    assert_eq!(
        p.probability, 1.0,
        "the nominal-ish error {good:?} succeeds"
    );
    assert_answer(&db, &good, &client.predict(&good).unwrap());
    daemon.terminate();
}
