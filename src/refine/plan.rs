//! Planning a step: the transitions that need no simulation (a new round, the next phase, the
//! cells to split), then the probes of the phase.

use super::score::{choose_cells, density_precision, split_direction};
use super::search::search_radius;
use super::{scaled_point, Planned, Probe, ProbeKey, RefineError, RefineParams, Step};
use crate::db::refinement::{Phase, RoundState, Search, SearchStage};
use crate::db::{Contents, RefinementRound};
use crate::predict::Predictor;
use crate::radial::{origin_success, success_radius};
use crate::subtask::StatusFlags;

/// Plans the next step of refining `contents` with at most `budget` simulations left: the phase
/// transitions that need no simulation (a new round, the next phase, the cells to split) are
/// made here, so the step is what must be simulated next.
pub fn plan_step(
    contents: &Contents,
    params: &RefineParams,
    budget: usize,
) -> Result<Planned, RefineError> {
    if !origin_success(&contents.flags) {
        // The nominal execution fails: every boundary is at the origin and stays there.
        return Ok(Planned::Converged);
    }
    if budget == 0 {
        return Ok(Planned::BudgetSpent);
    }
    let precision = match &params.sigma {
        None => None,
        Some(sigma) => Some(density_precision(&contents.metadata, sigma)?),
    };
    let mut round = current_round(contents, params);
    round.record.sigma = round.sigma.clone();
    let step = |round: RoundState, mut probes: Vec<Probe>| {
        probes.truncate(budget);
        Ok(Planned::Step(Box::new(Step {
            generation: contents.metadata.generation,
            round,
            probes,
        })))
    };
    if round.phase == Phase::Bisect {
        let probes = bisection_probes(contents, round.tolerance);
        if !probes.is_empty() {
            return step(round, probes);
        }
        // Every bracket is tight: choose the cells to split.
        round.searches = new_searches(contents, params, precision.as_deref(), round.tolerance);
        round.phase = if round.searches.is_empty() {
            Phase::Fill
        } else {
            Phase::Search
        };
    }
    if round.phase == Phase::Search {
        // Every search done is applied by `apply_step` (which lands the new directions), so
        // a search phase always has probes.
        let probes = search_probes(contents, &round);
        return step(round, probes);
    }
    let probes = fill_probes(contents);
    if probes.is_empty() {
        return Ok(if round.record.simulations == 0 {
            Planned::Converged
        } else {
            // Nothing to fill: the round ends with a step of no probes (it lands the record).
            Planned::Step(Box::new(Step {
                generation: contents.metadata.generation,
                round,
                probes: Vec::new(),
            }))
        });
    }
    step(round, probes)
}

/// The round in progress, or a new one (its tolerance and density fixed from `params`).
fn current_round(contents: &Contents, params: &RefineParams) -> RoundState {
    let meta = &contents.metadata;
    let history = meta.refinement.as_ref();
    if let Some(round) = history.and_then(|h| h.round.clone()) {
        return round;
    }
    let number = history.map_or(0, |h| h.rounds.len() as u64) + 1;
    let tolerance = params.tolerance.unwrap_or(meta.epsilon / 2.0).max(1e-12);
    RoundState {
        number,
        phase: Phase::Bisect,
        tolerance,
        sigma: params.sigma.as_ref().map(|s| {
            (0..meta.error_axes.len())
                .map(|i| s[i.min(s.len() - 1)])
                .collect()
        }),
        record: RefinementRound {
            round: number,
            simulations: 0,
            directions_before: contents.cells.as_ref().direction_count() as u64,
            directions_added: 0,
            directions_bisected: 0,
            samples_filled: 0,
            tolerance,
            sigma: None,
        },
        searches: Vec::new(),
    }
}

/// A probe at the middle of every bracket wider than `tolerance`.
fn bisection_probes(contents: &Contents, tolerance: f64) -> Vec<Probe> {
    let view = contents.cells.as_ref();
    let rays = contents.rays.view();
    let mut probes = Vec::new();
    for k in 0..view.direction_count() {
        for (j, b) in rays.ray(k).iter().enumerate() {
            if b.outer - b.inner > tolerance {
                probes.push(Probe {
                    key: ProbeKey::Boundary {
                        ray: k as u32,
                        index: j as u32,
                    },
                    point: scaled_point(view.direction(k), 0.5 * (b.inner + b.outer)),
                });
            }
        }
    }
    probes
}

/// The searches of the new directions splitting the best cells (a `growth` fraction of the
/// directions), each starting at the boundary verdict's radius along its direction.
fn new_searches(
    contents: &Contents,
    params: &RefineParams,
    precision: Option<&[f64]>,
    tolerance: f64,
) -> Vec<Search> {
    let meta = &contents.metadata;
    let view = contents.cells.as_ref();
    let n = view.direction_count();
    let rays = contents.rays.view();
    let radii: Vec<f64> = (0..n)
        .map(|k| success_radius(true, rays.ray(k), meta.max_radius))
        .collect();
    let count = ((n as f64 * params.growth).ceil() as usize).max(1);
    let chosen = choose_cells(&view, &radii, precision, tolerance, meta.max_radius, count);
    let scales = contents.scales();
    let predictor = Predictor::from_contents(contents, &scales);
    chosen
        .iter()
        .filter_map(|&c| split_direction(&view, c, n))
        .map(|u| Search {
            guess: predictor.boundary_radius_along(&u),
            direction: u,
            stage: SearchStage::Probe,
            lo: 0.0,
            hi: None,
            step: 2.0 * tolerance,
        })
        .collect()
}

/// The next probe of every search not done.
fn search_probes(contents: &Contents, round: &RoundState) -> Vec<Probe> {
    let max_radius = contents.metadata.max_radius;
    round
        .searches
        .iter()
        .enumerate()
        .filter_map(|(i, s)| {
            search_radius(s, max_radius, round.tolerance).map(|r| Probe {
                key: ProbeKey::Search { index: i as u32 },
                point: scaled_point(&s.direction, r),
            })
        })
        .collect()
}

/// A probe at every unsimulated sample, nearest the origin first.
fn fill_probes(contents: &Contents) -> Vec<Probe> {
    let view = contents.cells.as_ref();
    let layout = contents.layout();
    let schedule = contents.schedule();
    let mut todo: Vec<(usize, usize)> = (0..layout.directions)
        .flat_map(|j| (1..=layout.steps).map(move |s| (j, s)))
        .filter(|&(j, s)| contents.flags[layout.index(j, s)] & StatusFlags::UNSIMULATED.0 != 0)
        .collect();
    todo.sort_by_key(|&(j, s)| (s, j));
    todo.into_iter()
        .map(|(j, s)| Probe {
            key: ProbeKey::Sample {
                index: layout.index(j, s) as u64,
            },
            point: scaled_point(view.direction(j), schedule.radius(s)),
        })
        .collect()
}
