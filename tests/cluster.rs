//! Refinement for any simulator and on a cluster: ask/tell steps and a persistent external
//! simulator give the generations `refine` writes, byte for byte; stale, foreign and malformed
//! outcomes are refused; refinement for a density through a simulator written in Python (a
//! region outside the built-in subtasks) cuts the false negatives; plan and import as a user of
//! another simulator meets them; and the Slurm scripts on a real single-node Slurm.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use common::{failed, ok, run, s};
use serde_json::Value;

fn python() -> &'static str {
    "python3"
}

/// The example simulator users start from (`scripts/simulator.py`).
fn example_simulator() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/simulator.py")
}

fn json(output: std::process::Output) -> Value {
    serde_json::from_slice(&ok(output).stdout).unwrap()
}

/// The creation time every database these tests compare byte for byte records.
const PINNED_TIME: &str = "1765670400";

/// Runs `latticedb` with `args` and the creation time pinned to [`PINNED_TIME`].
fn run_pinned(args: &[&str]) -> std::process::Output {
    common::command(args)
        .env("SOURCE_DATE_EPOCH", PINNED_TIME)
        .output()
        .unwrap()
}

fn star_3d(dir: &Path, name: &str) -> PathBuf {
    let path = dir.join(name);
    ok(run_pinned(&[
        "build",
        "--quiet",
        "--subtask",
        "star",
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
        "--out",
        s(&path),
    ]));
    path
}

/// One ask: the status, and the ask file when something was asked.
fn ask(db: &Path, out: &Path, options: &[&str]) -> String {
    let mut args = vec!["refine", s(db), "--ask", "--out", s(out), "--json"];
    args.extend_from_slice(options);
    json(run(&args))["status"].as_str().unwrap().to_string()
}

fn tell(db: &Path, outcomes: &Path, options: &[&str]) -> Value {
    let mut args = vec!["refine", s(db), "--tell", s(outcomes), "--json"];
    args.extend_from_slice(options);
    json(run(&args))
}

/// Ask/tell steps until nothing is asked, each ask simulated by `simulate` (ask file, outcome
/// file); returns the number of steps.
fn ask_tell_loop(
    db: &Path,
    work: &Path,
    options: &[&str],
    simulate: &dyn Fn(&Path, &Path),
) -> usize {
    let (asked, told) = (work.join("ask.jsonl"), work.join("outcomes.jsonl"));
    let mut steps = 0;
    while ask(db, &asked, options) == "asked" {
        simulate(&asked, &told);
        let t = tell(db, &told, options);
        assert_eq!(t["status"], "applied", "{t}");
        assert_eq!(t["missing"], 0, "{t}");
        steps += 1;
        assert!(steps < 1000, "the refinement does not end");
    }
    steps
}

fn latticedb_simulate(asked: &Path, told: &Path) {
    ok(run(&["simulate", "--plan", s(asked), "--out", s(told)]));
}

#[test]
fn ask_tell_and_an_external_simulator_give_the_generations_refine_writes() {
    let dir = tempfile::tempdir().unwrap();
    let options = ["--max-simulations", "250", "--sigma", "0.5"];
    let base = star_3d(dir.path(), "base.ldb");
    let copy = |name: &str| {
        let p = dir.path().join(name);
        std::fs::copy(&base, &p).unwrap();
        p
    };
    let (refined, asked, simulated) = (copy("refine.ldb"), copy("ask.ldb"), copy("sim.ldb"));
    let mut args = vec!["refine", s(&refined), "--quiet"];
    args.extend_from_slice(&options);
    ok(run(&args));
    let steps = ask_tell_loop(&asked, dir.path(), &options, &latticedb_simulate);
    assert!(steps > 3, "only {steps} steps");
    assert_eq!(
        std::fs::read(&refined).unwrap(),
        std::fs::read(&asked).unwrap(),
        "ask/tell differs from refine"
    );
    // The built-in subtask behind the JSON-lines protocol, as any external simulator.
    let command = format!("{} simulate --stdio", common::bin());
    let mut args = vec!["refine", s(&simulated), "--quiet", "--simulator", &command];
    args.extend_from_slice(&options);
    ok(run(&args));
    assert_eq!(
        std::fs::read(&refined).unwrap(),
        std::fs::read(&simulated).unwrap(),
        "the external simulator differs from refine"
    );
    // Telling the last outcomes again changes nothing.
    let before = std::fs::read(&asked).unwrap();
    let t = tell(&asked, &dir.path().join("outcomes.jsonl"), &options);
    assert_eq!(t["status"], "already applied, nothing changed", "{t}");
    assert_eq!(before, std::fs::read(&asked).unwrap());
}

