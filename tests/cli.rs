//! The `latticedb` binary, run as a user would.

mod common;

use common::run as latticedb;

#[test]
fn lattice_json_reports_the_papers_6d_lattice() {
    let out = latticedb(&["lattice", "--dims", "6", "--delta", "0.8", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["dims"], 6);
    assert_eq!(v["directions"], 98);
    assert!(v["cells"].as_u64().unwrap() > 5000);
    assert!((v["covering_radius"].as_f64().unwrap() - 1.073).abs() < 2e-3);
}

#[test]
fn lattice_without_flags_is_the_papers_6d_lattice() {
    let out = latticedb(&["lattice", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(
        (v["dims"].as_u64(), v["directions"].as_u64()),
        (Some(6), Some(98))
    );
}

#[test]
fn lattice_by_count_for_each_family() {
    for (args, directions) in [
        (
            vec!["--dims", "2", "--count", "12", "--family", "circle"],
            12,
        ),
        (
            vec!["--dims", "3", "--count", "42", "--family", "geodesic"],
            42,
        ),
        (vec!["--dims", "6", "--count", "1004"], 1004),
    ] {
        let mut all = vec!["lattice", "--json"];
        all.extend(&args);
        let out = latticedb(&all);
        assert!(
            out.status.success(),
            "{args:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(v["directions"], directions, "{args:?}");
    }
}

#[test]
fn human_table_names_every_figure() {
    let out = latticedb(&[
        "lattice", "--dims", "3", "--count", "12", "--family", "geodesic",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for key in ["directions", "cells", "covering radius", "build time"] {
        assert!(text.contains(key), "missing {key}: {text}");
    }
}

#[test]
fn bad_arguments_fail_with_a_message_not_a_panic() {
    for args in [
        vec!["lattice", "--dims", "9", "--delta", "0.5"],
        vec![
            "lattice", "--dims", "3", "--count", "40", "--family", "geodesic",
        ],
        vec![
            "lattice", "--dims", "3", "--delta", "0.5", "--family", "circle",
        ],
        vec!["lattice", "--dims", "6", "--delta", "nan"],
        vec!["lattice", "--delta", "0.5", "--count", "12"],
        vec![
            "lattice", "--family", "geodesic", "--delta", "0.5", "--dims", "3",
        ],
    ] {
        let out = latticedb(&args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{args:?}: {err}");
        assert!(!err.trim().is_empty(), "{args:?}: no message");
    }
    // A negative number is a value to judge, not a flag clap does not know: our own message
    // answers, naming the argument.
    for (args, expected) in [
        ("lattice --dims 3 --delta -0.5", "delta = -0.5"),
        (
            "build --subtask star --dims 2 --family circle --count 8 --epsilon -0.1 \
             --max-radius 2 --out never.ldb",
            "epsilon = -0.1",
        ),
    ] {
        let args: Vec<&str> = args.split_whitespace().collect();
        let out = latticedb(&args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(expected), "{args:?}: {err}");
    }
}

#[test]
fn build_info_and_query_work_as_documented() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("star3.ldb");
    let file_arg = file.to_str().unwrap();
    let out = latticedb(&[
        "build",
        "--subtask",
        "star",
        "--dims",
        "3",
        "--family",
        "geodesic",
        "--count",
        "42",
        "--epsilon",
        "0.05",
        "--max-radius",
        "2",
        "--out",
        file_arg,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );

    let out = latticedb(&["info", file_arg, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["name"], "star3");
    assert_eq!(v["subtask"], "star-3d");
    assert_eq!(v["dims"], 3);
    assert_eq!(v["directions"], 42);
    assert_eq!(v["samples"], 1 + 42 * 40);
    assert_eq!(v["generation"], 1);
    // Where the size goes: 27 bytes per 3D cell record, M = 3 f32 outputs and one u32 flag per
    // sample, and the sections (with the header and padding) make the whole file.
    let file_bytes = std::fs::metadata(&file).unwrap().len();
    assert_eq!(v["file_bytes"].as_u64(), Some(file_bytes));
    let sections = v["section_bytes"].as_object().unwrap();
    assert_eq!(sections.len(), 10);
    let cells = v["cells"].as_u64().unwrap();
    assert_eq!(sections["cell_records"].as_u64(), Some(cells * 27));
    assert_eq!(
        sections["sample_outputs"].as_u64(),
        Some((1 + 42 * 40) * 3 * 4)
    );
    assert_eq!(sections["sample_flags"].as_u64(), Some((1 + 42 * 40) * 4));
    assert_eq!(sections["directions"].as_u64(), Some(42 * 3 * 8));
    let total: u64 = sections.values().map(|b| b.as_u64().unwrap()).sum();
    assert!(
        total < file_bytes && file_bytes - total < 128 + 10 * 32 + 10 * 64,
        "{total} bytes of sections in a file of {file_bytes}"
    );

    let out = latticedb(&["query", file_arg, "--error", "0.1,0,0", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["status"], "ok");
    assert_eq!(v["success_conservative"], true);
    assert!(v["success_interpolated"].as_f64().unwrap() > 0.99);
    assert!(v["margin"].as_f64().unwrap() > 1.0);
    assert!((v["e_y"][0].as_f64().unwrap() - 0.1f64.sin()).abs() < 1e-3);

    // Beyond D: unknown, not a guess. Negative values parse.
    let out = latticedb(&["query", file_arg, "--error", "-3,0,0", "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["status"], "unknown");

    // Wrong dimension: an error message, not a panic.
    let out = latticedb(&["query", file_arg, "--error", "0.1,0"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("2 coordinates"));
}

#[test]
fn info_on_a_damaged_file_exits_non_zero_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e2.ldb");
    let file_arg = file.to_str().unwrap();
    let out = latticedb(&[
        "build",
        "--subtask",
        "ellipsoid",
        "--dims",
        "2",
        "--family",
        "circle",
        "--count",
        "6",
        "--epsilon",
        "0.5",
        "--max-radius",
        "2",
        "--out",
        file_arg,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let out = latticedb(&["info", file_arg]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("truncated") && err.contains("e2.ldb"), "{err}");
    assert!(!err.contains("panicked"));
}

#[test]
fn ipc_layout_prints_the_checked_in_contract() {
    let out = common::ok(latticedb(&["ipc-layout", "--json"]));
    let checked_in = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/ipc-types/contract.json"
    ))
    .unwrap();
    assert_eq!(String::from_utf8(out.stdout).unwrap(), checked_in);
    let text = String::from_utf8(common::ok(latticedb(&["ipc-layout"])).stdout).unwrap();
    for needle in [
        "latticedb/{database}/batch",
        "BatchRequest -> [PredictResponse], then ring doorbell",
        "doorbell-probability",
        "bad_layout",
        "PredictRequest[512]",
    ] {
        assert!(text.contains(needle), "{needle} missing from:\n{text}");
    }
}
