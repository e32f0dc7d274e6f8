//! The daemon as a separate process, clients in this process and in further processes:
//! predictions equal the in-process ones bit for bit, concurrent client processes get their own
//! answers, malformed requests get their status while the daemon goes on, a replaced file is
//! swapped in, and a daemon killed with SIGKILL is replaced by a new one cleanly.
//!
//! Every test serves its own copy of a shipped database under a unique name, so parallel tests
//! and leftovers of crashed runs cannot collide in /dev/shm.

mod common;

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use latticedb::db::{self, Database};
use latticedb::integrate::Verdict;
use latticedb::predict::{Predictor, Status as PredictionStatus};
use latticedb_client::{gaussian, Client, ClientError, Status};
use latticedb_ipc_types as wire;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use common::Daemon;

fn random_errors(db: &Database, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            db.scales()
                .iter()
                .map(|s| s * rng.gen_range(-4.0..4.0))
                .collect()
        })
        .collect()
}

fn assert_same(db: &Database, error: &[f64], got: &latticedb_client::Prediction) {
    let (p, e_y) = Predictor::new(db).predict(error).unwrap();
    assert_eq!(got.known, p.status == PredictionStatus::Ok);
    assert_eq!(got.success_conservative, p.success_conservative);
    assert_eq!(got.cell, p.cell);
    assert_eq!(
        got.margin_lattice_units.to_bits(),
        p.margin_lattice_units.to_bits()
    );
    assert_eq!(
        got.boundary_radius_lattice_units.to_bits(),
        p.boundary_radius_lattice_units.to_bits()
    );
    if got.known {
        assert_eq!(got.success, p.success);
        assert_eq!(
            got.success_interpolated.to_bits(),
            p.success_interpolated.to_bits()
        );
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(got.e_y()), bits(&e_y));
    }
    assert_eq!(got.generation, db.generation());
}

#[test]
fn predictions_over_ipc_equal_in_process_ones_bit_for_bit() {
    let daemon = Daemon::start("grasp-3d-42.ldb", "bits", &[]);
    let db = Database::open(&daemon.path).unwrap();
    let client = daemon.connect();
    let info = client.info().unwrap();
    assert_eq!(info.subtask, "grasp-3d");
    assert_eq!((info.dims, info.output_dims, info.directions), (3, 6, 42));
    assert_eq!(info.scales, db.scales());
    assert_eq!(info.simulations, db.sample_count() as u64, "never refined");
    let errors = random_errors(&db, 2000, 1);
    for e in &errors {
        assert_same(&db, e, &client.predict(e).unwrap());
    }
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let batch = client.predict_batch(&flat).unwrap();
    assert_eq!(batch.len(), errors.len());
    for (e, p) in errors.iter().zip(&batch) {
        assert_same(&db, e, p);
    }
    // Success probability over IPC equals the in-process integration.
    let cov = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4];
    let over_ipc = client
        .success_probability(&gaussian(&[0.0; 3], &cov, 1 << 14).unwrap())
        .unwrap();
    let local = latticedb::integrate::integrate(
        &Predictor::new(&db),
        &latticedb::integrate::Density::Gaussian(
            latticedb::integrate::Gaussian::new(&[0.0; 3], &cov).unwrap(),
        ),
        &latticedb::integrate::IntegrationParams {
            samples: 1 << 14,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(over_ipc.probability.to_bits(), local.probability.to_bits());
    assert_eq!(
        over_ipc.standard_error.to_bits(),
        local.standard_error.to_bits()
    );
    // An empirical set (read by the daemon in the client's shared memory) likewise, under both
    // verdicts and a user criterion.
    let criterion = wire::Criterion {
        kind: 2,
        required_flags: 0,
        forbidden_flags: 0,
        reserved: 0,
        a: [-0.01; wire::MAX_OUTPUTS],
        b: [0.01; wire::MAX_OUTPUTS],
    };
    let table =
        latticedb::criterion::SuccessTable::for_database(&latticedb_criterion_of(&criterion), &db)
            .unwrap();
    for (verdict, local_verdict) in [
        (wire::verdict::INTERPOLATED, Verdict::Interpolated),
        (wire::verdict::CONSERVATIVE, Verdict::Conservative),
    ] {
        for (wire_criterion, predictor) in [
            (wire::Criterion::RECORDED, Predictor::new(&db)),
            (
                criterion,
                Predictor::new(&db).with_criterion(&table).unwrap(),
            ),
        ] {
            let over_ipc = client
                .success_probability_empirical(&flat, verdict, &wire_criterion)
                .unwrap();
            let local =
                latticedb::integrate::integrate_empirical(&predictor, 3, &flat, local_verdict)
                    .unwrap();
            assert_eq!(over_ipc.samples, errors.len() as u64);
            assert_eq!(over_ipc.probability.to_bits(), local.probability.to_bits());
            assert_eq!(over_ipc.mass_beyond.to_bits(), local.mass_beyond.to_bits());
        }
    }
    daemon.terminate();
}

#[test]
fn a_spinning_daemon_answers_every_service() {
    // In spin mode the daemon busy-polls its services instead of sleeping on the doorbells
    // (the other tests serve in events mode): every service must be answered, interleaved. It
    // looks at predict in every round and at info and batch in every eighth, so a second
    // client predicting without pause must not keep them from being answered.
    let daemon = Daemon::start("grasp-3d-42.ldb", "spin", &["--wait", "spin"]);
    let db = Database::open(&daemon.path).unwrap();
    let errors = random_errors(&db, 64, 5);
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        let busy = scope.spawn(|| {
            let client = daemon.connect();
            let mut answered = 0u64;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                assert_same(&db, &errors[0], &client.predict(&errors[0]).unwrap());
                answered += 1;
            }
            answered
        });
        let client = daemon.connect();
        for (i, e) in errors.iter().enumerate() {
            assert_same(&db, e, &client.predict(e).unwrap());
            if i % 8 == 0 {
                assert_eq!(client.info().unwrap().directions, 42);
                let batch = client.predict_batch(&errors[i..i + 8].concat()).unwrap();
                for (e, p) in errors[i..i + 8].iter().zip(&batch) {
                    assert_same(&db, e, p);
                }
                let cov = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4];
                let p = client
                    .success_probability(&gaussian(&[0.0; 3], &cov, 1 << 10).unwrap())
                    .unwrap();
                assert!((0.0..=1.0).contains(&p.probability));
            }
        }
        stop.store(true, std::sync::atomic::Ordering::Relaxed);
        assert!(busy.join().unwrap() > 0);
    });
    daemon.terminate();
}

