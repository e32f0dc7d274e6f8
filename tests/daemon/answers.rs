//! Answers over IPC and from the command line equal the in-process ones, bit for bit: single,
//! batched (longer than one request, whatever the requests in flight allowed), success
//! probabilities, in spin mode, from 32 client processes, and across a swap of the served file.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use latticedb::integrate::{self, Verdict};
use latticedb::predict::{Predictor, Status as PredictionStatus};
use latticedb_client::{gaussian, Client, ClientError};
use latticedb_ipc_types as wire;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::common::{self, assert_answer, random_errors, Daemon};

#[test]
fn predictions_over_ipc_equal_in_process_ones_bit_for_bit() {
    let daemon = Daemon::start("grasp-3d-42.ldb", "bits", &[]);
    let db = daemon.database();
    let client = daemon.connect();
    let info = client.info().unwrap();
    assert_eq!(info.subtask, "grasp-3d");
    assert_eq!((info.dims, info.output_dims, info.directions), (3, 6, 42));
    assert_eq!(info.scales, db.scales());
    assert_eq!(info.simulations, db.sample_count() as u64, "never refined");
    let errors = random_errors(&db, 2000, 1);
    for e in &errors {
        assert_answer(&db, e, &client.predict(e).unwrap());
    }
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let batch = client.predict_batch(&flat).unwrap();
    assert_eq!(batch.len(), errors.len());
    for (e, p) in errors.iter().zip(&batch) {
        assert_answer(&db, e, p);
    }
    daemon.terminate();
}

/// Every verdict asked per request, alone and in a batch, answers what the library's
/// prediction says of that verdict (the smooth one with the model fitted here).
#[test]
fn each_verdict_asked_over_ipc_is_the_library_one() {
    let daemon = Daemon::start("grasp-3d-42.ldb", "verdicts", &[]);
    let db = daemon.database();
    let client = daemon.connect();
    let model = Predictor::new(&db).fit_smooth().unwrap();
    let library = Predictor::new(&db).with_smooth(&model);
    let errors = random_errors(&db, 300, 9);
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    for verdict in latticedb::predict::Verdict::ALL {
        let code = latticedb::convert::verdict_code(verdict);
        let batch = client.predict_batch_with(&flat, code).unwrap();
        for (e, in_batch) in errors.iter().zip(&batch) {
            let (want, _) = library.predict(e).unwrap();
            let single = client.predict_with(e, code).unwrap();
            assert_eq!((single.verdict, in_batch.verdict), (code, code));
            assert_eq!(
                single.success,
                want.verdict(verdict),
                "{verdict:?} at {e:?}"
            );
            assert_eq!(in_batch.success, single.success, "{verdict:?} at {e:?}");
        }
    }
    assert!(client.predict_with(&errors[0], 99).is_err());
    daemon.terminate();
}

#[test]
fn a_probability_to_a_standard_error_is_one_round_trip_equal_to_integrate_to() {
    let daemon = Daemon::start("grasp-3d-42.ldb", "bitsse", &[]);
    let db = daemon.database();
    let client = daemon.connect();
    let cov = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4];
    // The daemon grows the directions itself, in one round trip, to the
    // answer `integrate_to` gives in process.
    let asked = 0.002;
    let over_ipc = client
        .success_probability(&latticedb_client::gaussian_to(&[0.0; 3], &cov, asked).unwrap())
        .unwrap();
    let local = integrate::integrate_to(
        &Predictor::new(&db),
        &integrate::Density::Gaussian(integrate::Gaussian::new(&[0.0; 3], &cov).unwrap()),
        &integrate::IntegrationParams {
            samples: integrate::FIRST_SAMPLES,
            ..Default::default()
        },
        asked,
    )
    .unwrap();
    assert_eq!(
        latticedb_client::FIRST_SAMPLES,
        integrate::FIRST_SAMPLES as u64
    );
    assert!(over_ipc.standard_error <= asked, "{over_ipc:?}");
    assert_eq!(over_ipc.samples, local.samples as u64);
    assert_eq!(over_ipc.probability.to_bits(), local.probability.to_bits());
    assert_eq!(over_ipc.estimator, wire::estimator::DIRECTIONAL);
    daemon.terminate();
}

