//! The `latticedb` binary, run as a user would: `lattice`, `build`, `info`, `query` (one error,
//! and a file of errors), `ipc-layout`, and bad arguments.

mod common;

use std::path::{Path, PathBuf};

use common::{args, failed, json, ok, run as latticedb, s, text};
use latticedb::cells::Cells;
use latticedb::db::Database;
use latticedb::lattice;
use latticedb::predict::Predictor;
use rand::{Rng, SeedableRng};
use serde_json::Value;

#[test]
fn lattice_json_reports_the_papers_6d_lattice() {
    let v = json(latticedb(&[
        "lattice", "--dims", "6", "--delta", "0.8", "--json",
    ]));
    assert_eq!(v["dims"], 6);
    assert_eq!(v["directions"], 98);
    assert!(v["cells"].as_u64().unwrap() > 5000);
    assert!((v["covering_radius"].as_f64().unwrap() - 1.073).abs() < 2e-3);
}

#[test]
fn lattice_without_flags_is_the_papers_6d_lattice() {
    let v = json(latticedb(&["lattice", "--json"]));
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
fn the_human_table_gives_the_lattice_s_figures() {
    // The icosahedron: every figure as the library computes it for the same directions.
    let set = lattice::icosahedron();
    let cells = Cells::build(&set).unwrap();
    let table = text(latticedb(&args(
        "lattice --dims 3 --count 12 --family geodesic",
        &[],
    )));
    let row = |key: &str| -> String {
        let line = table.lines().find(|l| l.starts_with(key));
        let line = line.unwrap_or_else(|| panic!("no {key} in:\n{table}"));
        line[key.len()..].trim().to_string()
    };
    assert_eq!(row("dimensions"), "3");
    assert_eq!(row("directions"), set.len().to_string());
    assert_eq!(row("cells"), cells.len().to_string());
    assert_eq!(cells.len(), 20, "the icosahedron's faces");
    let degrees = |rad: f64| format!("{rad:.4} rad ({:.2} deg)", rad.to_degrees());
    assert_eq!(row("covering radius"), degrees(cells.covering_radius_rad()));
    let min_angle = set.min_neighbour_angle_rad();
    assert_eq!(row("min neighbour angle"), degrees(min_angle));
    assert_eq!(row("hull jitter"), format!("{:e}", cells.jitter()));
    let seconds: f64 = row("build time")
        .split_whitespace()
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!((0.0..60.0).contains(&seconds), "{seconds} s");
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

/// The 3D star (epsilon 0.05: 1 + 42 * 40 samples) built by the command line into `dir`.
fn star_3d(dir: &Path) -> PathBuf {
    let file = dir.join("star3.ldb");
    ok(latticedb(&common::star_3d_args_with_epsilon(&file, "0.05")));
    file
}

#[test]
fn info_reports_the_file_as_the_library_opens_it() {
    let dir = tempfile::tempdir().unwrap();
    let file = star_3d(dir.path());
    let db = Database::open(&file).unwrap();
    let v = json(latticedb(&["info", s(&file), "--json"]));
    assert_eq!(v["name"], "star3");
    assert_eq!(v["subtask"], "star-3d");
    assert_eq!(v["dims"], 3);
    assert_eq!(v["directions"], 42);
    assert_eq!(v["samples"], 1 + 42 * 40);
    assert_eq!(v["generation"], 1);
    // The counts and figures are the file's, as the library reads it.
    assert_eq!(v["directions"].as_u64(), Some(db.direction_count() as u64));
    assert_eq!(v["cells"].as_u64(), Some(db.cells().len() as u64));
    assert_eq!(v["samples"].as_u64(), Some(db.sample_count() as u64));
    assert_eq!(v["radial_steps"].as_u64(), Some(db.radial_steps() as u64));
    assert_eq!(v["epsilon"].as_f64(), Some(db.epsilon()));
    assert_eq!(v["max_radius"].as_f64(), Some(db.max_radius()));
    let covering = db.cells().covering_radius_rad();
    assert_eq!(v["covering_radius"].as_f64(), Some(covering));
    assert_eq!(v["simulations"].as_u64(), Some(db.simulations()));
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
}

#[test]
fn query_reports_the_library_s_prediction_of_the_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = star_3d(dir.path());
    let db = Database::open(&file).unwrap();
    let v = json(latticedb(&[
        "query",
        s(&file),
        "--error",
        "0.1,0,0",
        "--json",
    ]));
    assert_eq!(v["status"], "ok");
    assert_eq!(v["success_conservative"], true);
    assert!(v["success_interpolated"].as_f64().unwrap() > 0.99);
    assert!(v["margin"].as_f64().unwrap() > 1.0);
    assert!((v["e_y"][0].as_f64().unwrap() - 0.1f64.sin()).abs() < 1e-3);
    for (arg, error) in [
        ("0.1,0,0", [0.1, 0.0, 0.0]),
        ("0.3,-0.2,0.15", [0.3, -0.2, 0.15]),
    ] {
        let v = json(latticedb(&["query", s(&file), "--error", arg, "--json"]));
        // The radius is the error's norm in lattice units.
        let norm = error
            .iter()
            .zip(db.scales())
            .map(|(e, s)| (e / s).powi(2))
            .sum::<f64>()
            .sqrt();
        let radius = v["radius"].as_f64().unwrap();
        assert!(
            (radius - norm).abs() < 1e-12,
            "{arg}: radius {radius}, norm {norm}"
        );
        // Every figure is the library's prediction for the same error in the same file.
        let (p, e_y) = Predictor::new(&db).predict(&error).unwrap();
        assert_eq!(radius, p.radius_lattice_units, "{arg}");
        assert_eq!(v["success"], p.success, "{arg}");
        assert_eq!(v["success_boundary"], p.success_boundary, "{arg}");
        assert_eq!(v["success_conservative"], p.success_conservative, "{arg}");
        assert_eq!(v["margin"].as_f64(), Some(p.margin_lattice_units), "{arg}");
        let boundary = p.boundary_radius_lattice_units;
        assert_eq!(v["boundary_radius"].as_f64(), Some(boundary), "{arg}");
        assert_eq!(v["cell"].as_u64(), Some(u64::from(p.cell)), "{arg}");
        let printed: Vec<f64> = serde_json::from_value(v["e_y"].clone()).unwrap();
        assert_eq!(printed, e_y, "{arg}");
    }
}

#[test]
fn query_beyond_d_is_unknown_and_a_wrong_dimension_is_an_error() {
    let dir = tempfile::tempdir().unwrap();
    let file = star_3d(dir.path());
    // Beyond D: unknown, not a guess. Negative values parse.
    let v = json(latticedb(&[
        "query",
        s(&file),
        "--error",
        "-3,0,0",
        "--json",
    ]));
    assert_eq!(v["status"], "unknown");
    assert_eq!(v["radius"].as_f64(), Some(3.0));
    // Wrong dimension: an error message, not a panic.
    let err = failed(latticedb(&["query", s(&file), "--error", "0.1,0"]));
    assert!(err.contains("2 coordinates"), "{err}");
}

#[test]
fn info_on_a_damaged_file_exits_non_zero_with_the_reason() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("e2.ldb");
    ok(latticedb(&args(
        "build --subtask ellipsoid --dims 2 --family circle --count 6 --epsilon 0.5 \
         --max-radius 2 --out",
        &[s(&file)],
    )));
    let bytes = std::fs::read(&file).unwrap();
    std::fs::write(&file, &bytes[..bytes.len() / 2]).unwrap();
    let err = failed(latticedb(&["info", s(&file)]));
    assert!(err.contains("truncated") && err.contains("e2.ldb"), "{err}");
    assert!(!err.contains("panicked"));
}

