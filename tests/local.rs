//! Local mode: predictions in the client's process on the daemon's published snapshot. Its
//! answers are the daemon's, bit for bit, on every shipped database and a 6D one, for every
//! verdict, single and batched; a new generation is taken while a client predicts in a loop; a
//! client started before the daemon finds it, one that outlives it goes on answering, and a
//! restarted daemon's generation is followed.

mod common;

use std::path::Path;
use std::time::{Duration, Instant};

use common::{database_in, random_errors, schedule, shipped_databases, write_generation, Daemon};
use latticedb::lattice;
use latticedb::local::{LocalClient, LocalStatus};
use latticedb::subtask::analytic::Star;
use latticedb_client::Prediction;
use latticedb_ipc_types as wire;

const VERDICTS: [u32; 6] = [
    wire::verdict::CAUTIOUS,
    wire::verdict::BOUNDARY,
    wire::verdict::CONSERVATIVE,
    wire::verdict::INTERPOLATED,
    wire::verdict::OPTIMISTIC,
    wire::verdict::SMOOTH,
];

/// Every field, floats by their bits (two NaNs of the same bits are the same answer).
fn same(a: &Prediction, b: &Prediction) -> bool {
    format!("{a:?}") == format!("{b:?}")
}

fn local(name: &str) -> LocalClient {
    let local = LocalClient::connect(name, Duration::from_secs(20)).unwrap();
    assert!(
        local.wait_for_snapshot(Duration::from_secs(30)),
        "no snapshot of {name}: {:?}",
        local.status()
    );
    local
}

fn answers_agree(daemon: &Daemon) {
    let db = daemon.database();
    let (remote, local) = (daemon.connect(), local(&daemon.name));
    assert_eq!(
        local.status(),
        LocalStatus::Local {
            generation: db.generation()
        }
    );
    let mut errors = random_errors(&db, 300, 11);
    errors.push(vec![0.0; db.dims()]);
    errors.push(vec![1e6; db.dims()]);
    for verdict in VERDICTS {
        for e in &errors {
            let (a, b) = (
                local.predict_with(e, verdict).unwrap(),
                remote.predict_with(e, verdict).unwrap(),
            );
            assert!(
                same(&a, &b),
                "{}: {e:?}\nlocal  {a:?}\ndaemon {b:?}",
                daemon.name
            );
        }
        let flat: Vec<f64> = errors.iter().flatten().copied().collect();
        let (a, b) = (
            local.predict_batch_with(&flat, verdict).unwrap(),
            remote.predict_batch_with(&flat, verdict).unwrap(),
        );
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert!(
                same(x, y),
                "{} batch:\nlocal  {x:?}\ndaemon {y:?}",
                daemon.name
            );
        }
    }
    // The fastest answer is the in-process call's, bits and outputs.
    let predictor = latticedb::predict::Predictor::new(&db);
    let (mut a, mut b) = (vec![0.0; db.output_dims()], vec![0.0; db.output_dims()]);
    for e in &errors {
        let x = local.predict_into(e, &mut a).unwrap();
        let y = predictor.predict_into(e, &mut b).unwrap();
        assert_eq!(format!("{x:?} {a:?}"), format!("{y:?} {b:?}"), "{e:?}");
    }
    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
    let (n, m) = (errors.len(), db.output_dims());
    let fresh =
        || -> Vec<Result<latticedb::predict::Prediction, latticedb::predict::PredictError>> {
            (0..n)
                .map(|_| Err(latticedb::predict::PredictError::NonFinite { index: 0 }))
                .collect()
        };
    let (mut oa, mut ob, mut ya, mut yb) = (fresh(), fresh(), vec![0.0; n * m], vec![0.0; n * m]);
    local.predict_batch_into(&flat, &mut ya, &mut oa).unwrap();
    predictor.predict_batch(&flat, &mut yb, &mut ob).unwrap();
    assert_eq!(format!("{oa:?} {ya:?}"), format!("{ob:?} {yb:?}"));
    // Refused alike: a wrong dimension, an empty batch, a batch of part of an error.
    for bad in [&[][..], &flat[..flat.len() - 1]] {
        let verdict = wire::verdict::CAUTIOUS;
        assert!(local.predict_batch_with(bad, verdict).is_err());
        assert!(remote.predict_batch_with(bad, verdict).is_err());
    }
    assert!(local.predict(&[0.0; 9]).is_err());
    assert!(local.predict(&vec![0.0; db.dims() + 1]).is_err());
}

