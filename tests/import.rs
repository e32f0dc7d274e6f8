//! Outcomes of another simulator, imported: a plan's axes in common units are converted to SI
//! and unknown units named; outcomes as another simulator writes them (success as a bool,
//! outputs in its units) import in SI; bad lines are refused naming their line; a plan for a
//! built-in subtask imports into exactly the file `build` writes; and rays may stop at their
//! first failure.

mod common;

use std::path::Path;
use std::process::Output;

use common::{args, failed, json, ok, run, run_pinned, s};
use latticedb::db::Database;
use latticedb::predict::Predictor;
use rand::{Rng, SeedableRng};
use serde_json::Value;

/// A 2D plan (circle of 6, eps 0.5, D 1.9) with error axes `axes` into `plan`.
fn plan_2d(plan: &Path, axes: &str) -> Output {
    run(&args(
        "plan --dims 2 --family circle --count 6 --epsilon 0.5 --max-radius 1.9 --axes",
        &[axes, "--out", s(plan)],
    ))
}

/// The header line of a plan.
fn header(plan: &Path) -> Value {
    let text = std::fs::read_to_string(plan).unwrap();
    serde_json::from_str(text.lines().next().unwrap()).unwrap()
}

/// An outcome line as another simulator writes it: success as a bool, e_y in its units (the
/// id in mm, 0.5 degrees), then `extra` fields.
fn outcome(id: u64, extra: &str) -> String {
    format!(r#"{{"id": {id}, "success": true, "e_y": [{id}.0, 0.5]{extra}}}"#)
}

/// `text` written to `dir/outcomes.jsonl` and imported for `plan` into `dir/db.ldb`, outputs
/// named and united by `outputs`.
fn import(dir: &Path, plan: &Path, text: &str, outputs: &str) -> Output {
    let outcomes = dir.join("outcomes.jsonl");
    std::fs::write(&outcomes, text).unwrap();
    let db = dir.join("db.ldb");
    let a = [
        s(plan),
        "--outcomes",
        s(&outcomes),
        "--outputs",
        outputs,
        "--out",
        s(&db),
    ];
    run(&args("import --plan", &a))
}

#[test]
fn a_plan_s_axes_in_common_units_are_converted_to_si_and_unknown_ones_named() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.jsonl");
    ok(plan_2d(&plan, "x:mm:10,yaw:deg:18"));
    let header = header(&plan);
    let axes = &header["plan"]["error_axes"];
    assert_eq!(axes[0]["unit"], "metre");
    assert!((axes[0]["physical_per_lattice_unit"].as_f64().unwrap() - 0.01).abs() < 1e-15);
    assert_eq!(axes[1]["unit"], "radian");
    assert!(
        (axes[1]["physical_per_lattice_unit"].as_f64().unwrap() - 0.1 * std::f64::consts::PI).abs()
            < 1e-15
    );
    // The sampled radius is a whole number of steps, and the plan says so.
    assert_eq!(header["plan"]["max_radius"].as_f64(), Some(2.0));
    let err = failed(plan_2d(&plan, "x:furlong:1,y:m:1"));
    assert!(err.contains("unknown unit \"furlong\""), "{err}");
}

#[test]
fn outcomes_in_another_simulator_s_units_import_in_si() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.jsonl");
    ok(plan_2d(&plan, "x:mm:10,yaw:deg:18"));
    let samples = header(&plan)["plan"]["samples"].as_u64().unwrap();
    let good: String = (0..samples).map(|id| outcome(id, "") + "\n").collect();
    ok(import(dir.path(), &plan, &good, "dx:mm,dyaw:deg"));
    let db = dir.path().join("db.ldb");
    let info = json(run(&["info", s(&db), "--json"]));
    assert_eq!(info["output_axes"][0]["unit"], "metre");
    let q = json(run(&["query", s(&db), "--error", "0.0,0.0", "--json"]));
    let e_y = q["e_y"].as_array().unwrap();
    // Sample 0: 0 mm, and 0.5 degrees in radians as stored (converted in f64, then rounded to
    // f32).
    assert!(e_y[0].as_f64().unwrap().abs() < 1e-15, "{q}");
    let stored = f64::from((0.5 * std::f64::consts::PI / 180.0) as f32);
    assert_eq!(e_y[1].as_f64().unwrap(), stored, "{q}");
}

