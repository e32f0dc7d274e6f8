//! Every input surface of the command line fed what an attacker or an accident would feed it:
//! a FIFO, /dev/zero, a sparse file of gigabytes, an endless line, lying counts, a changed
//! plan, ambiguous error lists. Each is refused with a message that says what is wrong, exits
//! non-zero without aborting, in seconds, within a bounded memory, writing nothing.

use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

use crate::common::{self, bounded, s};

/// Seconds any refusal may take.
const LIMIT: Duration = Duration::from_secs(20);

/// Megabytes any refusal may use (a line of the 16 MiB cap, read twice over, fits).
const MEMORY_MB: i64 = 160;

/// A FIFO at `path`.
fn fifo(path: &Path) -> PathBuf {
    let c = std::ffi::CString::new(path.to_str().unwrap()).unwrap();
    // SAFETY: mkfifo(3) on a path in the test's own directory.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    path.to_path_buf()
}

/// A sparse file of `len` bytes beginning with `head`.
fn sparse(path: &Path, head: &[u8], len: u64) -> PathBuf {
    std::fs::write(path, head).unwrap();
    std::fs::OpenOptions::new()
        .write(true)
        .open(path)
        .unwrap()
        .set_len(len)
        .unwrap();
    path.to_path_buf()
}

/// A copy of a shipped database in `dir`.
fn shipped_copy(dir: &Path) -> PathBuf {
    let to = dir.join("place-2d-6.ldb");
    std::fs::copy(common::shipped("place-2d-6.ldb"), &to).unwrap();
    to
}

/// A plan of 13 samples of the 2D star.
fn small_plan(path: &Path) {
    common::ok(common::run(&[
        "plan",
        "--subtask",
        "star",
        "--dims",
        "2",
        "--family",
        "circle",
        "--count",
        "6",
        "--epsilon",
        "0.5",
        "--max-radius",
        "1",
        "--out",
        s(path),
    ]));
}

/// The input surfaces, each with `{}` where the hostile file goes.
fn surfaces(dir: &Path) -> Vec<Vec<String>> {
    let db = shipped_copy(dir);
    let plan = dir.join("good.plan.jsonl");
    small_plan(&plan);
    let out = s(&dir.join("never.ldb")).to_string();
    let db = s(&db).to_string();
    let plan = s(&plan).to_string();
    [
        vec!["probability", &db, "--empirical", "{}"],
        vec!["probability", &db, "--empirical", "{}", "--weighted"],
        vec!["probability", &db, "--mixture", "{}"],
        vec!["probability", &db, "--sigma", "0.01", "--criterion", "@{}"],
        vec!["refine", &db, "--tell", "{}"],
        vec!["import", "--plan", "{}", "--outcomes", &plan, "--out", &out],
        vec!["import", "--plan", &plan, "--outcomes", "{}", "--out", &out],
        vec!["query", &db, "--errors", "{}"],
        vec!["simulate", "--plan", "{}"],
        vec!["upgrade", "{}"],
        vec!["plot-curves", "{}", "--out", &out],
    ]
    .into_iter()
    .map(|a| a.into_iter().map(str::to_string).collect())
    .collect()
}

fn with(args: &[String], file: &Path) -> Vec<String> {
    args.iter().map(|a| a.replace("{}", s(file))).collect()
}

#[test]
fn fifos_devices_and_sparse_giants_are_refused_by_what_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = fifo(&dir.path().join("fifo"));
    let giant = sparse(&dir.path().join("giant"), b"x", 2 << 30);
    for args in surfaces(dir.path()) {
        bounded(&with(&args, &fifo), None, LIMIT).refused("FIFO", MEMORY_MB);
        bounded(&with(&args, Path::new("/dev/zero")), None, LIMIT)
            .refused("character device", MEMORY_MB);
        bounded(&with(&args, &giant), None, LIMIT).refused("bytes", MEMORY_MB);
        assert!(!dir.path().join("never.ldb").exists(), "{args:?} wrote");
    }
}

