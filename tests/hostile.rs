//! The daemon against clients that lie, files changed under it, and load past its limits, as an
//! attacker or a careless administrator would try it: forged counts and iceoryx2 header fields
//! get an error status while other clients' answers stay bit-identical; a served file written
//! in place, truncated and deleted changes no answer until a valid file is renamed in; FIFOs,
//! directories and devices are refused at once; 100 clients against 64 places get 64 served
//! (busy, on a small host, yet keeping their places) and 36 told the daemon is full; a running
//! client rides through a daemon restart.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::{failed, ok, run, s, Daemon};
use iceoryx2::prelude::*;
use latticedb::db::{self, Contents, Database};
use latticedb::predict::Predictor;
use latticedb_client::Client;
use latticedb_ipc_types as wire;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Errors inside the 3D grasp's region and around it (metres).
fn errors(db: &Database, n: usize, seed: u64) -> Vec<Vec<f64>> {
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

/// What a client answer must equal: the in-process prediction, bit for bit.
fn same(db: &Database, error: &[f64], got: &latticedb_client::Prediction) -> bool {
    let (p, e_y) = Predictor::new(db).predict(error).unwrap();
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    got.known == (p.status == latticedb::predict::Status::Ok)
        && got.success == p.success
        && got.success_conservative == p.success_conservative
        && got.margin_lattice_units.to_bits() == p.margin_lattice_units.to_bits()
        && got.cell == p.cell
        && (!got.known || bits(got.e_y()) == bits(&e_y))
        && got.generation == db.generation()
}

/// Clients in threads that predict `errors` in a loop (single and batched) until `stop`,
/// returning how many answers they checked; any answer that differs from `db`'s fails.
fn honest_clients(
    name: &str,
    db: Arc<Database>,
    errors: Arc<Vec<Vec<f64>>>,
    count: usize,
    stop: Arc<AtomicBool>,
) -> Vec<std::thread::JoinHandle<usize>> {
    (0..count)
        .map(|t| {
            let (name, db, errors, stop) = (
                name.to_string(),
                Arc::clone(&db),
                Arc::clone(&errors),
                Arc::clone(&stop),
            );
            std::thread::spawn(move || {
                let client = Client::connect_with_timeout(&name, Duration::from_secs(20)).unwrap();
                let flat: Vec<f64> = errors.iter().flatten().copied().collect();
                let mut checked = 0;
                while !stop.load(Ordering::Relaxed) {
                    for e in errors.iter().skip(t).step_by(count) {
                        let p = client.predict(e).unwrap();
                        assert!(same(&db, e, &p), "client {t}: {e:?} answered {p:?}");
                        checked += 1;
                    }
                    let batch = client.predict_batch(&flat).unwrap();
                    for (e, p) in errors.iter().zip(&batch) {
                        assert!(same(&db, e, p), "client {t} batch: {e:?} answered {p:?}");
                        checked += 1;
                    }
                }
                checked
            })
        })
        .collect()
}

/// The offset of `number_of_elements` in iceoryx2's request header (a `#[repr(C)]` struct whose
/// last two fields are `number_of_elements` and `payload_offset`, both u64), checked against
/// the header's own accessor.
fn count_offset(header: &iceoryx2::service::header::request_response::RequestHeader) -> usize {
    let size = std::mem::size_of_val(header);
    let bytes = header as *const _ as *const u8;
    for offset in [size - 16, size - 24] {
        // SAFETY: within the header.
        let value = unsafe { std::ptr::read_unaligned(bytes.add(offset) as *const u64) };
        if value == header.number_of_elements() {
            return offset;
        }
    }
    panic!("no number_of_elements field found in the request header");
}

/// Overwrites the header's element count, as a hostile client can: the header lies in the
/// client's own shared memory.
fn forge_count(header: &iceoryx2::service::header::request_response::RequestHeader, value: u64) {
    let offset = count_offset(header);
    // SAFETY: a write into the request's header in shared memory, which the client owns; what a
    // hostile peer does with no Rust in between.
    unsafe {
        std::ptr::write_volatile(
            (header as *const _ as *mut u8).add(offset) as *mut u64,
            value,
        )
    };
}

#[test]
fn forged_counts_and_headers_get_a_status_while_other_clients_stay_bit_identical() {
    let daemon = Daemon::start("grasp-3d-42.ldb", "forged", &["--max-batch", "400"]);
    let db = Arc::new(Database::open(&daemon.path).unwrap());
    daemon.connect();
    let errors = Arc::new(errors(&db, 60, 3));
    let stop = Arc::new(AtomicBool::new(false));
    let honest = honest_clients(
        &daemon.name,
        Arc::clone(&db),
        Arc::clone(&errors),
        3,
        Arc::clone(&stop),
    );

    // The hostile client speaks iceoryx2 directly.
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap();
    let name = |kind: &str| -> ServiceName {
        wire::service_name(&daemon.name, kind)
            .as_str()
            .try_into()
            .unwrap()
    };
    let bell = node
        .service_builder(&name("doorbell"))
        .event()
        .open()
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let batch = node
        .service_builder(&name("batch"))
        .request_response::<wire::BatchRequest, [wire::PredictResponse]>()
        .open()
        .unwrap()
        .client_builder()
        .create()
        .unwrap();
    let mut request = Box::new(wire::BatchRequest {
        layout_version: wire::LAYOUT_VERSION,
        count: 0,
        requests: [wire::PredictRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: 3,
            error: [0.0; wire::MAX_DIMS],
        }; wire::BATCH_CAPACITY],
    });
    for (slot, e) in request.requests.iter_mut().zip(errors.iter().cycle()) {
        slot.error[..3].copy_from_slice(e);
    }
    // Sends the batch with `count` and the header's element count forged to `elements`;
    // returns the statuses and how many answers came back.
    let send = |count: u32, elements: Option<u64>| -> (Vec<u32>, usize) {
        let mut r = *request;
        r.count = count;
        let loan = batch.loan_uninit().unwrap().write_payload(r);
        if let Some(value) = elements {
            forge_count(loan.header(), value);
        }
        let pending = loan.send().unwrap();
        bell.notify().unwrap();
        let started = Instant::now();
        loop {
            if let Some(response) = pending.receive().unwrap() {
                let items = response.payload();
                let statuses = items.iter().map(|p| p.header.status).collect::<Vec<_>>();
                return (statuses, items.len());
            }
            assert!(started.elapsed() < Duration::from_secs(10), "no answer");
            std::thread::yield_now();
        }
    };
    // Counts beyond the request's capacity, beyond the daemon's limit, and zero: one error.
    for count in [0, 401, wire::BATCH_CAPACITY as u32 + 1, 1 << 31, u32::MAX] {
        let (statuses, n) = send(count, None);
        assert_eq!(
            (n, statuses[0]),
            (1, wire::Status::OverLimit as u32),
            "count {count}"
        );
    }
    // Counts below what was written answer exactly that many, correctly.
    for count in [1, 17, 400] {
        let (statuses, n) = send(count, None);
        assert_eq!(n, count as usize);
        assert!(statuses.iter().all(|&s| s == 0));
    }
    // iceoryx2's own element count, forged smaller, larger, and far past any memory: the
    // daemon reads the request's fixed size regardless, and answers the request's own count.
    for elements in [0, 2, 1 << 32, 1 << 63, u64::MAX] {
        let (statuses, n) = send(40, Some(elements));
        assert_eq!(n, 40, "forged element count {elements}");
        assert!(statuses.iter().all(|&s| s == 0));
    }

    // Empirical chunks: sample counts past the chunk's capacity for the dimension.
    let empirical = node
        .service_builder(&name("probability-empirical"))
        .request_response::<wire::EmpiricalRequest, wire::ProbabilityResponse>()
        .open()
        .unwrap()
        .client_builder()
        .create()
        .unwrap();
    let bell_p = node
        .service_builder(&name("doorbell-probability"))
        .event()
        .open()
        .unwrap()
        .notifier_builder()
        .create()
        .unwrap();
    let chunk = Box::new(wire::EmpiricalRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: 3,
        verdict: wire::verdict::BOUNDARY,
        samples: 0,
        criterion: wire::Criterion::RECORDED,
        values: [0.001; wire::EMPIRICAL_CAPACITY],
    });
    let ask = |samples: u32, elements: Option<u64>| -> wire::ProbabilityResponse {
        let mut r = *chunk;
        r.samples = samples;
        let loan = empirical.loan_uninit().unwrap().write_payload(r);
        if let Some(value) = elements {
            forge_count(loan.header(), value);
        }
        let pending = loan.send().unwrap();
        bell_p.notify().unwrap();
        let started = Instant::now();
        loop {
            if let Some(response) = pending.receive().unwrap() {
                return *response.payload();
            }
            assert!(started.elapsed() < Duration::from_secs(10), "no answer");
            std::thread::yield_now();
        }
    };
    let capacity = (wire::EMPIRICAL_CAPACITY / 3) as u32;
    for samples in [0, capacity + 1, 1 << 31, u32::MAX] {
        assert_eq!(
            ask(samples, None).header.status,
            wire::Status::OverLimit as u32
        );
    }
    for elements in [0, 1 << 63, u64::MAX] {
        let r = ask(capacity, Some(elements));
        assert_eq!((r.header.status, r.samples), (0, capacity as u64));
    }

    // The honest clients saw only their own, correct answers throughout.
    std::thread::sleep(Duration::from_millis(200));
    stop.store(true, Ordering::Relaxed);
    let checked: usize = honest.into_iter().map(|h| h.join().unwrap()).sum();
    assert!(checked > 300, "{checked} answers checked");
    assert!(same(
        &db,
        &errors[0],
        &daemon.connect().predict(&errors[0]).unwrap()
    ));
    daemon.terminate();
}