#[test]
fn bad_lines_of_another_simulator_are_refused_naming_their_line() {
    // An echo of the plan's fields, success as a number, a wrong output count (blaming
    // --outputs), NaN, an output beyond f32, outcomes of another plan.
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.jsonl");
    ok(plan_2d(&plan, "x:mm:10,yaw:deg:18"));
    let header = header(&plan);
    let samples = header["plan"]["samples"].as_u64().unwrap();
    let identity = format!(
        "{:08x}-{samples}",
        header["plan"]["directions_crc"].as_u64().unwrap()
    );
    let first_rest: String = (1..samples).map(|id| outcome(id, "") + "\n").collect();
    let cases = [
        (outcome(0, r#", "e_x": [0.0, 0.0]"#), "unknown field `e_x`"),
        (
            r#"{"id": 0, "success": 1, "e_y": [0.0, 0.5]}"#.to_string(),
            "expected a boolean",
        ),
        (
            r#"{"id": 0, "success": true, "e_y": [0.0, 0.5, 1.0]}"#.to_string(),
            "--outputs names 2 axes",
        ),
        (
            r#"{"id": 0, "success": true, "e_y": [NaN, 0.5]}"#.to_string(),
            "NaN and infinity are not JSON",
        ),
        // 1e42 mm is 1e39 m: finite in f64, beyond the f32 the file stores.
        (
            r#"{"id": 0, "success": true, "e_y": [1e42, 0.5]}"#.to_string(),
            "beyond the f32 range",
        ),
        (
            outcome(0, r#", "plan": "0badf00d-121""#),
            &format!("this plan is {identity}"),
        ),
    ];
    for (first, expected) in &cases {
        let text = format!("{first}\n{first_rest}");
        let err = failed(import(dir.path(), &plan, &text, "dx:mm,dyaw:deg"));
        assert!(
            err.contains("line 1") && err.contains(expected),
            "{first}: {err}"
        );
    }
}

#[test]
fn a_plan_for_a_built_in_subtask_imports_into_the_file_build_writes() {
    // Simulated by `latticedb simulate`, which stamps every line with the plan's identity.
    let dir = tempfile::tempdir().unwrap();
    let (plan, outcomes) = (dir.path().join("plan.jsonl"), dir.path().join("o.jsonl"));
    let (built, imported) = (
        dir.path().join("built.ldb"),
        dir.path().join("imported.ldb"),
    );
    let lattice = "--subtask star --dims 2 --family circle --count 6 --epsilon 0.1 \
                   --max-radius 2";
    // Both files record their creation time: pinned, or a second boundary between the two
    // commands would make them differ.
    ok(run_pinned(&args(
        &format!("build --quiet {lattice} --out"),
        &[s(&built)],
    )));
    ok(run(&args(&format!("plan {lattice} --out"), &[s(&plan)])));
    common::simulate_ask(&plan, &outcomes);
    assert!(std::fs::read_to_string(&outcomes)
        .unwrap()
        .contains("\"plan\":"));
    ok(run_pinned(&args(
        "import --plan",
        &[s(&plan), "--outcomes", s(&outcomes), "--out", s(&imported)],
    )));
    assert_eq!(
        std::fs::read(&built).unwrap(),
        std::fs::read(&imported).unwrap()
    );
}

/// The outcome lines of `outcomes` (for `plan`) an experimenter keeps who stops each ray at its
/// first failure, and how many lines there were.
fn stopped_at_first_failure(plan: &Path, outcomes: &Path) -> (String, usize) {
    let ray_of: Vec<(u64, u64)> = std::fs::read_to_string(plan)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            (
                v["direction"].as_u64().unwrap_or(u64::MAX),
                v["step"].as_u64().unwrap(),
            )
        })
        .collect();
    let text = std::fs::read_to_string(outcomes).unwrap();
    let lines: Vec<(&str, (u64, u64), bool)> = text
        .lines()
        .map(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            let failed = v["flags"].as_u64().unwrap() & 1 == 0;
            (l, ray_of[v["id"].as_u64().unwrap() as usize], failed)
        })
        .collect();
    let mut first_failure = std::collections::HashMap::new();
    for &(_, (ray, step), _) in lines.iter().filter(|(_, _, failed)| *failed) {
        let f = first_failure.entry(ray).or_insert(step);
        *f = (*f).min(step);
    }
    let kept: String = lines
        .iter()
        .filter(|(_, (ray, step), _)| first_failure.get(ray).is_none_or(|&f| *step <= f))
        .map(|(l, _, _)| format!("{l}\n"))
        .collect();
    (kept, lines.len())
}

#[test]
fn rays_may_stop_at_their_first_failure() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.jsonl");
    let outcomes = dir.path().join("outcomes.jsonl");
    ok(run(&args(
        "plan --subtask star --dims 2 --family circle --count 12 --epsilon 0.1 --max-radius 3 \
         --out",
        &[s(&plan)],
    )));
    common::simulate_ask(&plan, &outcomes);
    let full = dir.path().join("full.ldb");
    let import = |outcomes: &Path, out: &Path, extra: &[&str]| {
        let mut a = args("import --plan", &[s(&plan), "--outcomes", s(outcomes)]);
        a.extend(["--out", s(out)]);
        a.extend(extra);
        run(&a)
    };
    ok(import(&outcomes, &full, &[]));
    // The experimenter stops each ray at its first failure.
    let (kept, all) = stopped_at_first_failure(&plan, &outcomes);
    assert!(
        kept.lines().count() * 10 < all * 9,
        "the rays hardly stopped"
    );
    let stopped = dir.path().join("stopped.jsonl");
    std::fs::write(&stopped, kept).unwrap();
    let truncated = dir.path().join("truncated.ldb");
    let err = failed(import(&stopped, &truncated, &[]));
    assert!(err.contains("no outcome for sample"), "{err}");
    ok(import(
        &stopped,
        &truncated,
        &["--rays-stop-at-first-failure"],
    ));
    // Every verdict is the full import's: the rays' first boundaries are the same.
    let (a, b) = (
        Database::open(&full).unwrap(),
        Database::open(&truncated).unwrap(),
    );
    let (pa, pb) = (Predictor::new(&a), Predictor::new(&b));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    for _ in 0..300 {
        let e = [rng.gen_range(-3.2..3.2), rng.gen_range(-3.2..3.2)];
        let (x, _) = pa.predict(&e).unwrap();
        let (y, _) = pb.predict(&e).unwrap();
        assert_eq!(
            (x.success, x.success_boundary, x.success_conservative),
            (y.success, y.success_boundary, y.success_conservative),
            "{e:?}"
        );
    }
}