#[test]
fn probabilities_over_ipc_equal_in_process_ones_bit_for_bit() {
    let daemon = Daemon::start("grasp-3d-42.ldb", "bitsp", &[]);
    let db = daemon.database();
    let client = daemon.connect();
    let errors = random_errors(&db, 2000, 1);
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    // Success probability over IPC equals the in-process integration.
    let cov = [1e-4, 0.0, 0.0, 0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4];
    let over_ipc = client
        .success_probability(&gaussian(&[0.0; 3], &cov, 1 << 14).unwrap())
        .unwrap();
    let local = integrate::integrate(
        &Predictor::new(&db),
        &integrate::Density::Gaussian(integrate::Gaussian::new(&[0.0; 3], &cov).unwrap()),
        &integrate::IntegrationParams {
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
                integrate::integrate_empirical(&predictor, 3, &flat, local_verdict).unwrap();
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
    let db = daemon.database();
    let errors = random_errors(&db, 64, 5);
    let stop = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        let busy = scope.spawn(|| {
            let client = daemon.connect();
            let mut answered = 0u64;
            while !stop.load(std::sync::atomic::Ordering::Relaxed) {
                assert_answer(&db, &errors[0], &client.predict(&errors[0]).unwrap());
                answered += 1;
            }
            answered
        });
        let client = daemon.connect();
        for (i, e) in errors.iter().enumerate() {
            assert_answer(&db, e, &client.predict(e).unwrap());
            if i % 8 == 0 {
                assert_eq!(client.info().unwrap().directions, 42);
                let batch = client.predict_batch(&errors[i..i + 8].concat()).unwrap();
                for (e, p) in errors[i..i + 8].iter().zip(&batch) {
                    assert_answer(&db, e, p);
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
    latticedb::convert::criterion_from_wire(c, 6)
        .unwrap()
        .expect("not the recorded criterion")
}

#[test]
fn thirty_two_concurrent_client_processes_get_their_own_answers() {
    let daemon = Daemon::start("place-2d-12.ldb", "many", &[]);
    let db = daemon.database();
    daemon.connect(); // wait until it serves
    let errors = random_errors(&db, 32, 7);
    let children: Vec<(Vec<f64>, Child)> = errors
        .into_iter()
        .map(|e| {
            let arg = format!("{},{}", e[0], e[1]);
            let child = Command::new(common::bin())
                .args(["query", &daemon.name, "--json", "--error", &arg])
                .stdout(Stdio::piped())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            (e, child)
        })
        .collect();
    for (e, child) in children {
        let v = common::json(child.wait_with_output().unwrap());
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
    common::write_generation(&daemon.path, &daemon.database(), 2);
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
        let db = daemon.database();
        let client = daemon.connect();
        let errors = random_errors(&db, 3 * wire::BATCH_CAPACITY + 17, 3);
        let flat: Vec<f64> = errors.iter().flatten().copied().collect();
        for _ in 0..3 {
            let batch = client.predict_batch(&flat).unwrap();
            assert_eq!(batch.len(), errors.len(), "{extra:?}");
            for (e, p) in errors.iter().zip(&batch) {
                assert_answer(&db, e, p);
            }
        }
        daemon.terminate();
    }
}

#[test]
fn connecting_to_an_unserved_database_is_a_clear_error() {
    let name = common::unique("nobody");
    match Client::connect_with_timeout(&name, Duration::from_millis(200)) {
        Err(e @ ClientError::NotServed { .. }) => {
            assert!(e.to_string().contains("latticedb serve"), "{e}")
        }
        other => panic!("{other:?}"),
    }
}

/// `latticedb probability` with `density` (and a user criterion, 8192 samples) asked of the
/// daemon by name and of its file, as JSON.
fn served_and_local(daemon: &Daemon, density: &[&str]) -> (serde_json::Value, serde_json::Value) {
    let criterion =
        r#"{"bounds": {"box": {"lower": [-1, -0.001, -1, -1, -1], "upper": [1, 0.001, 1, 1, 1]}}}"#;
    let run_with = |file: &str| -> serde_json::Value {
        let mut a = vec!["probability", file, "--json", "--samples", "8192"];
        a.extend(density);
        a.extend(["--criterion", criterion]);
        common::json(common::run(&a))
    };
    let served = run_with(&daemon.name);
    assert_eq!(served["served_by"], "daemon");
    (served, run_with(daemon.path.to_str().unwrap()))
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
    let (served, local) = served_and_local(&daemon, &["--sigma", "0.004,0.004"]);
    assert_eq!(served["probability"], local["probability"]);
    assert_eq!(served["standard_error"], local["standard_error"]);
    let (served, local) = served_and_local(&daemon, &["--empirical", rows.to_str().unwrap()]);
    assert_eq!(served["samples"], 3000);
    assert_eq!(served["probability"], local["probability"]);
    assert_eq!(served["mass_beyond"], local["mass_beyond"]);
    daemon.terminate();
}

#[test]
fn the_command_line_sends_a_daemon_weighted_particles_in_chunks() {
    let daemon = Daemon::start("place-2d-12.ldb", "clip", &[]);
    daemon.connect();
    let dir = tempfile::tempdir().unwrap();
    // A weighted particle set (a third of the weights 0, more rows than one chunk holds):
    // sent in chunks and combined by their sums of weights, as the library weighs the set.
    let particles = dir.path().join("particles.csv");
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let text: Vec<String> = (0..3000)
        .map(|i| {
            let w = if i % 3 == 0 {
                0.0
            } else {
                rng.gen_range(0.0..5.0)
            };
            let (a, b) = (rng.gen_range(-0.02..0.02), rng.gen_range(-0.02..0.02));
            format!("{a},{b},{w}")
        })
        .collect();
    std::fs::write(&particles, text.join("\n")).unwrap();
    let weighted = ["--empirical", particles.to_str().unwrap(), "--weighted"];
    let (served, local) = served_and_local(&daemon, &weighted);
    assert_eq!(served["samples"], 3000);
    for field in ["probability", "standard_error", "mass_beyond"] {
        let (s, l) = (
            served[field].as_f64().unwrap(),
            local[field].as_f64().unwrap(),
        );
        assert!(
            (s - l).abs() <= 1e-12,
            "{field}: {s} served, {l} in process"
        );
    }
    assert!(local["probability"].as_f64().unwrap() > 0.0);
    daemon.terminate();
}

#[test]
fn the_command_line_sends_a_daemon_a_mixture() {
    let daemon = Daemon::start("place-2d-12.ldb", "clim", &[]);
    daemon.connect();
    let dir = tempfile::tempdir().unwrap();
    // A Gaussian mixture: one request, answered as the library integrates it, bit for bit; more
    // components than a request holds are refused with the limit.
    let mix = dir.path().join("mix.json");
    std::fs::write(
        &mix,
        r#"[{"weight": 2, "mean": [0.002, 0], "sigma": [0.004]},
            {"weight": 1, "mean": [-0.003, 0.001], "cov": [1e-5, 0, 0, 2e-5]}]"#,
    )
    .unwrap();
    let mixture = ["--mixture", mix.to_str().unwrap()];
    let (served, local) = served_and_local(&daemon, &mixture);
    assert_eq!(served["probability"], local["probability"]);
    assert_eq!(served["standard_error"], local["standard_error"]);
    let nine: Vec<String> = (0..9)
        .map(|_| r#"{"weight": 1, "sigma": [0.004]}"#.to_string())
        .collect();
    std::fs::write(&mix, format!("[{}]", nine.join(","))).unwrap();
    let refused = common::failed(common::run(&[
        "probability",
        &daemon.name,
        "--mixture",
        mix.to_str().unwrap(),
    ]));
    assert!(refused.contains("at most 8 fit a request"), "{refused}");
    daemon.terminate();
}

#[test]
fn the_command_line_asks_a_daemon_to_a_standard_error() {
    let daemon = Daemon::start("place-2d-12.ldb", "clise", &[]);
    daemon.connect();
    let path = daemon.path.to_str().unwrap();
    // To a standard error: one request, which the daemon grows as `integrate_to` does here.
    let precise = |file: &str| {
        common::json(common::run(&[
            "probability",
            file,
            "--json",
            "--sigma",
            "0.004,0.004",
            "--standard-error",
            "0.002",
        ]))
    };
    let (served, local) = (precise(&daemon.name), precise(path));
    assert_eq!(served["served_by"], "daemon");
    assert_eq!(served["probability"], local["probability"]);
    assert_eq!(served["samples"], local["samples"]);
    assert!(
        served["standard_error"].as_f64().unwrap() <= 0.002,
        "{served}"
    );
    for bad in ["0", "-0.001", "nan"] {
        let refused = common::failed(common::run(&[
            "probability",
            &daemon.name,
            "--sigma",
            "0.004",
            "--standard-error",
            bad,
        ]));
        assert!(refused.contains("must be a positive number"), "{refused}");
    }
    daemon.terminate();
}

/// `serve --realtime-priority`: where the priority can be had (root, CAP_SYS_NICE), the thread
/// that answers predictions runs at it (`SCHED_FIFO`) and answers as any daemon; where it
/// cannot, `serve` refuses before serving, saying what is needed. Spin mode and priorities out
/// of range are refused either way.
#[test]
fn a_realtime_daemon_answers_at_its_priority_or_says_what_it_needs() {
    let file = common::shipped("place-2d-12.ldb");
    for (extra, expected) in [
        (
            vec!["--realtime-priority", "0"],
            "priorities run from 1 to 99",
        ),
        (
            vec!["--realtime-priority", "10", "--wait", "spin"],
            "only in events mode",
        ),
    ] {
        let mut args = vec!["serve", common::s(&file)];
        args.extend(extra);
        common::bounded(&args, None, Duration::from_secs(20)).refused(expected, 200);
    }
    // A short-lived thread of this test tries the priority the daemon will ask for.
    let trial = std::thread::spawn(|| latticedb::daemon::set_fifo(10).is_ok());
    if !trial.join().unwrap() {
        let args = ["serve", common::s(&file), "--realtime-priority", "10"];
        common::bounded(&args, None, Duration::from_secs(20)).refused("CAP_SYS_NICE", 200);
        return;
    }
    let daemon = Daemon::start(
        "place-2d-12.ldb",
        "realtime",
        &["--realtime-priority", "10"],
    );
    let client = daemon.connect();
    let db = daemon.database();
    for e in random_errors(&db, 200, 7) {
        assert_answer(&db, &e, &client.predict(&e).unwrap());
    }
    // Fields 40 and 41 of /proc/PID/task/TID/stat: the real-time priority and the policy.
    let tasks = format!("/proc/{}/task", daemon.child.id());
    let threads: Vec<(String, String)> = std::fs::read_dir(&tasks)
        .unwrap()
        .map(|t| {
            let dir = t.unwrap().path();
            let comm = std::fs::read_to_string(dir.join("comm")).unwrap();
            let stat = std::fs::read_to_string(dir.join("stat")).unwrap();
            let after_name = &stat[stat.rfind(')').unwrap() + 2..];
            let fields: Vec<&str> = after_name.split_whitespace().collect();
            // Fields from the third on: 40 is index 37, 41 is index 38.
            (
                comm.trim().to_string(),
                format!("{} {}", fields[37], fields[38]),
            )
        })
        .collect();
    let fifo = libc::SCHED_FIFO.to_string();
    let cheap: Vec<_> = threads
        .iter()
        .filter(|(c, _)| c == "latticedb-cheap")
        .collect();
    assert_eq!(cheap.len(), 1, "{threads:?}");
    assert_eq!(cheap[0].1, format!("10 {fifo}"), "{threads:?}");
    assert!(
        threads
            .iter()
            .filter(|(c, _)| c != "latticedb-cheap")
            .all(|(_, p)| !p.ends_with(&format!(" {fifo}"))),
        "only the prediction thread runs at real-time priority: {threads:?}"
    );
    daemon.terminate();
}
