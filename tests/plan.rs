//! Outcomes measured elsewhere: `plan`, an external script (Python) or sharded `simulate`, then
//! `import`, give the same predictions as a direct build; bad outcome files name their first bad
//! line. Also the `probability` and `query --criterion` commands on such files.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use latticedb::db::Database;
use latticedb::predict::Predictor;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn latticedb(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_latticedb"))
        .args(args)
        .output()
        .expect("binary runs")
}

fn ok(out: Output) -> Output {
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn p(path: &Path) -> &str {
    path.to_str().unwrap()
}

const LATTICE: [&str; 10] = [
    "--dims",
    "3",
    "--family",
    "geodesic",
    "--count",
    "42",
    "--epsilon",
    "0.1",
    "--max-radius",
    "2",
];

fn direct_build(dir: &Path) -> PathBuf {
    let out = dir.join("direct.ldb");
    let mut args = vec!["build", "--subtask", "star", "--quiet", "--out", p(&out)];
    args.extend(LATTICE);
    ok(latticedb(&args));
    out
}

fn make_plan(dir: &Path) -> PathBuf {
    let plan = dir.join("star3.plan.jsonl");
    let mut args = vec!["plan", "--subtask", "star", "--out", p(&plan)];
    args.extend(LATTICE);
    ok(latticedb(&args));
    plan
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
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/external_star.py");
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
    ok(latticedb(&[
        "import",
        "--plan",
        p(&plan),
        "--outcomes",
        p(&outcomes),
        "--outputs",
        "out_e1,out_e2,out_e3",
        "--out",
        p(&imported),
    ]));
    assert_same_predictions(&direct, &imported);
    let info = ok(latticedb(&["info", p(&imported), "--json"]));
    let v: serde_json::Value = serde_json::from_slice(&info.stdout).unwrap();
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
        let out = ok(latticedb(&[
            "simulate",
            "--plan",
            p(&plan),
            "--subtask",
            "star",
            "--shard",
            shard,
        ]));
        all.push_str(&String::from_utf8(out.stdout).unwrap());
    }
    let outcomes = dir.path().join("shards.jsonl");
    std::fs::write(&outcomes, all).unwrap();
    let imported = dir.path().join("sharded.ldb");
    ok(latticedb(&[
        "import",
        "--plan",
        p(&plan),
        "--outcomes",
        p(&outcomes),
        "--out",
        p(&imported),
    ]));
    assert_same_predictions(&direct, &imported);
    // The wrong subtask for a plan is refused.
    let wrong = latticedb(&["simulate", "--plan", p(&plan), "--subtask", "ellipsoid"]);
    assert!(!wrong.status.success());
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("file was made for"));
}

#[test]
fn bad_outcome_files_name_the_first_bad_line() {
    let dir = tempfile::tempdir().unwrap();
    let plan = make_plan(dir.path());
    let good = ok(latticedb(&[
        "simulate",
        "--plan",
        p(&plan),
        "--subtask",
        "star",
    ]))
    .stdout;
    let good = String::from_utf8(good).unwrap();
    let lines: Vec<&str> = good.lines().collect();
    let cases: Vec<(String, &str)> = vec![
        (lines[..840].join("\n"), "no outcome for sample 840"),
        (
            format!("{}\n{}", lines.join("\n"), lines[7]),
            "line 842: sample 7 again (first on line 8)",
        ),
        (
            lines
                .iter()
                .enumerate()
                .map(|(i, l)| {
                    if i == 4 {
                        r#"{"id": 4, "flags": 1, "e_y": [0.1, 0.2]}"#.to_string()
                    } else {
                        l.to_string()
                    }
                })
                .collect::<Vec<_>>()
                .join("\n"),
            "line 5: e_y has 2 values, but the subtask star-3d has 3 outputs",
        ),
        (
            format!(
                "{}\n{{\"id\": 9999, \"flags\": 1, \"e_y\": [0, 0, 0]}}",
                lines.join("\n")
            ),
            "line 842: sample id 9999 is not in the plan",
        ),
        (
            format!(
                "{{\"id\": 0, \"flags\": 1, \"e_y\": [NaN, 0, 0]}}\n{}",
                lines[1..].join("\n")
            ),
            "line 1:",
        ),
        (
            format!(
                "{{\"id\": 0, \"e_y\": [0, 0, 0]}}\n{}",
                lines[1..].join("\n")
            ),
            "line 1: missing flags",
        ),
    ];
    for (i, (text, expected)) in cases.iter().enumerate() {
        let outcomes = dir.path().join(format!("bad{i}.jsonl"));
        std::fs::write(&outcomes, text).unwrap();
        let out_db = dir.path().join(format!("bad{i}.ldb"));
        let out = latticedb(&[
            "import",
            "--plan",
            p(&plan),
            "--outcomes",
            p(&outcomes),
            "--out",
            p(&out_db),
        ]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "case {i} accepted");
        assert!(stderr.contains(expected), "case {i}: {stderr}");
        assert!(!out_db.exists(), "case {i} wrote a file");
    }
    // A plan that is not a plan.
    let fake = dir.path().join("fake.jsonl");
    std::fs::write(&fake, "{\"id\": 0}\n").unwrap();
    let out = latticedb(&[
        "import",
        "--plan",
        p(&fake),
        "--outcomes",
        p(&fake),
        "--out",
        "x.ldb",
    ]);
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 1: not a plan header"));
}

#[test]
fn probability_and_criterion_queries_from_the_command_line() {
    let dir = tempfile::tempdir().unwrap();
    let db = dir.path().join("star3.ldb");
    let mut args = vec!["build", "--subtask", "star", "--quiet", "--out", p(&db)];
    args.extend(["--dims", "3", "--family", "geodesic", "--count", "42"]);
    args.extend(["--epsilon", "0.05", "--max-radius", "2"]);
    ok(latticedb(&args));
    let run = |extra: &[&str]| -> serde_json::Value {
        let mut a = vec!["probability", p(&db), "--json"];
        a.extend(extra);
        serde_json::from_slice(&ok(latticedb(&a)).stdout).unwrap()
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
    let bad = latticedb(&["probability", p(&db), "--cov", "1,2,0,2,1,0,0,0,1"]);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("not positive definite"));
    // A criterion on a query.
    let q = ok(latticedb(&[
        "query",
        p(&db),
        "--error",
        "0.5,0,0",
        "--json",
        "--criterion",
        r#"{"bounds": {"box": {"lower": [-0.3, -1e9, -1e9], "upper": [0.3, 1e9, 1e9]}}}"#,
    ]));
    let v: serde_json::Value = serde_json::from_slice(&q.stdout).unwrap();
    // e_y,0 = sin(0.5) ~ 0.48 is beyond the 0.3 bound: no longer a success.
    assert_eq!(v["success"], false);
    let q = ok(latticedb(&[
        "query",
        p(&db),
        "--error",
        "0.5,0,0",
        "--json",
    ]));
    let v: serde_json::Value = serde_json::from_slice(&q.stdout).unwrap();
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