#[test]
fn a_served_file_written_in_place_truncated_and_deleted_changes_no_answer() {
    let daemon = Daemon::start("grasp-3d-42.ldb", "changed", &["--watch-interval-ms", "20"]);
    let original = Arc::new(Database::open(&daemon.path).unwrap());
    daemon.connect();
    let errors = Arc::new(errors(&original, 40, 4));
    let stop = Arc::new(AtomicBool::new(false));
    let honest = honest_clients(
        &daemon.name,
        Arc::clone(&original),
        Arc::clone(&errors),
        4,
        Arc::clone(&stop),
    );
    let pause = || std::thread::sleep(Duration::from_millis(300));
    pause();
    // Overwritten in place with other bytes (what `cp` or `dd conv=notrunc` does).
    let len = std::fs::metadata(&daemon.path).unwrap().len() as usize;
    {
        use std::io::{Seek, Write};
        let mut f = std::fs::OpenOptions::new()
            .write(true)
            .open(&daemon.path)
            .unwrap();
        f.seek(std::io::SeekFrom::Start(512)).unwrap();
        f.write_all(&vec![0x5a; len - 512]).unwrap();
    }
    pause();
    std::fs::OpenOptions::new()
        .write(true)
        .open(&daemon.path)
        .unwrap()
        .set_len(700)
        .unwrap();
    pause();
    std::fs::remove_file(&daemon.path).unwrap();
    pause();
    // The clients compared every answer with the original generation all along; a valid file
    // renamed in is then served.
    stop.store(true, Ordering::Relaxed);
    let checked: usize = honest.into_iter().map(|h| h.join().unwrap()).sum();
    assert!(checked > 200, "{checked} answers checked");
    let client = daemon.connect();
    assert_eq!(client.info().unwrap().generation, 1);
    let mut next = Contents::from_database(&original);
    next.metadata.generation = 2;
    db::write_atomic(&daemon.path, &next).unwrap();
    let started = Instant::now();
    while client.info().unwrap().generation != 2 {
        assert!(started.elapsed() < Duration::from_secs(10), "never swapped");
        std::thread::sleep(Duration::from_millis(20));
    }
    daemon.terminate();
}

