//! External simulators that misbehave: one that hangs (and ignores SIGTERM), one started
//! through a shell prefix that outlives its shell, one that closes its output and goes on
//! running, one that writes an endless line. `refine` and `validate` end each within the answer
//! deadline, with a message that says what happened, and leave no process behind.

use std::path::Path;
use std::time::Duration;

use crate::common::{self, bounded, s};

/// A simulator script, the hello read (so the failure is the answer's), then `behaviour`.
fn script(dir: &Path, name: &str, behaviour: &str) -> String {
    let path = dir.join(name);
    let text = format!(
        "import os, signal, sys, time\n\
         signal.signal(signal.SIGTERM, signal.SIG_IGN)\n\
         sys.stdin.readline()\n\
         {behaviour}\n"
    );
    std::fs::write(&path, text).unwrap();
    s(&path).to_string()
}

/// Processes whose command line mentions `needle` (the simulator runs in a process group of
/// its own, so the run's group says nothing of it).
fn running(needle: &str) -> Vec<String> {
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let cmdline = entry.path().join("cmdline");
        if let Ok(bytes) = std::fs::read(cmdline) {
            let text = String::from_utf8_lossy(&bytes).replace('\0', " ");
            if text.contains(needle) {
                found.push(format!("{}: {text}", entry.file_name().to_string_lossy()));
            }
        }
    }
    found
}

#[test]
fn misbehaving_simulators_end_in_time_and_leave_nothing_running() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("star.ldb");
    common::ok(common::run(&[
        "build",
        "--subtask",
        "star",
        "--dims",
        "2",
        "--family",
        "circle",
        "--count",
        "6",
        "--epsilon",
        "0.25",
        "--max-radius",
        "2",
        "--out",
        s(&db),
    ]));
    let before = std::fs::read(&db).unwrap();
    let hang = script(dir.path(), "hang.py", "while True: time.sleep(1)");
    let closes = script(
        dir.path(),
        "closes.py",
        "os.close(1)\nwhile True: time.sleep(1)",
    );
    let endless = script(
        dir.path(),
        "endless.py",
        "sys.stdin.readline()\nwhile True: sys.stdout.write('x' * 65536); sys.stdout.flush()",
    );
    let cases = [
        (
            format!("python3 {hang}"),
            "no answer to request 0 within 2 s",
        ),
        // A shell that is not the simulator: `sh -c` forks for the assignment.
        (
            format!("X=1 python3 {hang}"),
            "no answer to request 0 within 2 s",
        ),
        (
            format!("X=1 python3 {closes}"),
            "no answer to request 0 within 2 s",
        ),
        (format!("python3 {endless}"), "longer than 16777216 bytes"),
    ];
    for (simulator, expected) in &cases {
        for command in ["refine", "validate"] {
            let mut args = vec![command, s(&db), "--simulator", simulator];
            args.extend(["--simulator-timeout", "2"]);
            if command == "validate" {
                args.extend(["--perturbations", "20", "--no-report", "--quiet"]);
            } else {
                args.extend(["--max-simulations", "20", "--quiet"]);
            }
            let run = bounded(&args, None, Duration::from_secs(30));
            run.refused(expected, 200);
            assert!(
                run.elapsed < Duration::from_secs(15),
                "{simulator}: {run:?}"
            );
            let script = simulator.rsplit(' ').next().unwrap();
            assert_eq!(
                running(script),
                Vec::<String>::new(),
                "{simulator} outlived {command}"
            );
        }
    }
    assert_eq!(
        std::fs::read(&db).unwrap(),
        before,
        "a failed refinement wrote"
    );
}
