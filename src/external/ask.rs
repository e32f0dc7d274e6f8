//! The ask file: a step's points in physical units, for whoever computes them.

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::ExternalError;
use crate::db::{self, Contents, Database};
use crate::refine::{budget_left, plan_step, Planned, RefineParams, Step};
use crate::subtask::{ErrorAxis, OutputAxis};

/// The format tag of an ask file's first line.
pub const ASK_FORMAT: &str = "latticedb-ask";

/// The version of the ask/tell formats.
pub const ASK_VERSION: u32 = 1;

/// What an ask file is for: the first line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AskHeader {
    /// Always [`ASK_FORMAT`].
    pub format: String,
    /// Always [`ASK_VERSION`].
    pub version: u32,
    /// The step id every outcome line must carry.
    pub step: String,
    /// The generation of the database the step was planned from.
    pub generation: u64,
    /// The refinement round and its phase (`bisect`, `search`, `fill`).
    pub round: u64,
    /// The phase.
    pub phase: String,
    /// Number of points (lines after the header); ids are `0..points`.
    pub points: usize,
    /// The database's subtask name (`latticedb simulate` runs a built-in one).
    pub subtask: String,
    /// The subtask's parameters as recorded in the database.
    pub subtask_parameters: serde_json::Value,
    /// Error axes: names, units and scales of `e_x`.
    pub error_axes: Vec<ErrorAxis>,
    /// Output axes: what `e_y` must hold.
    pub output_axes: Vec<OutputAxis>,
}

/// One point of an ask file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AskLine {
    /// The point's id within the step.
    pub id: u64,
    /// The input error to simulate, physical units.
    pub e_x: Vec<f64>,
    /// The step id (copy it into the outcome line).
    pub step: String,
}

/// The id of a step: `GENERATION-DIGEST` (digest in hex).
pub fn step_id(step: &Step) -> String {
    format!("{}-{:08x}", step.generation, step.digest())
}

fn phase_name(step: &Step) -> String {
    serde_json::to_value(step.round.phase)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// The physical input error of a probe's scaled point.
fn physical(axes: &[ErrorAxis], point: &[f64]) -> Vec<f64> {
    axes.iter()
        .zip(point)
        .map(|(a, x)| a.to_physical(*x))
        .collect()
}

/// What [`ask`] found.
#[derive(Debug, Clone, PartialEq)]
pub enum Asked {
    /// The step's points were written; its id and point count.
    Step {
        /// The step id.
        id: String,
        /// Points written.
        points: usize,
    },
    /// Nothing left worth simulating at this tolerance.
    Converged,
    /// The budget is spent.
    BudgetSpent,
}

/// Plans the next step of refining `database` and writes its points to `out` (atomically).
/// Nothing is written when there is nothing to ask.
pub fn ask(database: &Database, params: &RefineParams, out: &Path) -> Result<Asked, ExternalError> {
    let contents = Contents::from_database(database);
    let step = match plan_step(&contents, params, budget_left(&contents, params))? {
        Planned::Step(step) => step,
        Planned::Converged => return Ok(Asked::Converged),
        Planned::BudgetSpent => return Ok(Asked::BudgetSpent),
    };
    let meta = &contents.metadata;
    let id = step_id(&step);
    let header = AskHeader {
        format: ASK_FORMAT.into(),
        version: ASK_VERSION,
        step: id.clone(),
        generation: step.generation,
        round: step.round.number,
        phase: phase_name(&step),
        points: step.probes.len(),
        subtask: meta.subtask.clone(),
        subtask_parameters: meta.subtask_parameters.clone(),
        error_axes: meta.error_axes.clone(),
        output_axes: meta.output_axes.clone(),
    };
    let mut text = serde_json::to_string(&serde_json::json!({ "ask": header }))
        .expect("an ask header serialises");
    text.push('\n');
    for (i, probe) in step.probes.iter().enumerate() {
        let line = AskLine {
            id: i as u64,
            e_x: physical(&meta.error_axes, &probe.point),
            step: id.clone(),
        };
        text.push_str(&serde_json::to_string(&line).expect("an ask line serialises"));
        text.push('\n');
    }
    db::write_bytes_atomic(out, text.as_bytes())?;
    Ok(Asked::Step {
        id,
        points: step.probes.len(),
    })
}

/// Reads the header of an ask file (for `latticedb simulate`) and its points.
pub fn read_ask(path: &Path) -> Result<(AskHeader, Vec<AskLine>), ExternalError> {
    let bad = |line: usize, detail: String| ExternalError::BadLine {
        path: path.to_path_buf(),
        line,
        detail,
    };
    let mut lines = crate::input::lines(path)?;
    let (_, first) = lines.next().ok_or_else(|| bad(1, "empty file".into()))??;
    #[derive(Deserialize)]
    struct First {
        ask: AskHeader,
    }
    let header = serde_json::from_str::<First>(&first)
        .map_err(|e| bad(1, format!("not an ask header ({e})")))?
        .ask;
    if header.format != ASK_FORMAT || header.version != ASK_VERSION {
        return Err(bad(
            1,
            format!(
                "an ask file of format {:?} version {}; this build reads {ASK_FORMAT:?} version {ASK_VERSION}",
                header.format, header.version
            ),
        ));
    }
    let mut points = Vec::with_capacity(header.points.min(1 << 20));
    for line in lines {
        let (number, line) = line?;
        if line.trim().is_empty() {
            continue;
        }
        let point: AskLine = serde_json::from_str(&line).map_err(|e| bad(number, e.to_string()))?;
        if point.step != header.step || point.id != points.len() as u64 {
            return Err(bad(
                number,
                "a point of another step, or out of order".into(),
            ));
        }
        if points.len() >= header.points {
            return Err(bad(
                number,
                format!("more points than the {} the header says", header.points),
            ));
        }
        points.push(point);
    }
    if points.len() != header.points {
        return Err(bad(
            points.len() + 1,
            format!("{} points of {} (a cut file?)", points.len(), header.points),
        ));
    }
    Ok((header, points))
}