/// The in-process criterion the wire criterion of kind 2 stands for (3D grasp: 6 outputs).
fn latticedb_criterion_of(c: &wire::Criterion) -> latticedb::criterion::Criterion {
    latticedb::wire::criterion_from_wire(c, 6)
        .unwrap()
        .expect("not the recorded criterion")
}

#[test]
fn malformed_requests_get_their_status_and_the_daemon_goes_on() {
    let daemon = Daemon::start(
        "grasp-2d-12.ldb",
        "bad",
        &["--max-batch", "100", "--max-samples", "4096"],
    );
    let db = Database::open(&daemon.path).unwrap();
    let client = daemon.connect();
    let good = [0.01, 0.005];
    let refused = |r: Result<latticedb_client::Prediction, ClientError>| match r {
        Err(ClientError::Refused(s)) => s,
        other => panic!("expected a refusal, got {other:?}"),
    };
    assert_eq!(refused(client.predict(&[0.01])), Status::BadDimension);
    assert_eq!(
        refused(client.predict(&[0.01, 0.0, 0.0])),
        Status::BadDimension
    );
    assert_eq!(refused(client.predict(&[f64::NAN, 0.0])), Status::NonFinite);
    assert_eq!(
        refused(client.predict(&[0.0, f64::INFINITY])),
        Status::NonFinite
    );
    // Finite coordinates whose radius overflows in lattice units: the same status, never
    // `Internal` (which only a daemon bug may cause).
    assert_eq!(refused(client.predict(&[1e300, 1e300])), Status::NonFinite);
    assert_same(&db, &good, &client.predict(&good).unwrap());

    let probability = |r: wire::ProbabilityRequest| match client.success_probability(&r) {
        Err(ClientError::Refused(s)) => s,
        other => panic!("expected a refusal, got {other:?}"),
    };
    let ok = gaussian(&[0.0; 2], &[1e-4, 0.0, 0.0, 1e-4], 4096).unwrap();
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
    let mut unknown = ok;
    unknown.criterion.kind = 9;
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

    // Batches: over the limit is refused as a whole; at the limit it is answered.
    let over: Vec<f64> = (0..101).flat_map(|_| good).collect();
    match client.predict_batch(&over) {
        Err(ClientError::Refused(Status::OverLimit)) => {}
        other => panic!("{other:?}"),
    }
    let at: Vec<f64> = (0..100).flat_map(|_| good).collect();
    assert_eq!(client.predict_batch(&at).unwrap().len(), 100);

    // Empirical sets: non-finite samples, bad codes and criteria, too many samples.
    let empirical = |samples: &[f64], verdict: u32, criterion: &wire::Criterion| match client
        .success_probability_empirical(samples, verdict, criterion)
    {
        Err(ClientError::Refused(s)) => s,
        other => panic!("expected a refusal, got {other:?}"),
    };
    let recorded = wire::Criterion::RECORDED;
    assert_eq!(
        empirical(&[0.0, f64::NAN], wire::verdict::INTERPOLATED, &recorded),
        Status::NonFinite
    );
    assert_eq!(empirical(&at, 9, &recorded), Status::BadRequest);
    assert_eq!(
        empirical(&at, wire::verdict::INTERPOLATED, &unknown.criterion),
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
    assert_same(&db, &good, &client.predict(&good).unwrap());
    daemon.terminate();
}

#[test]
fn thirty_two_concurrent_client_processes_get_their_own_answers() {
    let daemon = Daemon::start("place-2d-12.ldb", "many", &[]);
    let db = Database::open(&daemon.path).unwrap();
    daemon.connect(); // wait until it serves
    let errors = random_errors(&db, 32, 7);
    let children: Vec<(Vec<f64>, Child)> = errors
        .into_iter()
        .map(|e| {
            let arg = format!("{},{}", e[0], e[1]);
            let child = Command::new(env!("CARGO_BIN_EXE_latticedb"))
                .args(["query", &daemon.name, "--json", "--error", &arg])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            (e, child)
        })
        .collect();
    for (e, child) in children {
        let out = child.wait_with_output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["served_by"], "daemon");
        let (p, e_y) = Predictor::new(&db).predict(&e).unwrap();
        assert_eq!(v["success_conservative"], p.success_conservative);
        assert_eq!(
            v["margin"].as_f64().unwrap().to_bits(),
            p.margin_lattice_units.to_bits()
        );
        if p.status == PredictionStatus::Ok {
            let got: Vec<f64> = v["e_y"]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            assert_eq!(got, e_y);
        }
    }
    daemon.terminate();
}

