//! Applying a step's outcomes: narrowed brackets, advanced searches (and the new directions
//! once they are done), filled samples with their rays' boundaries recomputed; the next
//! generation and the refinement history.

use super::search::{advance_search, land_searches, search_radius};
use super::{ProbeKey, RefineError, Step};
use crate::db::refinement::{Phase, RoundState, SearchStage, StepRecord};
use crate::db::{Contents, Refinement, RefinementRound};
use crate::radial::{boundaries_from_observations, origin_success, Boundary, Rays};
use crate::subtask::{Outcome, StatusFlags};

/// Applies the outcomes of `step` (one per probe, in order; `None` for a probe not simulated)
/// to `contents` and returns the next generation, and the round's record if the step ended it.
pub fn apply_step(
    contents: &Contents,
    step: &Step,
    outcomes: &[Option<Outcome>],
) -> Result<(Contents, Option<RefinementRound>), RefineError> {
    check_outcomes(contents, step, outcomes)?;
    let mut next = contents.clone();
    let mut round = step.round.clone();
    let spent = outcomes.iter().filter(|o| o.is_some()).count() as u64;
    round.record.simulations = round.record.simulations.saturating_add(spent);
    let finished = match round.phase {
        Phase::Bisect => {
            next.rays = bisected(contents, step, outcomes, &mut round.record);
            false
        }
        Phase::Search => {
            let max_radius = contents.metadata.max_radius;
            for (probe, outcome) in step.probes.iter().zip(outcomes) {
                let (ProbeKey::Search { index }, Some(o)) = (probe.key, outcome) else {
                    continue;
                };
                let s = &mut round.searches[index as usize];
                if let Some(r) = search_radius(s, max_radius, round.tolerance) {
                    advance_search(s, r, o.success(), max_radius, round.tolerance);
                }
            }
            let done = round.searches.iter().all(|s| s.stage == SearchStage::Done);
            if done {
                land_searches(contents, &round.searches, &mut next)?;
                round.record.directions_added = round.searches.len() as u64;
                round.searches.clear();
            }
            done
        }
        Phase::Fill => {
            fill(contents, step, outcomes, &mut next, &mut round.record)?;
            true
        }
    };
    let record = finished.then(|| round.record.clone());
    record_step(contents, step, spent, round, finished, &mut next)?;
    Ok((next, record))
}

/// Refuses outcomes that do not belong to `step` or cannot be stored.
fn check_outcomes(
    contents: &Contents,
    step: &Step,
    outcomes: &[Option<Outcome>],
) -> Result<(), RefineError> {
    let meta = &contents.metadata;
    if step.generation != meta.generation {
        return Err(RefineError::Mismatch(format!(
            "the step was planned for generation {}, the database is at generation {}",
            step.generation, meta.generation
        )));
    }
    if outcomes.len() != step.probes.len() {
        return Err(RefineError::Mismatch(format!(
            "{} outcomes for {} probes",
            outcomes.len(),
            step.probes.len()
        )));
    }
    let m = meta.output_axes.len();
    for o in outcomes.iter().flatten() {
        if o.output.len() != m || crate::db::first_unstorable(&o.output).is_some() {
            return Err(RefineError::Mismatch(format!(
                "an outcome has {} outputs (or ones not finite in f32, the stored type); the \
                 database has {m}",
                o.output.len()
            )));
        }
    }
    Ok(())
}

/// The rays with each probed bracket halved towards its probe's outcome.
fn bisected(
    contents: &Contents,
    step: &Step,
    outcomes: &[Option<Outcome>],
    record: &mut RefinementRound,
) -> Rays {
    let origin = origin_success(&contents.flags);
    let mut lists: Vec<Vec<Boundary>> = (0..contents.rays.offsets.len() - 1)
        .map(|k| contents.rays.ray(k).to_vec())
        .collect();
    for (probe, outcome) in step.probes.iter().zip(outcomes) {
        let (ProbeKey::Boundary { ray, index }, Some(o)) = (probe.key, outcome) else {
            continue;
        };
        let b = &mut lists[ray as usize][index as usize];
        let near = origin ^ (index % 2 == 1);
        let mid = 0.5 * (b.inner + b.outer);
        if o.success() == near {
            b.inner = mid;
        } else {
            b.outer = mid;
        }
        record.directions_bisected += 1;
    }
    Rays::from_lists(lists)
}

