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
