//! Outcomes measured elsewhere: `plan`, an external script (Python) or sharded `simulate`, then
//! `import`, give the same predictions as a direct build; bad outcome files name their first bad
//! line. Also the `probability` and `query --criterion` commands on such files.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{args, failed, json, ok, run as latticedb, s};
use latticedb::db::Database;
use latticedb::predict::Predictor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The 3D star built directly into `dir/direct.ldb`.
fn direct_build(dir: &Path) -> PathBuf {
    let out = dir.join("direct.ldb");
    ok(latticedb(&common::star_3d_args(&out)));
    out
}

/// The 3D star's plan, `dir/star3.plan.jsonl`.
fn make_plan(dir: &Path) -> PathBuf {
    let plan = dir.join("star3.plan.jsonl");
    let mut a = vec![
        "plan".to_string(),
        "--out".to_string(),
        s(&plan).to_string(),
    ];
    a.extend(common::star_3d("0.1"));
    ok(latticedb(&a));
    plan
}

/// `import` of `outcomes` for `plan` into `out`, with `extra` arguments.
fn import(plan: &Path, outcomes: &Path, out: &Path, extra: &[&str]) -> std::process::Output {
    let mut a = args(
        "import --plan",
        &[s(plan), "--outcomes", s(outcomes), "--out", s(out)],
    );
    a.extend(extra);
    latticedb(&a)
}

/// Predictions of two databases agree at 5000 random errors (and their stored samples match).
fn assert_same_predictions(a: &Path, b: &Path) {
    let (da, db) = (Database::open(a).unwrap(), Database::open(b).unwrap());
    assert_eq!(da.flags(), db.flags());
    assert_eq!(da.rays().offsets, db.rays().offsets);
    assert_eq!(da.rays().boundaries, db.rays().boundaries);
    let worst = da
        .outputs()
        .iter()
        .zip(db.outputs())
        .map(|(x, y)| (f64::from(*x) - f64::from(*y)).abs())
        .fold(0.0, f64::max);
    assert!(worst <= 1e-12, "stored outputs differ by {worst}");
    let (pa, pb) = (Predictor::new(&da), Predictor::new(&db));
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    for _ in 0..5000 {
        let x: Vec<f64> = (0..3).map(|_| rng.gen_range(-2.0..2.0)).collect();
        let ((qa, ya), (qb, yb)) = (pa.predict(&x).unwrap(), pb.predict(&x).unwrap());
        assert_eq!(qa.status, qb.status);
        assert_eq!(qa.success, qb.success);
        assert_eq!(qa.success_conservative, qb.success_conservative);
        assert!((qa.margin_lattice_units - qb.margin_lattice_units).abs() < 1e-12);
        for (u, v) in ya.iter().zip(&yb) {
            assert!((u - v).abs() < 1e-12 || (u.is_nan() && v.is_nan()));
        }
    }
}

#[test]
fn plan_then_python_then_import_equals_a_direct_build() {
    let dir = tempfile::tempdir().unwrap();
    let direct = direct_build(dir.path());
    let plan = make_plan(dir.path());
    let text = std::fs::read_to_string(&plan).unwrap();
    assert_eq!(
        text.lines().count(),
        1 + 841,
        "header and 1 + 42 * 20 samples"
    );
    let outcomes = dir.path().join("outcomes.jsonl");
    let script = common::repo("tests/scripts/external_star.py");
    let py = Command::new("python3")
        .arg(&script)
        .arg(&plan)
        .arg(&outcomes)
        .output()
        .expect("python3 runs (installed by .ci/run)");
    assert!(
        py.status.success(),
        "{}",
        String::from_utf8_lossy(&py.stderr)
    );
    let imported = dir.path().join("imported.ldb");
    let outputs = ["--outputs", "out_e1,out_e2,out_e3"];
    ok(import(&plan, &outcomes, &imported, &outputs));
    assert_same_predictions(&direct, &imported);
    let v = json(latticedb(&["info", s(&imported), "--json"]));
    assert_eq!(v["subtask"], "star-3d");
    assert_eq!(v["samples"], 841);
}