#[test]
fn a_replaced_database_is_swapped_in_between_requests() {
    let daemon = Daemon::start("grasp-2d-6.ldb", "swap", &["--watch-interval-ms", "50"]);
    let client = daemon.connect();
    let e = [0.01, 0.0];
    assert_eq!(client.predict(&e).unwrap().generation, 1);
    // A new generation written atomically over the served file, as refinement does.
    let db = Database::open(&daemon.path).unwrap();
    let mut contents = db::Contents::from_database(&db);
    contents.metadata.generation = 2;
    drop(db);
    db::write_atomic(&daemon.path, &contents).unwrap();
    let started = Instant::now();
    loop {
        // Keep asking while the swap happens: every request must be answered.
        let p = client.predict(&e).unwrap();
        if p.generation == 2 {
            break;
        }
        assert!(started.elapsed() < Duration::from_secs(20), "no swap");
    }
    assert_eq!(client.info().unwrap().generation, 2);
    daemon.terminate();
}

/// A batch longer than one request is sent as several, kept in flight together, and answered
/// in order; a daemon that admits a single request in flight per client gets them one at a
/// time, with the same answers.
#[test]
fn a_long_batch_is_answered_in_order_whatever_the_requests_in_flight_allowed() {
    for (test, extra) in [
        ("inflight", &[][..]),
        ("inflight1", &["--max-active-requests", "1"][..]),
    ] {
        let daemon = Daemon::start("grasp-2d-12.ldb", test, extra);
        let db = Database::open(&daemon.path).unwrap();
        let client = daemon.connect();
        let errors = random_errors(&db, 3 * wire::BATCH_CAPACITY + 17, 3);
        let flat: Vec<f64> = errors.iter().flatten().copied().collect();
        for _ in 0..3 {
            let batch = client.predict_batch(&flat).unwrap();
            assert_eq!(batch.len(), errors.len(), "{extra:?}");
            for (e, p) in errors.iter().zip(&batch) {
                assert_same(&db, e, p);
            }
        }
        daemon.terminate();
    }
}