/// Stores the filled samples in `next`, and recomputes the boundaries of every ray that got
/// new samples from every observation (the searched brackets' ends and every simulated sample).
fn fill(
    contents: &Contents,
    step: &Step,
    outcomes: &[Option<Outcome>],
    next: &mut Contents,
    record: &mut RefinementRound,
) -> Result<(), RefineError> {
    let m = contents.metadata.output_axes.len();
    let layout = contents.layout();
    let mut touched = vec![false; layout.directions];
    for (probe, outcome) in step.probes.iter().zip(outcomes) {
        let (ProbeKey::Sample { index }, Some(o)) = (probe.key, outcome) else {
            continue;
        };
        let i = index as usize;
        next.flags[i] = o.flags.0 & !StatusFlags::UNSIMULATED.0;
        crate::db::store_outputs(&o.output, &mut next.outputs[i * m..(i + 1) * m])
            .map_err(|_| RefineError::Mismatch("an unstorable output".into()))?;
        if let Some((j, _)) = layout.position(i) {
            touched[j] = true;
        }
        record.samples_filled += 1;
    }
    let lists: Vec<Vec<Boundary>> = (0..layout.directions)
        .map(|j| {
            if touched[j] {
                observed_boundaries(contents, &next.flags, j)
            } else {
                contents.rays.ray(j).to_vec()
            }
        })
        .collect();
    next.rays = Rays::from_lists(lists);
    Ok(())
}

/// Ray `j`'s boundaries from its brackets' ends and its simulated samples in `flags`.
fn observed_boundaries(contents: &Contents, flags: &[u32], j: usize) -> Vec<Boundary> {
    let origin = origin_success(&contents.flags);
    let layout = contents.layout();
    let schedule = contents.schedule();
    let mut observations: Vec<(f64, bool)> = Vec::new();
    for (index, b) in contents.rays.ray(j).iter().enumerate() {
        let near = origin ^ (index % 2 == 1);
        observations.push((b.inner, near));
        observations.push((b.outer, !near));
    }
    for (s, i) in layout.ray(j).enumerate() {
        if flags[i] & StatusFlags::UNSIMULATED.0 == 0 {
            observations.push((schedule.radius(s + 1), StatusFlags::succeeded(flags[i])));
        }
    }
    // Where a simulated sample and a bracket end share a radius, the sample wins.
    observations.sort_by(|a, b| a.0.total_cmp(&b.0));
    observations.dedup_by(|later, earlier| {
        if later.0 == earlier.0 {
            earlier.1 = later.1;
            true
        } else {
            false
        }
    });
    observations.retain(|o| o.0 > 0.0);
    boundaries_from_observations(origin, observations)
}

/// Records the step in `next`'s refinement history (the simulations spent, the last step, the
/// round in progress or its record) and makes `next` the following generation.
fn record_step(
    contents: &Contents,
    step: &Step,
    spent: u64,
    round: RoundState,
    finished: bool,
    next: &mut Contents,
) -> Result<(), RefineError> {
    let meta = &contents.metadata;
    let mut history = meta.refinement.clone().unwrap_or_else(|| Refinement {
        rounds: Vec::new(),
        simulations: 0,
        initial_simulations: contents.simulations(),
        criterion: "recorded".to_string(),
        round: None,
        last_step: None,
    });
    history.simulations = history.simulations.saturating_add(spent);
    history.last_step = Some(StepRecord {
        generation: step.generation,
        digest: step.digest(),
    });
    if finished {
        history.rounds.push(round.record);
        history.round = None;
    } else {
        history.round = Some(round);
    }
    next.metadata.refinement = Some(history);
    next.metadata.generation = next.metadata.generation.checked_add(1).ok_or_else(|| {
        RefineError::Mismatch(format!(
            "the database is at generation {}, the last one a file can have",
            meta.generation
        ))
    })?;
    next.metadata.samples = next.flags.len() as u64;
    next.metadata.hull_jitter = next.cells.jitter();
    Ok(())
}
