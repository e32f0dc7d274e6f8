//! Load past the daemon's limits: a hundred clients against 64 places get 64 served (busy, on a
//! small host, yet keeping their places) and 36 told the daemon is full; clients of a stalled
//! daemon keep their places and get their answers; a running query rides through a restart.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use latticedb_client::Client;

use crate::common::{self, assert_answer, check_answer, ok, Daemon};

#[test]
fn a_hundred_clients_against_sixty_four_places_get_sixty_four_served() {
    let daemon = Daemon::start("place-2d-12.ldb", "crowd", &[]);
    let db = Arc::new(daemon.database());
    let error = [0.001, 0.001];
    assert_answer(&db, &error, &daemon.connect().predict(&error).unwrap());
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
                    check_answer(&db, &error, &got)
                        .map_err(|m| format!("served, then a wrong answer: {m}"))?;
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
    let db = Arc::new(daemon.database());
    let error = [0.001, 0.001];
    let a = daemon.connect();
    assert_answer(&db, &error, &a.predict(&error).unwrap());
    signal(daemon.child.id(), "STOP");
    // B connects to the stopped daemon: its probe goes unanswered until the daemon runs again.
    let b = {
        let (name, db) = (daemon.name.clone(), db.clone());
        std::thread::spawn(move || -> Result<(), String> {
            let b = Client::connect_with_timeout(&name, Duration::from_secs(30))
                .map_err(|e| e.to_string())?;
            let got = b.predict(&error).map_err(|e| e.to_string())?;
            check_answer(&db, &error, &got).map_err(|m| format!("wrong answer: {m}"))?;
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
    assert_answer(&db, &error, &got);
    resume.join().unwrap();
    b.join().unwrap().unwrap();
    // And the daemon serves on: one more query from each side of the wait.
    assert_answer(&db, &error, &a.predict(&error).unwrap());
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
fn a_second_daemon_of_a_served_name_refuses_and_names_the_first() {
    let daemon = Daemon::start("place-2d-12.ldb", "twice", &[]);
    let client = daemon.connect();
    let second = common::bounded(
        &["serve", common::s(&daemon.path)],
        None,
        Duration::from_secs(20),
    );
    second.refused(
        &format!(
            "is served already, by the daemon of process {}",
            daemon.child.id()
        ),
        200,
    );
    // The first goes on serving, and `info` by name asks it.
    let db = daemon.database();
    common::assert_answer(
        &db,
        &[0.001, 0.001],
        &client.predict(&[0.001, 0.001]).unwrap(),
    );
    let info = common::json(common::run(&["info", &daemon.name, "--json"]));
    assert_eq!(info["served_by"], "daemon");
    assert_eq!(info["directions"], db.direction_count());
    assert_eq!(info["generation"], db.generation());
}

#[test]
fn a_name_nobody_serves_is_said_within_the_timeout() {
    let name = common::unique("nobody");
    for command in ["query", "probability", "info"] {
        let mut args = vec![command, &name, "--timeout", "1"];
        match command {
            "query" => args.extend(["--error", "0.1,0.1"]),
            "probability" => args.extend(["--sigma", "0.1"]),
            _ => {}
        }
        let run = common::bounded(&args, None, Duration::from_secs(20));
        run.refused("no latticedb daemon serves", 200);
        assert!(run.elapsed < Duration::from_secs(4), "{command}: {run:?}");
    }
}