#[test]
fn fifos_directories_and_devices_are_refused_at_once() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("pipe.ldb");
    assert!(std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap()
        .success());
    for (path, what) in [
        (fifo.as_path(), "a FIFO"),
        (dir.path(), "a directory"),
        (std::path::Path::new("/dev/null"), "a character device"),
    ] {
        let mut commands = vec![
            vec!["info", s(path)],
            vec!["query", s(path), "--error", "0.01,0,0"],
        ];
        // (`serve DIR` serves the databases in a directory; here it meets the FIFO in it.)
        if path != dir.path() {
            commands.push(vec!["serve", s(path)]);
        }
        for args in commands {
            let started = Instant::now();
            let stderr = failed(run(&args));
            assert!(
                started.elapsed() < Duration::from_secs(1),
                "{args:?} took {:?}",
                started.elapsed()
            );
            assert!(stderr.contains(what), "{args:?}: {stderr}");
        }
    }
    // A FIFO renamed over a served file: the watcher refuses it without blocking and keeps
    // serving; a valid replacement afterwards is swapped in.
    let daemon = Daemon::start("grasp-3d-42.ldb", "fifo", &["--watch-interval-ms", "20"]);
    let client = daemon.connect();
    let db = Database::open(&daemon.path).unwrap();
    let other = dir.path().join("other-pipe");
    assert!(std::process::Command::new("mkfifo")
        .arg(&other)
        .status()
        .unwrap()
        .success());
    std::fs::rename(&other, &daemon.path).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(client.info().unwrap().generation, 1);
    let mut next = Contents::from_database(&db);
    next.metadata.generation = 2;
    std::fs::remove_file(&daemon.path).unwrap();
    db::write_atomic(&daemon.path, &next).unwrap();
    let started = Instant::now();
    while client.info().unwrap().generation != 2 {
        assert!(started.elapsed() < Duration::from_secs(10), "never swapped");
        std::thread::sleep(Duration::from_millis(20));
    }
    daemon.terminate();
}

