//! Files changed under a daemon and files that are not regular: a served file written in
//! place, truncated and deleted changes no answer until a valid file is renamed in; FIFOs,
//! directories and devices are refused at once, by the command line and by the watcher.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::common::{self, failed, run, s, Daemon};
use crate::Honest;

#[test]
fn a_served_file_written_in_place_truncated_and_deleted_changes_no_answer() {
    let daemon = Daemon::start("grasp-3d-42.ldb", "changed", &["--watch-interval-ms", "20"]);
    let original = Arc::new(daemon.database());
    daemon.connect();
    let errors = Arc::new(common::random_errors(&original, 40, 4));
    let honest = Honest::start(&daemon, &original, &errors, 4);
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
    let checked = honest.finish();
    assert!(checked > 200, "{checked} answers checked");
    let client = daemon.connect();
    assert_eq!(client.info().unwrap().generation, 1);
    common::write_generation(&daemon.path, &original, 2);
    common::wait_for_generation(&client, 2, Duration::from_secs(10));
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
    let db = daemon.database();
    let other = dir.path().join("other-pipe");
    assert!(std::process::Command::new("mkfifo")
        .arg(&other)
        .status()
        .unwrap()
        .success());
    std::fs::rename(&other, &daemon.path).unwrap();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(client.info().unwrap().generation, 1);
    std::fs::remove_file(&daemon.path).unwrap();
    common::write_generation(&daemon.path, &db, 2);
    common::wait_for_generation(&client, 2, Duration::from_secs(10));
    daemon.terminate();
}