#[test]
fn local_answers_are_the_daemon_s_bit_for_bit() {
    for path in shipped_databases() {
        let file = path.file_name().unwrap().to_string_lossy().into_owned();
        let stem = path.file_stem().unwrap().to_string_lossy().replace('-', "");
        answers_agree(&Daemon::start(&file, &format!("local{stem}"), &[]));
    }
    let dir = tempfile::tempdir().unwrap();
    let name = common::unique("local6d");
    let (path, _) = database_in(
        dir.path(),
        &name,
        &Star::standard(6).unwrap(),
        &lattice::lovisolo(6, 0.8).unwrap(),
        schedule(0.25, 2.0),
    );
    answers_agree(&Daemon::serving(dir, path, &[]));
}

/// Predicts in a loop until `until` holds for an answer's generation, checking that every
/// prediction is answered and that generations never go back.
fn predict_until(local: &LocalClient, error: &[f64], until: impl Fn(u64) -> bool) -> u64 {
    let started = Instant::now();
    let mut last = 0;
    loop {
        let p = local.predict(error).unwrap();
        assert!(
            p.generation >= last,
            "generation went back to {}",
            p.generation
        );
        last = p.generation;
        if until(last) {
            return last;
        }
        assert!(
            started.elapsed() < Duration::from_secs(30),
            "still generation {last}: {:?}",
            local.status()
        );
    }
}

#[test]
fn a_new_generation_is_taken_while_a_client_predicts() {
    let daemon = Daemon::start(
        "grasp-2d-12.ldb",
        "localswap",
        &["--watch-interval-ms", "20"],
    );
    let local = local(&daemon.name);
    let db = daemon.database();
    let error = random_errors(&db, 1, 5).remove(0);
    for generation in [db.generation() + 1, db.generation() + 2] {
        write_generation(&daemon.path, &db, generation);
        predict_until(&local, &error, |g| g == generation);
    }
}

fn copy_of(source: &str, dir: &Path, name: &str) -> std::path::PathBuf {
    let path = dir.join(format!("{name}.ldb"));
    std::fs::copy(common::shipped(source), &path).unwrap();
    path
}

#[test]
fn a_client_before_the_daemon_and_after_it() {
    let dir = tempfile::tempdir().unwrap();
    let name = common::unique("localearly");
    let path = copy_of("place-2d-12.ldb", dir.path(), &name);
    let local = LocalClient::connect(&name, Duration::from_millis(500)).unwrap();
    assert!(matches!(local.status(), LocalStatus::RoundTrip));
    let db = latticedb::db::Database::open(&path).unwrap();
    let error = random_errors(&db, 1, 9).remove(0);
    // Nobody serves it: the round trip says so, and the fastest answer says there is none.
    assert!(local.predict(&error).is_err());
    let mut e_y = vec![0.0; db.output_dims()];
    assert_eq!(
        local.predict_into(&error, &mut e_y),
        Err(latticedb::local::LocalError::NoSnapshot)
    );
    let mut daemon = Daemon::serving(dir, path, &[]);
    assert!(local.wait_for_snapshot(Duration::from_secs(30)));
    let before = local.predict(&error).unwrap();
    // The daemon gone, the client answers on its copy, also after it has looked for the
    // publisher twice (and found it gone).
    daemon.kill_hard();
    let killed = Instant::now();
    while killed.elapsed() < Duration::from_millis(2500) {
        assert!(same(&local.predict(&error).unwrap(), &before));
        std::thread::sleep(Duration::from_millis(10));
    }
    // A restarted daemon serving a new generation is followed.
    write_generation(&daemon.path, &db, db.generation() + 5);
    daemon.restart(&[]);
    predict_until(&local, &error, |g| g == db.generation() + 5);
}
