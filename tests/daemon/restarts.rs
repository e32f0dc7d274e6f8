//! Restarts: a long batch rides through a daemon restarted after SIGKILL, a daemon killed with
//! SIGKILL (serving, or while it created its services) is replaced cleanly, and clients killed
//! mid-request neither disturb the others nor keep their places.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use latticedb_client::Client;
use latticedb_ipc_types as wire;

use crate::common::{self, assert_answer, random_errors, Daemon};

/// A long batch (several requests in flight) is answered in full and in order by a daemon
/// started again after a kill: sent at once (the new daemon takes over the services the
/// client still holds), and sent while no daemon runs (unanswered past `RESEND_AFTER`, the
/// rest goes to a fresh connection once the new daemon serves).
#[test]
fn a_long_batch_rides_through_a_daemon_restart() {
    let mut daemon = Daemon::start("grasp-2d-12.ldb", "batchrestart", &[]);
    let db = daemon.database();
    let client = daemon.connect();
    let errors = random_errors(&db, 2 * wire::BATCH_CAPACITY + 5, 4);
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let check = |batch: Vec<latticedb_client::Prediction>| {
        assert_eq!(batch.len(), errors.len());
        for (e, p) in errors.iter().zip(&batch) {
            assert_answer(&db, e, p);
        }
    };
    let first = client.predict_batch(&flat).unwrap();
    check(first.clone());
    daemon.kill_hard();
    daemon.restart(&[]);
    let again = client.predict_batch(&flat).unwrap();
    // Another daemon on the same file: another instance, the same generation.
    assert!(again
        .iter()
        .all(|p| p.instance != first[0].instance && p.instance != 0));
    assert!(again.iter().all(|p| p.generation == first[0].generation));
    check(again);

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
    let db = daemon.database();
    let e = [0.002, -0.001];
    assert_answer(&db, &e, &daemon.connect().predict(&e).unwrap());
    daemon.child.kill().unwrap(); // SIGKILL: no cleanup
    daemon.child.wait().unwrap();
    daemon.child = Daemon::spawn(&daemon.path, &[]);
    let client = daemon.connect();
    assert_answer(&db, &e, &client.predict(&e).unwrap());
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
    let db = daemon.database();
    let e = [0.002, -0.001];
    assert_answer(&db, &e, &daemon.connect().predict(&e).unwrap());
    daemon.terminate();
    for file in planted {
        assert!(
            !file.exists(),
            "{file:?} is the new service's, removed with it"
        );
    }
}

#[test]
fn clients_killed_mid_request_do_not_disturb_the_others_and_are_reclaimed() {
    // The daemon allows 8 clients per service; 12 clients killed with SIGKILL while asking in a
    // loop must not use up those places, and a client that keeps asking sees correct answers.
    let daemon = Daemon::start("grasp-2d-12.ldb", "killed", &["--max-clients", "8"]);
    let db = daemon.database();
    let client = daemon.connect();
    let e = [0.01, 0.005];
    for round in 0..12 {
        let mut victim = Command::new(common::bin())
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
            assert_answer(&db, &e, &client.predict(&e).unwrap());
        }
        assert!(
            victim.try_wait().unwrap().is_none(),
            "round {round}: the victim stopped"
        );
        victim.kill().unwrap();
        victim.wait().unwrap();
        assert_answer(&db, &e, &client.predict(&e).unwrap());
    }
    // Places were reclaimed: new clients can still connect and be answered.
    for _ in 0..6 {
        let other = Client::connect_with_timeout(&daemon.name, Duration::from_secs(20)).unwrap();
        assert_answer(&db, &e, &other.predict(&e).unwrap());
    }
    daemon.terminate();
}
