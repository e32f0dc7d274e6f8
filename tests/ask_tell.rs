//! Refinement for any simulator: ask/tell steps and a persistent external simulator give the
//! generations `refine` writes, byte for byte; a partial tell lands and the rest is asked again;
//! stale, foreign and malformed outcomes are refused; and refinement for a density through a
//! simulator written in Python (a region outside the built-in subtasks) cuts the false
//! negatives.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::{args, ask, failed, json, ok, run, s, simulate_ask, star_3d_built, tell};
use serde_json::Value;

/// The example simulator users start from (`scripts/simulator.py`), run with `args`.
fn python_simulator(args: &[&str]) {
    let script = common::repo("scripts/simulator.py");
    ok(Command::new("python3")
        .arg(&script)
        .args(args)
        .output()
        .expect("python3 runs (installed by .ci/run)"));
}

/// The example simulator as `refine` and `validate` start it.
fn python_simulator_command() -> String {
    format!("python3 {}", s(&common::repo("scripts/simulator.py")))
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

#[test]
fn ask_tell_and_an_external_simulator_give_the_generations_refine_writes() {
    let dir = tempfile::tempdir().unwrap();
    let options = ["--max-simulations", "250", "--sigma", "0.5"];
    let base = star_3d_built(dir.path(), "base.ldb");
    let copy = |name: &str| {
        let p = dir.path().join(name);
        std::fs::copy(&base, &p).unwrap();
        p
    };
    let (refined, asked, simulated) = (copy("refine.ldb"), copy("ask.ldb"), copy("sim.ldb"));
    let mut args = vec!["refine", s(&refined), "--quiet"];
    args.extend_from_slice(&options);
    ok(run(&args));
    let steps = ask_tell_loop(&asked, dir.path(), &options, &simulate_ask);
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
    let db = star_3d_built(dir.path(), "star.ldb");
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

/// The 3D star in `dir` with its first step (for `options`) asked into `dir/ask.jsonl` and
/// simulated into `dir/first.jsonl`, not told yet.
fn asked_and_simulated(dir: &Path, options: &[&str]) -> (PathBuf, PathBuf, PathBuf) {
    let db = star_3d_built(dir, "star.ldb");
    let asked = dir.join("ask.jsonl");
    let first = dir.join("first.jsonl");
    assert_eq!(ask(&db, &asked, options), "asked");
    simulate_ask(&asked, &first);
    (db, asked, first)
}

const OPTIONS: [&str; 4] = ["--max-simulations", "250", "--sigma", "0.5"];

#[test]
fn outcomes_told_with_other_options_than_the_ask_s_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (db, _, first) = asked_and_simulated(dir.path(), &OPTIONS);
    // A smaller budget cuts the step.
    let err = failed(run(&args(
        "refine --max-simulations 5",
        &[s(&db), "--tell", s(&first)],
    )));
    assert!(err.contains("other refinement options"), "{err}");
}

/// Outcome lines of the step whose outcomes are `first`, each malformed, and what its refusal
/// names.
fn malformed_lines(first: &Path) -> Vec<(String, &'static str)> {
    let text = std::fs::read_to_string(first).unwrap();
    let line: Value = serde_json::from_str(text.lines().next().unwrap()).unwrap();
    let step = line["step"].as_str().unwrap().to_string();
    let outcome = |rest: &str| format!(r#"{{"id": 0, "step": "{step}", {rest}}}"#);
    vec![
        (outcome(r#""flags": 1, "e_y": [NaN, 0, 0]"#), "NaN"),
        (outcome(r#""success": 1, "e_y": [0, 0, 0]"#), "line 1"),
        (
            outcome(r#""flags": 1, "e_x": [0, 0, 0], "e_y": [0, 0, 0]"#),
            "unknown field `e_x`",
        ),
        (outcome(r#""flags": 1, "e_y": [0, 0]"#), "3 outputs"),
        (
            outcome(r#""flags": 1, "e_y": [0, 1e39, 0]"#),
            "e_y[1] is 1e39, beyond the f32 range",
        ),
        (
            format!(
                "{}\n{}",
                outcome(r#""flags": 1, "e_y": [0, 0, 0]"#),
                outcome(r#""flags": 1, "e_y": [0, 0, 0]"#)
            ),
            "a second outcome for id 0",
        ),
        (
            format!(r#"{{"id": 99999, "step": "{step}", "flags": 1, "e_y": [0, 0, 0]}}"#),
            "not a point of the step",
        ),
    ]
}

#[test]
fn malformed_outcome_lines_are_refused_with_their_line_and_nothing_applied() {
    let dir = tempfile::tempdir().unwrap();
    let (db, _, first) = asked_and_simulated(dir.path(), &OPTIONS);
    let before = std::fs::read(&db).unwrap();
    let bad = dir.path().join("bad.jsonl");
    for (text, expected) in &malformed_lines(&first) {
        std::fs::write(&bad, text).unwrap();
        let mut a = vec!["refine", s(&db), "--tell", s(&bad)];
        a.extend_from_slice(&OPTIONS);
        let err = failed(run(&a));
        assert!(err.contains(expected), "{text}: {err}");
        assert_eq!(
            before,
            std::fs::read(&db).unwrap(),
            "{text} changed the file"
        );
    }
}

#[test]
fn the_outcomes_of_an_earlier_step_are_refused_as_stale() {
    // The first step told, a second asked and told: the first outcomes are now stale.
    let dir = tempfile::tempdir().unwrap();
    let (db, asked, first) = asked_and_simulated(dir.path(), &OPTIONS);
    assert_eq!(tell(&db, &first, &OPTIONS)["status"], "applied");
    let second = dir.path().join("second.jsonl");
    assert_eq!(ask(&db, &asked, &OPTIONS), "asked");
    simulate_ask(&asked, &second);
    assert_eq!(tell(&db, &second, &OPTIONS)["status"], "applied");
    let mut a = vec!["refine", s(&db), "--tell", s(&first)];
    a.extend_from_slice(&OPTIONS);
    let err = failed(run(&a));
    assert!(err.contains("stale ask"), "{err}");
}

#[test]
fn a_database_without_a_built_in_subtask_says_how_to_refine_it() {
    let dir = tempfile::tempdir().unwrap();
    let external = python_database(
        dir.path(),
        "rig",
        &args(
            "--dims 2 --family circle --count 6 --epsilon 0.5 --max-radius 2 \
             --axes x:m:0.01,y:m:0.01 --name my-rig",
            &[],
        ),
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
    python_simulator(&["--plan", s(&plan), "--out", s(&outcomes)]);
    ok(run(&args(
        "import --plan",
        &[s(&plan), "--outcomes", s(&outcomes), "--out", s(&db)],
    )));
    db
}

/// Conservative verdict's false negatives among true successes and false positives among true
/// failures of `db` on 4000 held-out perturbations simulated by `simulator`.
fn rates(db: &Path, simulator: &str, truth: &Path) -> (f64, f64) {
    let v = json(run(&args(
        "validate --quiet --json --no-report --perturbations 4000 --seed 1 --sigma 0.01",
        &[s(db), "--simulator", simulator, "--truth", s(truth)],
    )));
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
    let sim = python_simulator_command();
    let import = |count: &str, name: &str| {
        let lattice = args(
            "--dims 3 --family geodesic --epsilon 0.1 --max-radius 4 \
             --axes a1:cm:1,a2:mm:10,a3:m:0.01 --name rounded-box --count",
            &[count],
        );
        python_database(dir.path(), name, &lattice)
    };
    let uniform = import("42", "uniform");
    let refined = import("12", "refined");
    let budget = 42 * 40 + 1 - (12 * 40 + 1);
    let options = ["--max-simulations", &budget.to_string(), "--sigma", "0.01"].map(String::from);
    let options: Vec<&str> = options.iter().map(String::as_str).collect();
    let python_simulate = |asked: &Path, told: &Path| {
        python_simulator(&["--ask", s(asked), "--out", s(told)]);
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
