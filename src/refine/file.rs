//! Refining a file: each step simulated (in parallel) and written atomically as the next
//! generation, until the budget, convergence or the round limit.

use std::path::Path;

use rayon::prelude::*;

use super::{
    apply_step, budget_left, check_subtask, plan_step, Planned, RefineError, RefineParams, Step,
};
use crate::db::{Contents, Database, RefinementRound};
use crate::subtask::{Outcome, Subtask};

/// Simulates the scaled error `point` (converted to the subtask's physical units).
fn simulate_at(subtask: &dyn Subtask, point: &[f64]) -> Result<Outcome, RefineError> {
    let error: Vec<f64> = subtask
        .error_axes()
        .iter()
        .zip(point)
        .map(|(a, x)| a.to_physical(*x))
        .collect();
    subtask
        .simulate(&error)
        .map_err(|source| RefineError::Simulation {
            error,
            cause: source,
        })
}

/// Simulates every probe of `step` with `subtask`, in parallel; `on_simulation` is called
/// after each (progress bars).
pub fn simulate_step(
    subtask: &dyn Subtask,
    step: &Step,
    on_simulation: &(dyn Fn() + Sync),
) -> Result<Vec<Option<Outcome>>, RefineError> {
    step.probes
        .par_iter()
        .map(|p| {
            let o = simulate_at(subtask, &p.point)?;
            on_simulation();
            Ok(Some(o))
        })
        .collect()
}

/// What [`refine_file`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineSummary {
    /// The rounds completed by this call.
    pub rounds: Vec<RefinementRound>,
    /// Steps (generations) written by this call.
    pub steps: usize,
    /// Why it stopped.
    pub stopped: &'static str,
    /// Refinement simulations recorded in the file now.
    pub total_refinement_simulations: u64,
    /// Directions now.
    pub directions: usize,
}

/// Refines the database at `path` step by step, replacing the file atomically after each (a
/// daemon serving it swaps each generation in). Stops at the file's budget, at convergence or
/// after `params.max_rounds` completed rounds. `on_round` sees each completed round as it
/// lands; `on_simulation` each simulation. The file is read once; a file replaced by another
/// writer in the meantime is not overwritten (the refinement stops with an error).
pub fn refine_file(
    path: &Path,
    subtask: &dyn Subtask,
    params: &RefineParams,
    on_round: &mut dyn FnMut(&RefinementRound, &Contents),
    on_simulation: &(dyn Fn() + Sync),
) -> Result<RefineSummary, RefineError> {
    let mut rounds = Vec::new();
    let mut steps = 0;
    let mut stopped = "round limit";
    let mut seen = crate::db::stamp(path);
    let mut contents = Contents::from_database(&Database::open(path)?);
    check_subtask(&contents, subtask)?;
    while rounds.len() < params.max_rounds {
        let step = match plan_step(&contents, params, budget_left(&contents, params))? {
            Planned::Step(step) => step,
            Planned::Converged => {
                stopped = "converged";
                break;
            }
            Planned::BudgetSpent => {
                stopped = "budget spent";
                break;
            }
        };
        let outcomes = simulate_step(subtask, &step, on_simulation)?;
        let (next, record) = apply_step(&contents, &step, &outcomes)?;
        if step.probes.is_empty() && record.is_none() {
            // A step without simulations that ends no round changes nothing but the
            // generation: the next plan would be the same step, forever.
            return Err(RefineError::Mismatch(format!(
                "{}: refinement made no progress at generation {} (round {}, phase {:?}); the \
                 file's refinement record is not one refinement writes",
                path.display(),
                contents.metadata.generation,
                step.round.number,
                step.round.phase
            )));
        }
        if crate::db::stamp(path) != seen {
            return Err(RefineError::Mismatch(format!(
                "{} was replaced by another writer during the refinement; its generation is \
                 kept, this refinement's step is dropped",
                path.display()
            )));
        }
        crate::db::write_atomic(path, &next)?;
        seen = crate::db::stamp(path);
        steps += 1;
        if let Some(record) = &record {
            on_round(record, &next);
            rounds.push(record.clone());
        }
        contents = next;
    }
    Ok(RefineSummary {
        rounds,
        steps,
        stopped,
        total_refinement_simulations: contents
            .metadata
            .refinement
            .as_ref()
            .map_or(0, |r| r.simulations),
        directions: contents.cells.as_ref().direction_count(),
    })
}
