//! The refinement record a database carries: every completed round, the round in progress
//! (its phase and its new directions' searches, so that a killed refinement resumes), and the
//! last step applied. Stored in the metadata; how rounds are computed is `crate::refine`'s.

use serde::{Deserialize, Serialize};

/// What one refinement round did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RefinementRound {
    /// 1, 2, ...
    pub round: u64,
    /// Simulations spent in this round.
    pub simulations: u64,
    /// Directions before the round.
    pub directions_before: u64,
    /// Directions added by splitting.
    pub directions_added: u64,
    /// Directions whose boundaries were bisected.
    pub directions_bisected: u64,
    /// Unsimulated samples filled.
    pub samples_filled: u64,
    /// The tolerance, scaled lattice units.
    pub tolerance: f64,
    /// The error density the splitting targeted (Gaussian standard deviations per error
    /// coordinate, physical units), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<Vec<f64>>,
}

/// The refinement history of a database.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refinement {
    /// Every round so far.
    pub rounds: Vec<RefinementRound>,
    /// Simulations of all rounds.
    pub simulations: u64,
    /// Simulations of the initial build (its simulated samples).
    pub initial_simulations: u64,
    /// The success criterion the boundaries refer to (the subtask's recorded one).
    pub criterion: String,
    /// The round in progress, if one is.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub round: Option<RoundState>,
    /// The last step applied (what `refine --tell` checks a repeated tell against).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub last_step: Option<StepRecord>,
}

/// Identifies an applied refinement step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct StepRecord {
    /// The generation it was planned from.
    pub generation: u64,
    /// Its digest (see `crate::refine::Step::digest`).
    pub digest: u32,
}

impl Refinement {
    /// Simulations behind the database: the initial build's plus every round's.
    pub fn total_simulations(&self) -> u64 {
        self.initial_simulations.saturating_add(self.simulations)
    }

    /// Checks the record against its own rules, for a database of `dims` error coordinates
    /// sampled to `max_radius` (D): rounds numbered 1, 2, ...; positive finite tolerances and
    /// densities; the round in progress numbered next, its searches (only in the search
    /// phase) of unit directions with brackets inside `[0, D]` and positive steps. A crafted
    /// record could otherwise steer refinement into steps that never progress.
    pub fn check(&self, dims: usize, max_radius: f64) -> Result<(), String> {
        let positive = |x: f64| x.is_finite() && x > 0.0;
        let density = |sigma: &Option<Vec<f64>>| match sigma {
            Some(s) if s.len() != dims || !s.iter().all(|&x| positive(x)) => Err(format!(
                "a refinement density of {s:?}: {dims} positive standard deviations expected"
            )),
            _ => Ok(()),
        };
        for (i, r) in self.rounds.iter().enumerate() {
            if r.round != i as u64 + 1 || !positive(r.tolerance) {
                return Err(format!(
                    "refinement round {} (tolerance {}) is not round {} with a positive \
                     tolerance",
                    r.round,
                    r.tolerance,
                    i + 1
                ));
            }
            density(&r.sigma)?;
        }
        let Some(round) = &self.round else {
            return Ok(());
        };
        if round.number != self.rounds.len() as u64 + 1 || !positive(round.tolerance) {
            return Err(format!(
                "the refinement round in progress is round {} of tolerance {}; round {} with \
                 a positive tolerance expected",
                round.number,
                round.tolerance,
                self.rounds.len() + 1
            ));
        }
        density(&round.sigma)?;
        if (round.phase == Phase::Search) == round.searches.is_empty() {
            return Err(format!(
                "the round in progress is in phase {:?} with {} searches (searches belong to \
                 the search phase, which has some)",
                round.phase,
                round.searches.len()
            ));
        }
        for (i, s) in round.searches.iter().enumerate() {
            s.check(dims, max_radius)
                .map_err(|detail| format!("search {i} of the round in progress: {detail}"))?;
        }
        Ok(())
    }
}

impl Search {
    fn check(&self, dims: usize, max_radius: f64) -> Result<(), String> {
        let norm = self.direction.iter().map(|x| x * x).sum::<f64>().sqrt();
        if self.direction.len() != dims || !(norm - 1.0).abs().le(&1e-9) {
            return Err(format!(
                "its direction has {} coordinates of norm {norm}; a unit vector of {dims} \
                 expected",
                self.direction.len()
            ));
        }
        let within = |x: f64| x.is_finite() && (0.0..=max_radius).contains(&x);
        if !(within(self.guess) && within(self.lo) && self.step.is_finite() && self.step > 0.0) {
            return Err(format!(
                "guess {}, lo {} and step {} must lie in [0, D = {max_radius}] (the step \
                 positive)",
                self.guess, self.lo, self.step
            ));
        }
        match self.hi {
            Some(hi) if !(within(hi) && hi > self.lo) => Err(format!(
                "its bracket [{}, {hi}] is not inside [0, D = {max_radius}] in order",
                self.lo
            )),
            None if matches!(self.stage, SearchStage::In | SearchStage::Bisect) => Err(format!(
                "stage {:?} needs a failure radius, and there is none",
                self.stage
            )),
            _ => Ok(()),
        }
    }
}

/// The phase of the round in progress.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// Halving boundary brackets.
    Bisect,
    /// Searching the boundaries of new directions.
    Search,
    /// Simulating unsimulated samples.
    Fill,
}

/// Where one new direction's boundary search stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SearchStage {
    /// The first probe, at the current prediction, is due.
    Probe,
    /// Stepping outwards from a success (`lo`) until a failure.
    Out,
    /// Stepping inwards from a failure (`hi`) until a success.
    In,
    /// Halving `[lo, hi]`.
    Bisect,
    /// Bracketed to the tolerance (or successful up to D).
    Done,
}

/// One new direction's boundary search (kept in the file while the round runs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Search {
    /// The new direction (unit, scaled lattice units; already jittered).
    pub direction: Vec<f64>,
    /// Where the search stands.
    pub stage: SearchStage,
    /// The first probe's radius.
    pub guess: f64,
    /// The largest radius seen to succeed.
    pub lo: f64,
    /// The smallest radius seen to fail (`None`: none yet).
    pub hi: Option<f64>,
    /// The next outward or inward step.
    pub step: f64,
}

/// The round in progress (kept in the file's metadata between steps).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RoundState {
    /// The round's number (1, 2, ...).
    pub number: u64,
    /// Its phase.
    pub phase: Phase,
    /// The tolerance, scaled lattice units (fixed for the round).
    pub tolerance: f64,
    /// The density the round splits for (fixed for the round).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<Vec<f64>>,
    /// What the round did so far.
    pub record: RefinementRound,
    /// The new directions' searches (phase [`Phase::Search`]).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub searches: Vec<Search>,
}