/// A long batch (several requests in flight) is answered in full and in order by a daemon
/// started again after a kill: sent at once (the new daemon takes over the services the
/// client still holds), and sent while no daemon runs (unanswered past `RESEND_AFTER`, the
/// rest goes to a fresh connection once the new daemon serves).
#[test]
fn a_long_batch_rides_through_a_daemon_restart() {
    let mut daemon = Daemon::start("grasp-2d-12.ldb", "batchrestart", &[]);
    let db = Database::open(&daemon.path).unwrap();
    let client = daemon.connect();
    let errors = random_errors(&db, 2 * wire::BATCH_CAPACITY + 5, 4);
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let check = |batch: Vec<latticedb_client::Prediction>| {
        assert_eq!(batch.len(), errors.len());
        for (e, p) in errors.iter().zip(&batch) {
            assert_same(&db, e, p);
        }
    };
    check(client.predict_batch(&flat).unwrap());
    daemon.kill_hard();
    daemon.restart(&[]);
    check(client.predict_batch(&flat).unwrap());

    daemon.kill_hard();
    let started = Instant::now();
    let batch = std::thread::scope(|scope| {
        let restarter = scope.spawn(|| {
            std::thread::sleep(latticedb_client::RESEND_AFTER + Duration::from_millis(500));
            daemon.restart(&[]);
        });
        let batch = client.predict_batch(&flat);
        restarter.join().unwrap();
        batch
    });
    assert!(started.elapsed() > latticedb_client::RESEND_AFTER);
    check(batch.unwrap());
    daemon.terminate();
}

#[test]
fn a_daemon_killed_with_sigkill_is_replaced_cleanly() {
    let mut daemon = Daemon::start("place-2d-6.ldb", "kill", &[]);
    let db = Database::open(&daemon.path).unwrap();
    let e = [0.002, -0.001];
    assert_same(&db, &e, &daemon.connect().predict(&e).unwrap());
    daemon.child.kill().unwrap(); // SIGKILL: no cleanup
    daemon.child.wait().unwrap();
    daemon.child = Daemon::spawn(&daemon.path, &[]);
    let client = daemon.connect();
    assert_same(&db, &e, &client.predict(&e).unwrap());
    daemon.terminate();
}

/// A daemon killed while it created its services (2 of 25 killed at random during start-up)
/// left their iceoryx2 configuration unfinished, and every later start failed with
/// `HangsInCreation` until someone deleted the files. Planted here as a kill leaves them
/// (owner read-write, older than iceoryx2's creation timeout), for a request-response service
/// and an event service of the daemon: it starts and answers.
#[test]
fn a_daemon_killed_while_creating_its_services_starts_again() {
    use iceoryx2::prelude::*;
    use iceoryx2::service::service_hash::ServiceHash;
    use std::os::unix::ffi::OsStrExt;
    use std::os::unix::fs::PermissionsExt;

    let dir = tempfile::tempdir().unwrap();
    let name = common::unique("hanging");
    let path = dir.path().join(format!("{name}.ldb"));
    std::fs::copy(common::shipped("place-2d-6.ldb"), &path).unwrap();
    let config = Config::global_config();
    let services = std::path::PathBuf::from(std::ffi::OsStr::from_bytes(
        config.global.service_dir().as_bytes(),
    ));
    std::fs::create_dir_all(&services).unwrap();
    let mut planted = Vec::new();
    for (kind, pattern) in [
        ("predict", MessagingPattern::RequestResponse),
        ("doorbell", MessagingPattern::Event),
    ] {
        let service = ServiceName::new(&wire::service_name(&name, kind)).unwrap();
        let hash = ServiceHash::new::<
            <ipc::Service as iceoryx2::service::Service>::ServiceNameHasher,
        >(&service, pattern);
        let file = services.join(format!(
            "{}{}{}",
            config.global.prefix,
            hash.as_str(),
            config.global.service.static_config_storage_suffix
        ));
        let f = std::fs::File::create(&file).unwrap();
        f.set_modified(std::time::SystemTime::now() - Duration::from_secs(10))
            .unwrap();
        std::fs::set_permissions(&file, std::fs::Permissions::from_mode(0o600)).unwrap();
        planted.push(file);
    }
    let daemon = Daemon::serving(dir, path, &[]);
    let db = Database::open(&daemon.path).unwrap();
    let e = [0.002, -0.001];
    assert_same(&db, &e, &daemon.connect().predict(&e).unwrap());
    daemon.terminate();
    for file in planted {
        assert!(
            !file.exists(),
            "{file:?} is the new service's, removed with it"
        );
    }
}