#[test]
fn a_hundred_clients_against_sixty_four_places_get_sixty_four_served() {
    let daemon = Daemon::start("place-2d-12.ldb", "crowd", &[]);
    let db = Arc::new(Database::open(&daemon.path).unwrap());
    let error = [0.001, 0.001];
    assert!(same(
        &db,
        &error,
        &daemon.connect().predict(&error).unwrap()
    ));
    // A hundred clients, each its own iceoryx2 node as a robot process would be, start at once.
    // The admitted ones predict as fast as they can (64 busy clients on a small host: their
    // first probes and requests may wait for seconds) and hold their places until every client
    // has tried, so exactly 64 are served and the other 36 are told the daemon is full.
    const CROWD: usize = 100;
    let tried = Arc::new(std::sync::atomic::AtomicUsize::new(0));
    let start = Arc::new(std::sync::Barrier::new(CROWD));
    let clients: Vec<_> = (0..CROWD)
        .map(|_| {
            let (name, tried, start, db) = (
                daemon.name.clone(),
                tried.clone(),
                start.clone(),
                db.clone(),
            );
            std::thread::spawn(move || -> Result<u64, String> {
                start.wait();
                let client = Client::connect_with_timeout(&name, Duration::from_secs(60));
                tried.fetch_add(1, Ordering::SeqCst);
                let client = client.map_err(|e| e.to_string())?;
                let mut answered = 0u64;
                while answered == 0 || tried.load(Ordering::SeqCst) < CROWD {
                    let got = client
                        .predict(&error)
                        .map_err(|e| format!("served, then: {e}"))?;
                    if !same(&db, &error, &got) {
                        return Err(format!("served, then a wrong answer: {got:?}"));
                    }
                    answered += 1;
                }
                Ok(answered)
            })
        })
        .collect();
    let outcomes: Vec<Result<u64, String>> =
        clients.into_iter().map(|c| c.join().unwrap()).collect();
    let served = outcomes.iter().filter(|o| o.is_ok()).count();
    let refused: Vec<&String> = outcomes.iter().filter_map(|o| o.as_ref().err()).collect();
    for message in &refused {
        assert!(message.contains("full at 64 clients"), "{message}");
    }
    assert_eq!(served, 64, "refused: {refused:?}");
    // With every place taken, one more client is refused at once.
    let holders: Vec<Client> = (0..64).map(|_| daemon.connect()).collect();
    let t = Instant::now();
    let err = Client::connect_with_timeout(&daemon.name, Duration::from_secs(20)).unwrap_err();
    assert!(t.elapsed() < Duration::from_secs(1), "{:?}", t.elapsed());
    assert!(err.to_string().contains("full at 64 clients"), "{err}");
    drop(holders);
    assert!(daemon.connect().predict(&[0.001, 0.001]).is_ok());
    daemon.terminate();
}