#[test]
fn a_partial_tell_lands_and_the_rest_is_asked_again() {
    let dir = tempfile::tempdir().unwrap();
    let db = star_3d(dir.path(), "star.ldb");
    let options = ["--max-simulations", "250"];
    let (asked, told) = (dir.path().join("ask.jsonl"), dir.path().join("out.jsonl"));
    assert_eq!(ask(&db, &asked, &options), "asked");
    let points = std::fs::read_to_string(&asked).unwrap().lines().count() - 1;
    assert!(points > 2);
    // Shard 0 of 2 has finished, shard 1 is still running.
    ok(run(&[
        "simulate",
        "--plan",
        s(&asked),
        "--shard",
        "0/2",
        "--out",
        s(&told),
    ]));
    let t = tell(&db, &told, &options);
    assert_eq!(t["status"], "applied", "{t}");
    assert_eq!(
        t["missing"].as_u64().unwrap() as usize,
        points - points.div_ceil(2)
    );
    // The next ask holds again every point shard 1 did not deliver.
    let points_of = |text: &str| -> Vec<(u64, Vec<f64>)> {
        text.lines()
            .skip(1)
            .map(|l| {
                let v: Value = serde_json::from_str(l).unwrap();
                let e_x = v["e_x"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap());
                (v["id"].as_u64().unwrap(), e_x.collect())
            })
            .collect()
    };
    let first = points_of(&std::fs::read_to_string(&asked).unwrap());
    assert_eq!(ask(&db, &asked, &options), "asked");
    let again = points_of(&std::fs::read_to_string(&asked).unwrap());
    for (id, e_x) in first.iter().filter(|(id, _)| id % 2 == 1) {
        assert!(
            again.iter().any(|(_, x)| x == e_x),
            "point {id} of shard 1 is not asked again"
        );
    }
}