#[test]
fn ipc_layout_prints_the_checked_in_contract() {
    let checked_in = std::fs::read_to_string(common::repo("ipc-types/contract.json")).unwrap();
    assert_eq!(text(latticedb(&["ipc-layout", "--json"])), checked_in);
    let text = text(latticedb(&["ipc-layout"]));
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

/// The 2D star on 12 directions up to D = 3, built into `dir`, and 300 random errors around it
/// (one `x,y` line each).
fn star_2d_and_errors(dir: &Path) -> (PathBuf, String) {
    let file = dir.join("star2.ldb");
    ok(latticedb(&args(
        "build --quiet --subtask star --dims 2 --family circle --count 12 --epsilon 0.1 \
         --max-radius 3 --out",
        &[s(&file)],
    )));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let errors: String = (0..300)
        .map(|_| {
            let e = [rng.gen_range(-3.2..3.2), rng.gen_range(-3.2..3.2)];
            format!("{},{}\n", e[0], e[1])
        })
        .collect();
    (file, errors)
}

#[test]
fn query_answers_a_file_of_errors_in_order_as_single_queries() {
    // A batch from a file: JSON lines, and CSV, each in order and as `query --error` answers.
    let dir = tempfile::tempdir().unwrap();
    let (db, errors) = star_2d_and_errors(dir.path());
    let file = dir.path().join("errors.csv");
    std::fs::write(&file, format!("x,y\n{errors}")).unwrap();
    let jsonl = text(latticedb(&["query", s(&db), "--errors", s(&file)]));
    let csv = text(latticedb(&["query", s(&db), "--errors", s(&file), "--csv"]));
    let answers: Vec<Value> = jsonl
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(answers.len(), 300);
    assert_eq!(csv.lines().count(), 301);
    for (i, line) in errors.lines().enumerate().step_by(37) {
        let single = json(latticedb(&["query", s(&db), "--error", line, "--json"]));
        assert_eq!(answers[i], single, "line {i}");
        let row: Vec<&str> = csv.lines().nth(i + 1).unwrap().split(',').collect();
        assert_eq!(row[0], single["status"].as_str().unwrap());
    }
}

#[test]
fn query_refuses_a_file_of_errors_at_its_first_bad_line() {
    let dir = tempfile::tempdir().unwrap();
    let (db, _) = star_2d_and_errors(dir.path());
    // A plan is not a file of errors: its header line is refused.
    let plan = dir.path().join("plan.jsonl");
    ok(latticedb(&args(
        "plan --subtask star --dims 2 --family circle --count 12 --epsilon 0.1 --max-radius 3 \
         --out",
        &[s(&plan)],
    )));
    let err = failed(latticedb(&["query", s(&db), "--errors", s(&plan)]));
    assert!(err.contains("line 1"), "{err}");
    // Only the first line may be a header: a row of names further down (a missing value
    // written as NA) is refused, not skipped, so no answer lands on another error's row.
    let file = dir.path().join("errors.csv");
    std::fs::write(&file, "x,y\n0.1,0.2\n\nNA,NA\n0.3,0.1\n").unwrap();
    let err = failed(latticedb(&["query", s(&db), "--errors", s(&file), "--csv"]));
    assert!(
        err.contains("line 4") && err.contains("not a number"),
        "{err}"
    );
}