/// Sends `signal` (STOP, CONT) to process `pid`.
fn signal(pid: u32, signal: &str) {
    let status = std::process::Command::new("kill")
        .arg(format!("-{signal}"))
        .arg(pid.to_string())
        .status()
        .unwrap();
    assert!(status.success(), "kill -{signal} {pid}");
}

#[test]
fn clients_of_a_stalled_daemon_keep_their_places_and_get_their_answers() {
    // Two places; a stopped daemon is alive but answers nothing, as an overloaded one would.
    let daemon = Daemon::start("place-2d-12.ldb", "stalled", &["--max-clients", "2"]);
    let db = Arc::new(Database::open(&daemon.path).unwrap());
    let error = [0.001, 0.001];
    let a = daemon.connect();
    assert!(same(&db, &error, &a.predict(&error).unwrap()));
    signal(daemon.child.id(), "STOP");
    // B connects to the stopped daemon: its probe goes unanswered until the daemon runs again.
    let b = {
        let (name, db) = (daemon.name.clone(), db.clone());
        std::thread::spawn(move || -> Result<(), String> {
            let b = Client::connect_with_timeout(&name, Duration::from_secs(30))
                .map_err(|e| e.to_string())?;
            let got = b.predict(&error).map_err(|e| e.to_string())?;
            if !same(&db, &error, &got) {
                return Err(format!("wrong answer {got:?}"));
            }
            Ok(())
        })
    };
    std::thread::sleep(Duration::from_millis(1000));
    // A and B hold both places all along: a third client is refused at once.
    let t = Instant::now();
    let err = Client::connect_with_timeout(&daemon.name, Duration::from_secs(5)).unwrap_err();
    assert!(err.to_string().contains("full at 2 clients"), "{err}");
    assert!(
        t.elapsed() < Duration::from_millis(500),
        "{:?}",
        t.elapsed()
    );
    let resume = std::thread::spawn({
        let pid = daemon.child.id();
        move || {
            std::thread::sleep(Duration::from_millis(2500));
            signal(pid, "CONT");
        }
    });
    // A asks the stopped daemon: unanswered for longer than RESEND_AFTER, yet A keeps its
    // connection (a fresh one would find no free place) and gets its answer once it runs.
    let asked = Instant::now();
    let got = a.predict(&error).unwrap();
    assert!(
        asked.elapsed() > latticedb_client::RESEND_AFTER,
        "{:?}",
        asked.elapsed()
    );
    assert!(same(&db, &error, &got));
    resume.join().unwrap();
    b.join().unwrap().unwrap();
    // And the daemon serves on: one more query from each side of the wait.
    assert!(same(&db, &error, &a.predict(&error).unwrap()));
    daemon.terminate();
}