#[test]
fn stale_foreign_and_malformed_outcomes_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let db = star_3d(dir.path(), "star.ldb");
    let options = ["--max-simulations", "250", "--sigma", "0.5"];
    let asked = dir.path().join("ask.jsonl");
    let first = dir.path().join("first.jsonl");
    assert_eq!(ask(&db, &asked, &options), "asked");
    latticedb_simulate(&asked, &first);
    // Other options than the ask's (a smaller budget cuts the step).
    let mut args = vec![
        "refine",
        s(&db),
        "--tell",
        s(&first),
        "--max-simulations",
        "5",
    ];
    let err = failed(run(&args));
    assert!(err.contains("other refinement options"), "{err}");
    // Malformed lines, each refused with its line and nothing applied.
    let text = std::fs::read_to_string(&first).unwrap();
    let line: Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let step = line["step"].as_str().unwrap().to_string();
    let cases = [
        (
            format!(r#"{{"id": 0, "step": "{step}", "flags": 1, "e_y": [NaN, 0, 0]}}"#),
            "NaN",
        ),
        (
            format!(r#"{{"id": 0, "step": "{step}", "success": 1, "e_y": [0, 0, 0]}}"#),
            "line 1",
        ),
        (
            format!(r#"{{"id": 0, "step": "{step}", "flags": 1, "e_x": [0, 0, 0], "e_y": [0, 0, 0]}}"#),
            "unknown field `e_x`",
        ),
        (
            format!(r#"{{"id": 0, "step": "{step}", "flags": 1, "e_y": [0, 0]}}"#),
            "3 outputs",
        ),
        (
            format!(r#"{{"id": 0, "step": "{step}", "flags": 1, "e_y": [0, 1e39, 0]}}"#),
            "e_y[1] is 1e39, beyond the f32 range",
        ),
        (
            format!(
                "{{\"id\": 0, \"step\": \"{step}\", \"flags\": 1, \"e_y\": [0, 0, 0]}}\n{{\"id\": 0, \"step\": \"{step}\", \"flags\": 1, \"e_y\": [0, 0, 0]}}"
            ),
            "a second outcome for id 0",
        ),
        (
            format!(r#"{{"id": 99999, "step": "{step}", "flags": 1, "e_y": [0, 0, 0]}}"#),
            "not a point of the step",
        ),
    ];
    let before = std::fs::read(&db).unwrap();
    let bad = dir.path().join("bad.jsonl");
    for (text, expected) in &cases {
        std::fs::write(&bad, text).unwrap();
        args = vec!["refine", s(&db), "--tell", s(&bad)];
        args.extend_from_slice(&options);
        let err = failed(run(&args));
        assert!(err.contains(expected), "{text}: {err}");
        assert_eq!(
            before,
            std::fs::read(&db).unwrap(),
            "{text} changed the file"
        );
    }
    // The first step told, a second asked and told: the first outcomes are now stale.
    assert_eq!(tell(&db, &first, &options)["status"], "applied");
    let second = dir.path().join("second.jsonl");
    assert_eq!(ask(&db, &asked, &options), "asked");
    latticedb_simulate(&asked, &second);
    assert_eq!(tell(&db, &second, &options)["status"], "applied");
    args = vec!["refine", s(&db), "--tell", s(&first)];
    args.extend_from_slice(&options);
    let err = failed(run(&args));
    assert!(err.contains("stale ask"), "{err}");
    // A database with no built-in subtask says how to refine it.
    let external = python_database(
        dir.path(),
        "rig",
        &[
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
            "--axes",
            "x:m:0.01,y:m:0.01",
            "--name",
            "my-rig",
        ],
    );
    let err = failed(run(&["refine", s(&external), "--quiet"]));
    assert!(
        err.contains("--simulator") && err.contains("--ask"),
        "{err}"
    );
}

/// A database as a user of another simulator makes one: `plan` with `plan_args`, the plan's
/// points simulated by the example simulator in Python, `import` into `dir/NAME.ldb`.
fn python_database(dir: &Path, name: &str, plan_args: &[&str]) -> PathBuf {
    let plan = dir.join(format!("{name}.plan.jsonl"));
    let outcomes = dir.join(format!("{name}.outcomes.jsonl"));
    let db = dir.join(format!("{name}.ldb"));
    ok(run(
        &[&["plan"][..], plan_args, &["--out", s(&plan)]].concat()
    ));
    ok(Command::new(python())
        .args([
            s(&example_simulator()),
            "--plan",
            s(&plan),
            "--out",
            s(&outcomes),
        ])
        .output()
        .unwrap());
    ok(run(&[
        "import",
        "--plan",
        s(&plan),
        "--outcomes",
        s(&outcomes),
        "--out",
        s(&db),
    ]));
    db
}

/// Conservative verdict's false negatives among true successes and false positives among true
/// failures of `db` on 4000 held-out perturbations simulated by `simulator`.
fn rates(db: &Path, simulator: &str, truth: &Path) -> (f64, f64) {
    let v = json(run(&[
        "validate",
        s(db),
        "--quiet",
        "--json",
        "--no-report",
        "--perturbations",
        "4000",
        "--seed",
        "1",
        "--sigma",
        "0.01",
        "--simulator",
        simulator,
        "--truth",
        s(truth),
    ]));
    let c = &v["conservative"];
    (
        c["false_negative_rate_among_successes"].as_f64().unwrap(),
        c["false_positive_rate_among_failures"].as_f64().unwrap(),
    )
}

#[test]
fn ask_tell_refinement_for_a_density_halves_the_false_negatives_of_another_simulator() {
    // A region outside the built-in subtasks (scripts/simulator.py: a shifted rounded box in
    // metres, axes given in cm, mm and m), planned, simulated in Python, imported; then the
    // 12-direction database refined for the validation's density by ask/tell steps, each ask
    // simulated by the same Python program, to the simulations of the uniform 42-direction one.
    let dir = tempfile::tempdir().unwrap();
    let sim = format!("{} {}", python(), s(&example_simulator()));
    let import = |count: &str, name: &str| {
        python_database(
            dir.path(),
            name,
            &[
                "--dims",
                "3",
                "--family",
                "geodesic",
                "--count",
                count,
                "--epsilon",
                "0.1",
                "--max-radius",
                "4",
                "--axes",
                "a1:cm:1,a2:mm:10,a3:m:0.01",
                "--name",
                "rounded-box",
            ],
        )
    };
    let uniform = import("42", "uniform");
    let refined = import("12", "refined");
    let budget = 42 * 40 + 1 - (12 * 40 + 1);
    let options = ["--max-simulations", &budget.to_string(), "--sigma", "0.01"].map(String::from);
    let options: Vec<&str> = options.iter().map(String::as_str).collect();
    let python_simulate = |asked: &Path, told: &Path| {
        ok(Command::new(python())
            .args([s(&example_simulator()), "--ask", s(asked), "--out", s(told)])
            .output()
            .unwrap());
    };
    let steps = ask_tell_loop(&refined, dir.path(), &options, &python_simulate);
    let info = json(run(&["info", s(&refined), "--json"]));
    assert_eq!(
        info["simulations"].as_u64(),
        json(run(&["info", s(&uniform), "--json"]))["simulations"].as_u64(),
        "equal simulations"
    );
    let truth = dir.path().join("truth.json");
    let (fn_uniform, fp_uniform) = rates(&uniform, &sim, &truth);
    let (fn_refined, fp_refined) = rates(&refined, &sim, &truth);
    eprintln!(
        "{steps} steps; uniform 42: FN {fn_uniform:.4} FP {fp_uniform:.4}; refined from 12: FN {fn_refined:.4} FP {fp_refined:.4}"
    );
    assert!(
        fn_uniform > 0.005,
        "the uniform lattice misses too little to halve: {fn_uniform}"
    );
    assert!(
        fn_refined <= 0.5 * fn_uniform,
        "FN {fn_refined} against {fn_uniform}"
    );
    assert!(fp_refined <= 0.02, "FP {fp_refined}");
}

#[test]
fn plan_and_import_as_a_user_of_another_simulator_meets_them() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.jsonl");
    let plan_with = |axes: &str| {
        run(&[
            "plan",
            "--dims",
            "2",
            "--family",
            "circle",
            "--count",
            "6",
            "--epsilon",
            "0.5",
            "--max-radius",
            "1.9",
            "--axes",
            axes,
            "--out",
            s(&plan),
        ])
    };
    // Common units are accepted and converted to SI; unknown ones named.
    ok(plan_with("x:mm:10,yaw:deg:18"));
    let header: Value = serde_json::from_str(
        std::fs::read_to_string(&plan)
            .unwrap()
            .lines()
            .next()
            .unwrap(),
    )
    .unwrap();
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
    let err = failed(plan_with("x:furlong:1,y:m:1"));
    assert!(err.contains("unknown unit \"furlong\""), "{err}");
    // Outcomes as another simulator writes them: success as a bool, e_y in mm.
    let samples = header["plan"]["samples"].as_u64().unwrap();
    let identity = format!(
        "{:08x}-{samples}",
        header["plan"]["directions_crc"].as_u64().unwrap()
    );
    let line = |id: u64, extra: &str| {
        format!(
            r#"{{"id": {id}, "success": true, "e_y": [{}.0, 0.5]{extra}}}"#,
            id
        )
    };
    let good: String = (0..samples).map(|id| line(id, "") + "\n").collect();
    let outcomes = dir.path().join("outcomes.jsonl");
    let db = dir.path().join("db.ldb");
    let import = |text: &str, outputs: &str| {
        std::fs::write(&outcomes, text).unwrap();
        run(&[
            "import",
            "--plan",
            s(&plan),
            "--outcomes",
            s(&outcomes),
            "--outputs",
            outputs,
            "--out",
            s(&db),
        ])
    };
    ok(import(&good, "dx:mm,dyaw:deg"));
    let info = json(run(&["info", s(&db), "--json"]));
    assert_eq!(info["output_axes"][0]["unit"], "metre");
    let q = json(run(&["query", s(&db), "--error", "0.0,0.0", "--json"]));
    let e_y = q["e_y"].as_array().unwrap();
    // Sample 0: 0 mm, and 0.5 degrees in radians as stored (converted in f64, then rounded to
    // f32).
    assert!(e_y[0].as_f64().unwrap().abs() < 1e-15, "{q}");
    let stored = f64::from((0.5 * std::f64::consts::PI / 180.0) as f32);
    assert_eq!(e_y[1].as_f64().unwrap(), stored, "{q}");
    // Refused, each naming its line: an echo of the plan's fields, success as a number, a
    // wrong output count (blaming --outputs), NaN, an output beyond f32, outcomes of another
    // plan.
    let first_rest: String = (1..samples).map(|id| line(id, "") + "\n").collect();
    let cases = [
        (line(0, r#", "e_x": [0.0, 0.0]"#), "unknown field `e_x`"),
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
            line(0, r#", "plan": "0badf00d-121""#),
            &format!("this plan is {identity}"),
        ),
    ];
    for (first, expected) in &cases {
        let err = failed(import(&format!("{first}\n{first_rest}"), "dx:mm,dyaw:deg"));
        assert!(
            err.contains("line 1") && err.contains(expected),
            "{first}: {err}"
        );
    }
    // A plan made for a built-in subtask, simulated by `latticedb simulate` (which stamps every
    // line with the plan's identity), imports into the database `build` writes.
    let built = dir.path().join("built.ldb");
    let lattice = [
        "--subtask",
        "star",
        "--dims",
        "2",
        "--family",
        "circle",
        "--count",
        "6",
        "--epsilon",
        "0.1",
        "--max-radius",
        "2",
    ];
    // Both files record their creation time: pinned, or a second boundary between the two
    // commands would make them differ.
    ok(run_pinned(
        &[&["build", "--quiet", "--out", s(&built)][..], &lattice].concat(),
    ));
    ok(run(&[&["plan", "--out", s(&plan)][..], &lattice].concat()));
    ok(run(&[
        "simulate",
        "--plan",
        s(&plan),
        "--out",
        s(&outcomes),
    ]));
    assert!(std::fs::read_to_string(&outcomes)
        .unwrap()
        .contains("\"plan\":"));
    let imported = dir.path().join("imported.ldb");
    ok(run_pinned(&[
        "import",
        "--plan",
        s(&plan),
        "--outcomes",
        s(&outcomes),
        "--out",
        s(&imported),
    ]));
    assert_eq!(
        std::fs::read(&built).unwrap(),
        std::fs::read(&imported).unwrap()
    );
}

/// A running single-node Slurm cluster, stopped when dropped.
struct Slurm {
    dir: PathBuf,
    conf: String,
}

impl Slurm {
    fn script() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/scripts/slurm-cluster.sh")
    }

    fn start(dir: PathBuf) -> Slurm {
        let out = ok(Command::new("bash")
            .arg(Slurm::script())
            .args(["start", s(&dir)])
            .output()
            .unwrap());
        let text = String::from_utf8_lossy(&out.stdout);
        let conf = text
            .trim()
            .strip_prefix("export SLURM_CONF=")
            .expect("the script prints SLURM_CONF")
            .to_string();
        Slurm { dir, conf }
    }

    fn command(&self, program: impl AsRef<std::ffi::OsStr>) -> Command {
        let mut c = Command::new(program);
        c.env("SLURM_CONF", &self.conf)
            .env("LATTICEDB", common::bin())
            .env("SOURCE_DATE_EPOCH", PINNED_TIME);
        c
    }

    /// Waits until no job of ours is queued or running.
    fn wait_idle(&self, limit: Duration) {
        let started = Instant::now();
        loop {
            let out = ok(self
                .command("squeue")
                .args(["-h", "-o", "%i %j %T"])
                .output()
                .unwrap());
            if out.stdout.is_empty() {
                return;
            }
            assert!(
                started.elapsed() < limit,
                "jobs still queued: {}",
                String::from_utf8_lossy(&out.stdout)
            );
            std::thread::sleep(Duration::from_millis(250));
        }
    }
}

impl Drop for Slurm {
    fn drop(&mut self) {
        let _ = Command::new("bash")
            .arg(Slurm::script())
            .args(["stop", s(&self.dir)])
            .output();
    }
}

#[test]
fn slurm_job_arrays_build_and_refine_as_a_local_run_does() {
    // Needs slurm-wlm and munge (installed by .ci/run, which sets LATTICEDB_REQUIRE_SLURM so that
    // the test cannot pass there without running).
    let have = Command::new("sh")
        .args([
            "-c",
            "command -v sbatch && command -v slurmctld && command -v munged",
        ])
        .output()
        .is_ok_and(|o| o.status.success());
    if !have {
        assert!(
            std::env::var_os("LATTICEDB_REQUIRE_SLURM").is_none(),
            "slurm is required here but not installed"
        );
        eprintln!("SKIPPED: no slurm-wlm and munge on this machine (.ci/run installs them)");
        return;
    }
    let started = Instant::now();
    let dir = tempfile::tempdir().unwrap();
    let slurm = Slurm::start(dir.path().join("slurm"));
    let scripts = Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm");
    // A build sharded over a job array of 3, imported by a dependent job: equal to a local build.
    let local = star_3d(dir.path(), "local.ldb");
    let cluster = dir.path().join("cluster.ldb");
    ok(slurm
        .command("bash")
        .arg(scripts.join("build.sh"))
        .args([
            s(&cluster),
            "3",
            "--subtask",
            "star",
            "--dims",
            "3",
            "--family",
            "geodesic",
        ])
        .args(["--count", "42", "--epsilon", "0.1", "--max-radius", "2"])
        .env("WAIT", "1")
        .output()
        .unwrap());
    assert_eq!(
        std::fs::read(&local).unwrap(),
        std::fs::read(&cluster).unwrap(),
        "the sharded build differs from the local one"
    );
    // Two ask/tell steps as dependent job arrays, against two local ask/tell steps.
    let options = ["--max-simulations", "250", "--sigma", "0.5"];
    ok(slurm
        .command("bash")
        .arg(scripts.join("refine.sh"))
        .args([s(&cluster), "2", "2"])
        .args(options)
        .output()
        .unwrap());
    let asked = dir.path().join("ask.jsonl");
    let told = dir.path().join("told.jsonl");
    for _ in 0..2 {
        assert_eq!(ask(&local, &asked, &options), "asked");
        latticedb_simulate(&asked, &told);
        assert_eq!(tell(&local, &told, &options)["status"], "applied");
    }
    slurm.wait_idle(Duration::from_secs(120));
    let generation = |p: &Path| json(run(&["info", s(p), "--json"]))["generation"].as_u64();
    assert_eq!(generation(&cluster), Some(3));
    assert_eq!(
        std::fs::read(&local).unwrap(),
        std::fs::read(&cluster).unwrap(),
        "the Slurm refinement differs from the local one"
    );
    eprintln!("slurm test: {:.1} s", started.elapsed().as_secs_f64());
}

#[test]
fn rays_may_stop_at_their_first_failure_and_query_reads_errors_from_a_file() {
    use latticedb::db::Database;
    use latticedb::predict::Predictor;
    use rand::{Rng, SeedableRng};
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("plan.jsonl");
    let outcomes = dir.path().join("outcomes.jsonl");
    ok(run(&[
        "plan",
        "--subtask",
        "star",
        "--dims",
        "2",
        "--family",
        "circle",
        "--count",
        "12",
        "--epsilon",
        "0.1",
        "--max-radius",
        "3",
        "--out",
        s(&plan),
    ]));
    ok(run(&[
        "simulate",
        "--plan",
        s(&plan),
        "--out",
        s(&outcomes),
    ]));
    let full = dir.path().join("full.ldb");
    ok(run(&[
        "import",
        "--plan",
        s(&plan),
        "--outcomes",
        s(&outcomes),
        "--out",
        s(&full),
    ]));
    // The experimenter stops each ray at its first failure.
    let plan_text = std::fs::read_to_string(&plan).unwrap();
    let ray_of: Vec<(u64, u64)> = plan_text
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
    let mut first_failure = std::collections::HashMap::new();
    let lines: Vec<String> = std::fs::read_to_string(&outcomes)
        .unwrap()
        .lines()
        .map(str::to_string)
        .collect();
    for l in &lines {
        let v: Value = serde_json::from_str(l).unwrap();
        let (ray, step) = ray_of[v["id"].as_u64().unwrap() as usize];
        if v["flags"].as_u64().unwrap() & 1 == 0 {
            let f = first_failure.entry(ray).or_insert(step);
            *f = (*f).min(step);
        }
    }
    let kept: Vec<&String> = lines
        .iter()
        .filter(|l| {
            let v: Value = serde_json::from_str(l).unwrap();
            let (ray, step) = ray_of[v["id"].as_u64().unwrap() as usize];
            first_failure.get(&ray).is_none_or(|&f| step <= f)
        })
        .collect();
    assert!(kept.len() * 10 < lines.len() * 9, "the rays hardly stopped");
    let stopped = dir.path().join("stopped.jsonl");
    std::fs::write(
        &stopped,
        kept.iter().map(|l| format!("{l}\n")).collect::<String>(),
    )
    .unwrap();
    let truncated = dir.path().join("truncated.ldb");
    let import = |extra: &[&str]| {
        run(&[
            &[
                "import",
                "--plan",
                s(&plan),
                "--outcomes",
                s(&stopped),
                "--out",
                s(&truncated),
            ][..],
            extra,
        ]
        .concat())
    };
    let err = failed(import(&[]));
    assert!(err.contains("no outcome for sample"), "{err}");
    ok(import(&["--rays-stop-at-first-failure"]));
    // Every verdict is the full import's: the rays' first boundaries are the same.
    let (a, b) = (
        Database::open(&full).unwrap(),
        Database::open(&truncated).unwrap(),
    );
    let (pa, pb) = (Predictor::new(&a), Predictor::new(&b));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
    let mut errors = String::new();
    for _ in 0..300 {
        let e = [rng.gen_range(-3.2..3.2), rng.gen_range(-3.2..3.2)];
        let (x, _) = pa.predict(&e).unwrap();
        let (y, _) = pb.predict(&e).unwrap();
        assert_eq!(
            (x.success, x.success_boundary, x.success_conservative),
            (y.success, y.success_boundary, y.success_conservative),
            "{e:?}"
        );
        errors.push_str(&format!("{},{}\n", e[0], e[1]));
    }
    // A batch from a file: JSON lines, and CSV, each in order and as `query --error` answers.
    let file = dir.path().join("errors.csv");
    std::fs::write(&file, format!("x,y\n{errors}")).unwrap();
    let jsonl =
        String::from_utf8(ok(run(&["query", s(&full), "--errors", s(&file)])).stdout).unwrap();
    let csv =
        String::from_utf8(ok(run(&["query", s(&full), "--errors", s(&file), "--csv"])).stdout)
            .unwrap();
    let answers: Vec<Value> = jsonl
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(answers.len(), 300);
    assert_eq!(csv.lines().count(), 301);
    for (i, line) in errors.lines().enumerate().step_by(37) {
        let single = json(run(&["query", s(&full), "--error", line, "--json"]));
        assert_eq!(answers[i], single, "line {i}");
        let row: Vec<&str> = csv.lines().nth(i + 1).unwrap().split(',').collect();
        assert_eq!(row[0], single["status"].as_str().unwrap());
    }
    let err = failed(run(&["query", s(&full), "--errors", s(&plan)]));
    assert!(err.contains("line 1"), "{err}");
    // Only the first line may be a header: a row of names further down (a missing value
    // written as NA) is refused, not skipped, so no answer lands on another error's row.
    std::fs::write(&file, "x,y\n0.1,0.2\n\nNA,NA\n0.3,0.1\n").unwrap();
    let err = failed(run(&["query", s(&full), "--errors", s(&file), "--csv"]));
    assert!(
        err.contains("line 4") && err.contains("not a number"),
        "{err}"
    );
}
