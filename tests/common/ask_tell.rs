//! Refinement steps handed out and landed through the command line: `refine --ask`, a
//! simulation of the ask, `refine --tell`.

use std::path::Path;

use serde_json::Value;

use super::{json, ok, run, s};

/// One ask of a step of `db`'s refinement with `options` into `out`: the status (`asked` when
/// there is a step to simulate).
pub fn ask(db: &Path, out: &Path, options: &[&str]) -> String {
    let mut args = vec!["refine", s(db), "--ask", "--out", s(out), "--json"];
    args.extend_from_slice(options);
    json(run(&args))["status"].as_str().unwrap().to_string()
}

/// Tells `db` the `outcomes` of its asked step (with the ask's `options`): the report.
pub fn tell(db: &Path, outcomes: &Path, options: &[&str]) -> Value {
    let mut args = vec!["refine", s(db), "--tell", s(outcomes), "--json"];
    args.extend_from_slice(options);
    json(run(&args))
}

/// The outcomes of the `asked` points (of a built-in subtask) by `latticedb simulate`, into
/// `told`.
pub fn simulate_ask(asked: &Path, told: &Path) {
    ok(run(&["simulate", "--plan", s(asked), "--out", s(told)]));
}