#[test]
fn a_running_query_rides_through_a_daemon_restart() {
    let mut daemon = Daemon::start("place-2d-12.ldb", "restart", &[]);
    daemon.connect();
    let query = common::command(&[
        "query",
        &daemon.name,
        "--error",
        "0.001,0.001",
        "--repeat",
        "100000",
        "--json",
    ])
    .stdout(std::process::Stdio::piped())
    .stderr(std::process::Stdio::piped())
    .spawn()
    .unwrap();
    std::thread::sleep(Duration::from_millis(700));
    daemon.kill_hard();
    std::thread::sleep(Duration::from_millis(300));
    daemon.restart(&[]);
    let out = ok(query.wait_with_output().unwrap());
    let report: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(report["latency"]["round_trips"], 100000);
    assert_eq!(report["status"], "ok");
    daemon.terminate();
}

#[test]
fn the_command_line_ends_quietly_refuses_clearly_and_never_wraps() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = common::shipped("grasp-2d-12.ldb");
    // A closed stdout ends the command quietly, with success.
    let out = std::process::Command::new("bash")
        .arg("-c")
        .arg(format!(
            "set -o pipefail; {} query {} --error 0.01,0.005 --json | head -1",
            common::bin(),
            s(&shipped)
        ))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Negative or zero standard deviations are refused, not squared away.
    for sigma in ["-0.01,0.01", "0,0.01", "-0.01"] {
        let stderr = failed(run(&["probability", s(&shipped), "--sigma", sigma]));
        assert!(stderr.contains("positive"), "{sigma}: {stderr}");
    }
    // A file at the last generation is not refined into generation 0.
    let last = dir.path().join("last.ldb");
    let mut contents = Contents::from_database(&Database::open(&shipped).unwrap());
    contents.metadata.generation = u64::MAX;
    db::write_atomic(&last, &contents).unwrap();
    let stderr = failed(run(&[
        "refine",
        s(&last),
        "--quiet",
        "--max-simulations",
        "5",
    ]));
    assert!(stderr.contains("last one a file can have"), "{stderr}");
    assert_eq!(Database::open(&last).unwrap().generation(), u64::MAX);
    // An OS error is said once; a directory is called a directory.
    let missing = dir.path().join("missing.ldb");
    let stderr = failed(run(&["info", s(&missing)]));
    assert_eq!(stderr.matches("No such file").count(), 1, "{stderr}");
    let stderr = failed(run(&["info", s(dir.path())]));
    assert!(stderr.contains("a directory"), "{stderr}");
    // A very long name is cut in the message.
    let long = "n".repeat(5000);
    let stderr = failed(run(&["query", &long, "--error", "0,0"]));
    assert!(stderr.len() < 600, "{} bytes: {stderr}", stderr.len());
    assert!(stderr.contains("5000 characters"), "{stderr}");
    // `build` checks where it will write before simulating anything.
    let started = Instant::now();
    let stderr = failed(run(&[
        "build",
        "--subtask",
        "grasp",
        "--dims",
        "2",
        "--family",
        "circle",
        "--count",
        "12",
        "--epsilon",
        "0.1",
        "--max-radius",
        "5",
        "--quiet",
        "--out",
        s(dir.path()),
    ]));
    assert!(started.elapsed() < Duration::from_secs(2));
    assert!(stderr.contains("a directory"), "{stderr}");
    let stderr = failed(run(&[
        "build",
        "--subtask",
        "star",
        "--dims",
        "2",
        "--family",
        "circle",
        "--count",
        "12",
        "--epsilon",
        "0.1",
        "--max-radius",
        "2",
        "--quiet",
        "--out",
        s(&dir.path().join("no-such-folder/out.ldb")),
    ]));
    assert!(stderr.contains("no-such-folder"), "{stderr}");
}