#[test]
fn connecting_to_an_unserved_database_is_a_clear_error() {
    let name = format!("t{}-nobody", std::process::id());
    match Client::connect_with_timeout(&name, Duration::from_millis(200)) {
        Err(e @ ClientError::NotServed { .. }) => {
            assert!(e.to_string().contains("latticedb serve"), "{e}")
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn clients_killed_mid_request_do_not_disturb_the_others_and_are_reclaimed() {
    // The daemon allows 8 clients per service; 12 clients killed with SIGKILL while asking in a
    // loop must not use up those places, and a client that keeps asking sees correct answers.
    let daemon = Daemon::start("grasp-2d-12.ldb", "killed", &["--max-clients", "8"]);
    let db = Database::open(&daemon.path).unwrap();
    let client = daemon.connect();
    let e = [0.01, 0.005];
    for round in 0..12 {
        let mut victim = Command::new(env!("CARGO_BIN_EXE_latticedb"))
            .args([
                "query",
                &daemon.name,
                "--error",
                "0.002,0.001",
                "--repeat",
                "100000000",
            ])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Let it connect and send requests, answering ours meanwhile.
        let started = Instant::now();
        while started.elapsed() < Duration::from_millis(150) {
            assert_same(&db, &e, &client.predict(&e).unwrap());
        }
        assert!(
            victim.try_wait().unwrap().is_none(),
            "round {round}: the victim stopped"
        );
        victim.kill().unwrap();
        victim.wait().unwrap();
        assert_same(&db, &e, &client.predict(&e).unwrap());
    }
    // Places were reclaimed: new clients can still connect and be answered.
    for _ in 0..6 {
        let other = Client::connect_with_timeout(&daemon.name, Duration::from_secs(20)).unwrap();
        assert_same(&db, &e, &other.predict(&e).unwrap());
    }
    daemon.terminate();
}

#[test]
fn the_command_line_asks_a_daemon_when_given_a_name() {
    let daemon = Daemon::start("place-2d-12.ldb", "cli", &[]);
    daemon.connect();
    let dir = tempfile::tempdir().unwrap();
    let rows = dir.path().join("errors.csv");
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let text: Vec<String> = (0..3000)
        .map(|_| {
            format!(
                "{},{}",
                rng.gen_range(-0.02..0.02),
                rng.gen_range(-0.02..0.02)
            )
        })
        .collect();
    std::fs::write(&rows, text.join("\n")).unwrap();
    let run_with = |file: &str, density: &[&str]| -> serde_json::Value {
        let out = Command::new(env!("CARGO_BIN_EXE_latticedb"))
            .args(["probability", file, "--json", "--samples", "8192"])
            .args(density)
            .args(["--criterion", r#"{"bounds": {"box": {"lower": [-1, -0.001, -1, -1, -1], "upper": [1, 0.001, 1, 1, 1]}}}"#])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).unwrap()
    };
    let path = daemon.path.to_str().unwrap();
    let gaussian = ["--sigma", "0.004,0.004"];
    let served = run_with(&daemon.name, &gaussian);
    let local = run_with(path, &gaussian);
    assert_eq!(served["served_by"], "daemon");
    assert_eq!(served["probability"], local["probability"]);
    assert_eq!(served["standard_error"], local["standard_error"]);
    let empirical = ["--empirical", rows.to_str().unwrap()];
    let served = run_with(&daemon.name, &empirical);
    let local = run_with(path, &empirical);
    assert_eq!(served["served_by"], "daemon");
    assert_eq!(served["samples"], 3000);
    assert_eq!(served["probability"], local["probability"]);
    assert_eq!(served["mass_beyond"], local["mass_beyond"]);
    daemon.terminate();
}