#[test]
fn an_endless_line_costs_a_bounded_buffer_then_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let line = dir.path().join("line");
    std::fs::write(&line, vec![b'7'; 20 << 20]).unwrap();
    for args in surfaces(dir.path()) {
        // A database is no lines, a criterion one small JSON document: both refused whole.
        let expected = match args[0].as_str() {
            "upgrade" => "not a latticedb database",
            _ if args.iter().any(|a| a.starts_with('@') || a == "--mixture") => "larger than the",
            _ => "longer than",
        };
        bounded(&with(&args, &line), None, LIMIT).refused(expected, MEMORY_MB);
    }
    let db = shipped_copy(dir.path());
    // Standard input that never ends a line, and one that never ends at all.
    bounded(
        &["query", s(&db), "--errors", "-"],
        Some(std::fs::File::open("/dev/zero").unwrap().into()),
        LIMIT,
    )
    .refused("standard input line 1: longer than", MEMORY_MB);
    let endless = Stdio::from(std::fs::File::open("/dev/urandom").unwrap());
    bounded(&["query", s(&db), "--errors", "-"], Some(endless), LIMIT).refused("", MEMORY_MB);
}

#[test]
fn an_old_file_of_terabytes_is_refused_before_it_is_read() {
    let dir = tempfile::tempdir().unwrap();
    let mut head = b"LATTICDB".to_vec();
    head.extend_from_slice(&1u32.to_le_bytes());
    for len in [64u64 << 30, 1 << 40] {
        let path = sparse(&dir.path().join(format!("v1-{len}")), &head, len);
        let run = bounded(&["upgrade", s(&path)], None, LIMIT);
        run.refused("larger than the 1073741824 bytes", MEMORY_MB);
        assert!(run.elapsed < Duration::from_secs(5), "{run:?}");
    }
}

#[test]
fn a_plan_that_lies_about_its_samples_or_was_changed_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("p.jsonl");
    small_plan(&plan);
    let text = std::fs::read_to_string(&plan).unwrap();
    let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
    let mut header: serde_json::Value = serde_json::from_str(&lines[0]).unwrap();
    header["plan"]["samples"] = serde_json::json!(1_000_000_000_000u64);
    let lying = dir.path().join("lying.jsonl");
    std::fs::write(&lying, format!("{header}\n{}\n", lines[1..].join("\n"))).unwrap();
    bounded(&["simulate", "--plan", s(&lying)], None, LIMIT).refused(
        "samples; its lattice and radial schedule have 13",
        MEMORY_MB,
    );
    let mut sample: serde_json::Value = serde_json::from_str(&lines[3]).unwrap();
    let doubled: Vec<f64> = sample["e_x"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| 2.0 * x.as_f64().unwrap())
        .collect();
    sample["e_x"] = serde_json::json!(doubled);
    lines[3] = sample.to_string();
    let changed = dir.path().join("changed.jsonl");
    std::fs::write(&changed, lines.join("\n") + "\n").unwrap();
    let outcomes = dir.path().join("o.jsonl");
    common::ok(common::run(&[
        "simulate",
        "--plan",
        s(&plan),
        "--out",
        s(&outcomes),
    ]));
    let out = dir.path().join("never.ldb");
    bounded(
        &[
            "import",
            "--plan",
            s(&changed),
            "--outcomes",
            s(&outcomes),
            "--out",
            s(&out),
        ],
        None,
        LIMIT,
    )
    .refused("line 4: not sample 2", MEMORY_MB);
    assert!(!out.exists());
}

#[test]
fn an_error_list_is_read_as_written_or_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = shipped_copy(dir.path());
    let list = |name: &str, text: &str| {
        let path = dir.path().join(name);
        std::fs::write(&path, text).unwrap();
        path
    };
    let twice = list("twice.csv", "x,y\nx,y\n0.001,0.002\n");
    bounded(&["query", s(&db), "--errors", s(&twice)], None, LIMIT).refused("line 2", MEMORY_MB);
    let semicolons = list("semi.csv", "0.001;0.002\n");
    bounded(&["query", s(&db), "--errors", s(&semicolons)], None, LIMIT)
        .refused("line 1: not a number", MEMORY_MB);
    let header = list("header.csv", "\nx, y\n0.001,0.002\n");
    let answered = common::ok(common::run(&["query", s(&db), "--errors", s(&header)]));
    assert_eq!(String::from_utf8_lossy(&answered.stdout).lines().count(), 1);
}
