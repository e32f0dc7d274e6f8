//! The command line against careless or hostile use: a closed stdout ends it quietly, bad
//! values and unusable paths are refused clearly (before anything is simulated), an OS error is
//! said once and a very long name is cut.

use std::time::{Duration, Instant};

use latticedb::db::{self, Contents, Database};

use crate::common::{self, args, failed, run, s};

#[test]
fn a_closed_stdout_ends_the_command_quietly_with_success() {
    let shipped = common::shipped("grasp-2d-12.ldb");
    let out = std::process::Command::new("bash")
        .arg("-c")
        .arg(format!(
            "set -o pipefail; {} query {} --error 0.01,0.005 --json | head -1",
            common::bin(),
            s(&shipped)
        ))
        .output()
        .unwrap();
    let out = common::ok(out);
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn negative_or_zero_standard_deviations_are_refused_not_squared_away() {
    let shipped = common::shipped("grasp-2d-12.ldb");
    for sigma in ["-0.01,0.01", "0,0.01", "-0.01"] {
        let stderr = failed(run(&["probability", s(&shipped), "--sigma", sigma]));
        assert!(stderr.contains("positive"), "{sigma}: {stderr}");
    }
}

#[test]
fn a_file_at_the_last_generation_is_not_refined_into_generation_0() {
    let dir = tempfile::tempdir().unwrap();
    let last = dir.path().join("last.ldb");
    let shipped = Database::open(common::shipped("grasp-2d-12.ldb")).unwrap();
    let mut contents = Contents::from_database(&shipped);
    contents.metadata.generation = u64::MAX;
    db::write_atomic(&last, &contents).unwrap();
    let stderr = failed(run(&args(
        "refine --quiet --max-simulations 5",
        &[s(&last)],
    )));
    assert!(stderr.contains("last one a file can have"), "{stderr}");
    assert_eq!(Database::open(&last).unwrap().generation(), u64::MAX);
}

#[test]
fn an_os_error_is_said_once_and_a_directory_is_called_a_directory() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.ldb");
    let stderr = failed(run(&["info", s(&missing)]));
    assert_eq!(stderr.matches("No such file").count(), 1, "{stderr}");
    let stderr = failed(run(&["info", s(dir.path())]));
    assert!(stderr.contains("a directory"), "{stderr}");
}

#[test]
fn a_very_long_name_is_cut_in_the_message() {
    let long = "n".repeat(5000);
    let stderr = failed(run(&["query", &long, "--error", "0,0"]));
    assert!(stderr.len() < 600, "{} bytes: {stderr}", stderr.len());
    assert!(stderr.contains("5000 characters"), "{stderr}");
}

#[test]
fn build_checks_where_it_will_write_before_simulating_anything() {
    let dir = tempfile::tempdir().unwrap();
    // A directory: refused at once, not after 12 directions of grasp episodes.
    let started = Instant::now();
    let stderr = failed(run(&args(
        "build --subtask grasp --dims 2 --family circle --count 12 --epsilon 0.1 --max-radius 5 \
         --quiet --out",
        &[s(dir.path())],
    )));
    assert!(started.elapsed() < Duration::from_secs(2));
    assert!(stderr.contains("a directory"), "{stderr}");
    let stderr = failed(run(&args(
        "build --subtask star --dims 2 --family circle --count 12 --epsilon 0.1 --max-radius 2 \
         --quiet --out",
        &[s(&dir.path().join("no-such-folder/out.ldb"))],
    )));
    assert!(stderr.contains("no-such-folder"), "{stderr}");
}
