//! Resumable builds: a build killed with SIGKILL resumes to a byte-identical file; torn,
//! damaged and foreign checkpoints.

mod common;

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

use latticedb::build::checkpoint::{Checkpoint, CheckpointError};
use latticedb::build::{build, build_with, BuildError, BuildOptions};
use latticedb::lattice::{self, DirectionSet};
use latticedb::radial::RadialSchedule;
use latticedb::subtask::analytic::Star;

const SCHEDULE: RadialSchedule = RadialSchedule {
    epsilon: 0.1,
    max_radius: 2.0,
};

/// The 3D star's build (841 samples) into `out`, each sample taking `cost_ms` more.
fn build_args(out: &Path, cost_ms: u64) -> Vec<String> {
    let mut args = common::star_3d_args(out);
    args.extend(["--emulated-cost-ms".to_string(), cost_ms.to_string()]);
    args
}

fn lines(path: &Path) -> usize {
    std::fs::read(path)
        .map(|b| b.iter().filter(|&&c| c == b'\n').count())
        .unwrap_or(0)
}

#[test]
fn a_killed_build_resumes_to_an_identical_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("star3.ldb");
    let ckpt = Checkpoint::path_for(&out);
    // 841 samples at 5 ms each: long enough to be killed part-way.
    let args = build_args(&out, 5);
    let mut child = common::pinned(&args)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let started = Instant::now();
    while lines(&ckpt) < 60 {
        assert!(
            child.try_wait().unwrap().is_none(),
            "the build finished before it could be killed"
        );
        assert!(started.elapsed() < Duration::from_secs(120), "no progress");
        std::thread::sleep(Duration::from_millis(2));
    }
    child.kill().unwrap(); // SIGKILL
    child.wait().unwrap();
    let kept = lines(&ckpt) - 1;
    assert!(!out.exists(), "no database from a killed build");
    assert!((59..841).contains(&kept), "{kept} samples kept");

    // The same command again continues from the checkpoint (both with the creation time
    // pinned, as reproducible builds do).
    common::ok(common::run_pinned(&args));
    assert!(
        !ckpt.exists(),
        "the checkpoint is removed once the file is written"
    );

    let fresh_out = dir.path().join("fresh.ldb");
    common::ok(common::run_pinned(&build_args(&fresh_out, 0)));
    let (a, b) = (
        std::fs::read(&out).unwrap(),
        std::fs::read(&fresh_out).unwrap(),
    );
    assert_eq!(a.len(), b.len());
    assert!(
        a == b,
        "the resumed file differs from an uninterrupted build"
    );
}

/// The 2D star on a circle of 8 and build options that checkpoint it to `dir/build.ckpt`.
fn checkpointed(dir: &Path) -> (Star, DirectionSet, PathBuf, BuildOptions) {
    let ckpt = dir.join("build.ckpt");
    let options = BuildOptions {
        checkpoint: Some(ckpt.clone()),
        progress: false,
    };
    (
        Star::standard(2).unwrap(),
        lattice::circle(8).unwrap(),
        ckpt,
        options,
    )
}

#[test]
fn a_torn_last_line_is_dropped_and_the_build_completes() {
    let dir = tempfile::tempdir().unwrap();
    let (task, set, ckpt, options) = checkpointed(dir.path());
    let reference = build(&task, &set, SCHEDULE).unwrap();
    let full = build_with(&task, &set, SCHEDULE, &options).unwrap();
    assert_eq!(full.flags, reference.flags);
    assert_eq!(full.outputs, reference.outputs);
    // Keep the header and 40 records, then a torn record as a kill mid-write leaves it.
    let text = std::fs::read_to_string(&ckpt).unwrap();
    let mut kept: String = text.split_inclusive('\n').take(41).collect();
    kept.push_str("{\"i\":3,\"f\":1,\"y\":[0.1");
    std::fs::write(&ckpt, kept).unwrap();
    let resumed = build_with(&task, &set, SCHEDULE, &options).unwrap();
    assert_eq!(resumed.flags, reference.flags);
    assert_eq!(resumed.outputs, reference.outputs);
    // The torn line was cut, so the file is clean JSON lines again.
    let text = std::fs::read_to_string(&ckpt).unwrap();
    for line in text.lines() {
        serde_json::from_str::<serde_json::Value>(line).unwrap();
    }
    assert_eq!(text.lines().count(), 1 + reference.flags.len());
}

#[test]
fn damaged_or_foreign_checkpoints_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (task, set, ckpt, options) = checkpointed(dir.path());
    build_with(&task, &set, SCHEDULE, &options).unwrap();
    // Another schedule must not resume this checkpoint.
    let other = RadialSchedule {
        epsilon: 0.2,
        ..SCHEDULE
    };
    match build_with(&task, &set, other, &options) {
        Err(BuildError::Checkpoint(CheckpointError::Mismatch { field, .. })) => {
            assert_eq!(field, "epsilon")
        }
        other => panic!("{other:?}"),
    }
    let message = build_with(&task, &lattice::circle(9).unwrap(), SCHEDULE, &options)
        .unwrap_err()
        .to_string();
    assert!(message.contains("different build"), "{message}");
    // Damage in the middle is reported with its line number.
    let text = std::fs::read_to_string(&ckpt).unwrap();
    let mut damaged: Vec<&str> = text.lines().collect();
    damaged[5] = "{\"i\":oops}";
    let mut file = std::fs::File::create(&ckpt).unwrap();
    for l in &damaged {
        writeln!(file, "{l}").unwrap();
    }
    drop(file);
    match build_with(&task, &set, SCHEDULE, &options) {
        Err(BuildError::Checkpoint(CheckpointError::Corrupt { line, .. })) => assert_eq!(line, 6),
        other => panic!("{other:?}"),
    }
    std::fs::write(&ckpt, "not json\n").unwrap();
    assert!(matches!(
        build_with(&task, &set, SCHEDULE, &options),
        Err(BuildError::Checkpoint(CheckpointError::Corrupt {
            line: 1,
            ..
        }))
    ));
}