#[test]
fn sharded_simulate_then_import_equals_a_direct_build() {
    let dir = tempfile::tempdir().unwrap();
    let direct = direct_build(dir.path());
    let plan = make_plan(dir.path());
    let mut all = String::new();
    for shard in ["0/3", "1/3", "2/3"] {
        let a = args(
            "simulate --subtask star --plan",
            &[s(&plan), "--shard", shard],
        );
        all.push_str(&common::text(latticedb(&a)));
    }
    let outcomes = dir.path().join("shards.jsonl");
    std::fs::write(&outcomes, all).unwrap();
    let imported = dir.path().join("sharded.ldb");
    ok(import(&plan, &outcomes, &imported, &[]));
    assert_same_predictions(&direct, &imported);
    // The wrong subtask for a plan is refused.
    let wrong = failed(latticedb(&[
        "simulate",
        "--plan",
        s(&plan),
        "--subtask",
        "ellipsoid",
    ]));
    assert!(wrong.contains("file was made for"), "{wrong}");
}

/// Outcome files of the 3D star's plan, each with one fault (`good` holds its every line), and
/// the message naming the fault's line.
fn bad_outcome_files(good: &[&str]) -> Vec<(String, &'static str)> {
    let with_line = |at: usize, line: &str| {
        let mut lines: Vec<&str> = good.to_vec();
        lines[at] = line;
        lines.join("\n")
    };
    vec![
        (good[..840].join("\n"), "no outcome for sample 840"),
        (
            format!("{}\n{}", good.join("\n"), good[7]),
            "line 842: sample 7 again (first on line 8)",
        ),
        (
            with_line(4, r#"{"id": 4, "flags": 1, "e_y": [0.1, 0.2]}"#),
            "line 5: e_y has 2 values, but the subtask star-3d has 3 outputs",
        ),
        (
            format!(
                "{}\n{{\"id\": 9999, \"flags\": 1, \"e_y\": [0, 0, 0]}}",
                good.join("\n")
            ),
            "line 842: sample id 9999 is not in the plan",
        ),
        (
            with_line(0, r#"{"id": 0, "flags": 1, "e_y": [NaN, 0, 0]}"#),
            "line 1:",
        ),
        (
            with_line(0, r#"{"id": 0, "e_y": [0, 0, 0]}"#),
            "line 1: missing flags",
        ),
    ]
}

#[test]
fn bad_outcome_files_name_the_first_bad_line() {
    let dir = tempfile::tempdir().unwrap();
    let plan = make_plan(dir.path());
    let good = common::text(latticedb(&args(
        "simulate --subtask star --plan",
        &[s(&plan)],
    )));
    let lines: Vec<&str> = good.lines().collect();
    for (i, (text, expected)) in bad_outcome_files(&lines).iter().enumerate() {
        let outcomes = dir.path().join(format!("bad{i}.jsonl"));
        std::fs::write(&outcomes, text).unwrap();
        let out_db = dir.path().join(format!("bad{i}.ldb"));
        let stderr = failed(import(&plan, &outcomes, &out_db, &[]));
        assert!(stderr.contains(expected), "case {i}: {stderr}");
        assert!(!out_db.exists(), "case {i} wrote a file");
    }
}

#[test]
fn a_plan_that_is_not_a_plan_is_refused_at_its_first_line() {
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("fake.jsonl");
    std::fs::write(&fake, "{\"id\": 0}\n").unwrap();
    let stderr = failed(import(&fake, &fake, &dir.path().join("x.ldb"), &[]));
    assert!(stderr.contains("line 1: not a plan header"), "{stderr}");
}

#[test]
fn probability_and_criterion_queries_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("star3.ldb");
    ok(latticedb(&common::star_3d_args_with_epsilon(&db, "0.05")));
    let run = |extra: &[&str]| -> serde_json::Value {
        let mut a = vec!["probability", s(&db), "--json"];
        a.extend(extra);
        json(latticedb(&a))
    };
    let qmc = run(&["--sigma", "0.5,0.5,0.5"]);
    let directional = run(&["--sigma", "0.5,0.5,0.5", "--estimator", "directional"]);
    let (a, b) = (
        qmc["probability"].as_f64().unwrap(),
        directional["probability"].as_f64().unwrap(),
    );
    let se = (qmc["standard_error"].as_f64().unwrap().powi(2)
        + directional["standard_error"].as_f64().unwrap().powi(2))
    .sqrt();
    assert!(
        (a - b).abs() < 4.0 * se,
        "qmc {a} vs directional {b} (se {se})"
    );
    assert!(a > 0.5 && a < 1.0);
    for key in ["standard_error", "mass_beyond", "samples", "estimator"] {
        assert!(qmc.get(key).is_some(), "{key}");
    }
    // A full covariance and an off-centre mean.
    let full = run(&[
        "--mean",
        "0.2,-0.1,0",
        "--cov",
        "0.25,0.05,0,0.05,0.2,0,0,0,0.3",
    ]);
    assert!(full["probability"].as_f64().unwrap() > 0.3);
    // A stricter criterion can only lower the probability.
    let strict = run(&[
        "--sigma",
        "0.5,0.5,0.5",
        "--criterion",
        r#"{"bounds": {"box": {"lower": [-0.3, -1e9, -1e9], "upper": [0.3, 1e9, 1e9]}}}"#,
    ]);
    assert!(strict["probability"].as_f64().unwrap() < a);
    // Not positive definite: an error naming it, non-zero exit.
    let bad = failed(latticedb(&[
        "probability",
        s(&db),
        "--cov",
        "1,2,0,2,1,0,0,0,1",
    ]));
    assert!(bad.contains("not positive definite"), "{bad}");
    // A criterion on a query.
    let query = |extra: &[&str]| {
        let mut a = args("query --error 0.5,0,0 --json", &[s(&db)]);
        a.extend(extra);
        json(latticedb(&a))
    };
    let v = query(&[
        "--criterion",
        r#"{"bounds": {"box": {"lower": [-0.3, -1e9, -1e9], "upper": [0.3, 1e9, 1e9]}}}"#,
    ]);
    // e_y,0 = sin(0.5) ~ 0.48 is beyond the 0.3 bound: no longer a success.
    assert_eq!(v["success"], false);
    let v = query(&[]);
    assert_eq!(v["success"], true);
}

#[test]
fn plans_refuse_unnamed_repeated_and_overflowing_axes() {
    use latticedb::lattice;
    use latticedb::plan::Plan;
    use latticedb::radial::RadialSchedule;
    use latticedb::subtask::{ErrorAxis, Unit};
    let set = lattice::circle(6).unwrap();
    let schedule = RadialSchedule {
        epsilon: 0.5,
        max_radius: 5.0,
    };
    let plan = |axes: &[(&str, f64)]| {
        let axes = axes
            .iter()
            .map(|&(name, scale)| ErrorAxis::new(name, Unit::Metre, scale))
            .collect();
        Plan::new("external", serde_json::Value::Null, axes, &set, schedule)
    };
    assert!(plan(&[("x", 0.01), ("y", 0.01)]).is_ok());
    for (axes, message) in [
        (
            vec![("x", 0.01), ("x", 0.01)],
            "error axis name \"x\" is given twice",
        ),
        (vec![("", 0.01), ("y", 0.01)], "error axis 0 has no name"),
        // 1e308 m per lattice unit is finite, but D = 5 of them is not: the plan's farthest
        // points would be written as JSON null.
        (
            vec![("x", 1e308), ("y", 0.01)],
            "error axis \"x\": 1e308 per lattice unit",
        ),
        (
            vec![("x", 0.01), ("y", -1.0)],
            "error axis \"y\": -1.0 per lattice unit",
        ),
    ] {
        let err = plan(&axes).unwrap_err().to_string();
        assert!(err.contains(message), "{axes:?}: {err}");
    }
    // A plan file's header is checked the same way when it is read back: a crafted one with a
    // repeated axis is refused before any outcome is read.
    let mut header = plan(&[("x", 0.01), ("y", 0.01)]).unwrap().header;
    header.error_axes[1].name = "x".into();
    let err = Plan::from_header(header).unwrap_err().to_string();
    assert!(err.contains("given twice"), "{err}");
    // Output axes given at import: the same rules, before the outcomes are read.
    use latticedb::subtask::OutputAxis;
    let dir = tempfile::tempdir().unwrap();
    let outcomes = dir.path().join("none.jsonl");
    std::fs::write(&outcomes, "").unwrap();
    for (names, message) in [
        (["a", "a"], "output axis name \"a\" is given twice"),
        (["", "b"], "output axis 0 has no name"),
    ] {
        let axes = names
            .iter()
            .map(|n| OutputAxis::new(n, Unit::Metre))
            .collect();
        let err = plan(&[("x", 0.01), ("y", 0.01)])
            .unwrap()
            .import(&outcomes, Some(axes))
            .unwrap_err()
            .to_string();
        assert!(err.contains(message), "{names:?}: {err}");
    }
}
