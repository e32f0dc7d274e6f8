//! Telling outcomes: every line checked against the database's next step, then the next
//! generation written atomically.

use std::collections::HashSet;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::{outcome_of, step_id, ExternalError};
use crate::db::{self, Contents, Database};
use crate::refine::{apply_step, budget_left, plan_step, Planned, RefineParams};
use crate::subtask::Outcome;

/// One outcome told back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TellLine {
    /// The point's id from the ask file.
    pub id: u64,
    /// The step id from the ask file.
    pub step: String,
    /// Status flags (bit 0 = success).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flags: Option<u32>,
    /// Success, for simulators without flags (give `flags` or `success`, not both).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success: Option<bool>,
    /// Output error, in the units of the database's output axes.
    pub e_y: Vec<f64>,
}

/// What an outcome line must look like, for error messages.
const TELL_LINE_HINT: &str = "(an outcome line is {\"id\": .., \"step\": .., \"flags\": .. or \"success\": true|false, \"e_y\": [..]}; NaN and infinity are not JSON: report a failed execution with its flags)";

/// What [`tell`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Told {
    /// A new generation landed.
    Applied {
        /// Its generation.
        generation: u64,
        /// Outcomes applied.
        outcomes: usize,
        /// Points of the step without an outcome (asked again next time).
        missing: usize,
        /// Whether the step ended a refinement round.
        round_finished: bool,
    },
    /// These outcomes were applied before: nothing changed.
    AlreadyApplied {
        /// The database's generation.
        generation: u64,
    },
}

/// The non-blank lines of an outcome file, with their 1-based numbers.
fn outcome_lines(outcomes: &Path) -> Result<Vec<(usize, String)>, ExternalError> {
    let mut lines = Vec::new();
    for line in crate::input::lines(outcomes)? {
        let (number, line) = line?;
        if !line.trim().is_empty() {
            lines.push((number, line));
        }
    }
    Ok(lines)
}

/// The step id the first outcome line names.
fn first_step_id(outcomes: &Path, lines: &[(usize, String)]) -> Result<String, ExternalError> {
    let Some((n, line)) = lines.first() else {
        return Err(ExternalError::BadLine {
            path: outcomes.to_path_buf(),
            line: 1,
            detail: "no outcome lines".into(),
        });
    };
    #[derive(Deserialize)]
    struct Id {
        step: String,
    }
    serde_json::from_str::<Id>(line)
        .map(|i| i.step)
        .map_err(|e| ExternalError::BadLine {
            path: outcomes.to_path_buf(),
            line: *n,
            detail: format!("{e} {TELL_LINE_HINT}"),
        })
}

/// The outcomes of `lines` for the step `step` of `points` points with `m` outputs, by point.
fn read_tell(
    outcomes: &Path,
    lines: &[(usize, String)],
    step: &str,
    points: usize,
    m: usize,
) -> Result<Vec<Option<Outcome>>, ExternalError> {
    let bad = |line: usize, detail: String| ExternalError::BadLine {
        path: outcomes.to_path_buf(),
        line,
        detail,
    };
    let mut out: Vec<Option<Outcome>> = vec![None; points];
    let mut seen = HashSet::new();
    for (n, line) in lines {
        let n = *n;
        let t: TellLine =
            serde_json::from_str(line).map_err(|e| bad(n, format!("{e} {TELL_LINE_HINT}")))?;
        if t.step != step {
            return Err(bad(
                n,
                format!("step {} among outcomes of step {step}", t.step),
            ));
        }
        if t.id as usize >= points {
            return Err(bad(
                n,
                format!("id {} is not a point of the step (0..{points})", t.id),
            ));
        }
        if !seen.insert(t.id) {
            return Err(bad(n, format!("a second outcome for id {}", t.id)));
        }
        out[t.id as usize] = Some(outcome_of(t.flags, t.success, t.e_y, m).map_err(|d| bad(n, d))?);
    }
    Ok(out)
}

/// Applies the outcomes in `outcomes` to `database` (refined with `params`, the options of the
/// ask) and replaces its file atomically with the next generation.
pub fn tell(
    database: &Database,
    params: &RefineParams,
    outcomes: &Path,
) -> Result<Told, ExternalError> {
    let contents = Contents::from_database(database);
    let meta = &contents.metadata;
    let lines = outcome_lines(outcomes)?;
    let told = first_step_id(outcomes, &lines)?;
    if let Some(last) = meta.refinement.as_ref().and_then(|r| r.last_step) {
        if format!("{}-{:08x}", last.generation, last.digest) == told {
            return Ok(Told::AlreadyApplied {
                generation: meta.generation,
            });
        }
    }
    let step = match plan_step(&contents, params, budget_left(&contents, params))? {
        Planned::Step(step) => step,
        other => {
            return Err(ExternalError::Stale {
                path: outcomes.to_path_buf(),
                told,
                generation: meta.generation,
                next: match other {
                    Planned::Converged => "none (converged)".into(),
                    _ => "none (budget spent)".into(),
                },
                why: "nothing is asked at this generation with these options".into(),
            })
        }
    };
    let next = step_id(&step);
    if next != told {
        let told_generation = told.split('-').next().and_then(|g| g.parse::<u64>().ok());
        let why = match told_generation {
            Some(g) if g < meta.generation => format!(
                "they were asked at generation {g}, and the file has moved on (a stale ask)"
            ),
            Some(g) if g == meta.generation => "the ask was made with other refinement options (--max-simulations, --sigma, --tolerance, --growth must be the ask's)".into(),
            _ => "they were not asked of this database".into(),
        };
        return Err(ExternalError::Stale {
            path: outcomes.to_path_buf(),
            told,
            generation: meta.generation,
            next,
            why,
        });
    }
    let outcomes_read = read_tell(
        outcomes,
        &lines,
        &next,
        step.probes.len(),
        meta.output_axes.len(),
    )?;
    let applied = outcomes_read.iter().filter(|o| o.is_some()).count();
    if applied == 0 {
        return Err(ExternalError::BadLine {
            path: outcomes.to_path_buf(),
            line: 1,
            detail: "no outcomes".into(),
        });
    }
    let (next_contents, record) = apply_step(&contents, &step, &outcomes_read)?;
    db::write_atomic(database.path(), &next_contents)?;
    Ok(Told::Applied {
        generation: next_contents.metadata.generation,
        outcomes: applied,
        missing: step.probes.len() - applied,
        round_finished: record.is_some(),
    })
}
