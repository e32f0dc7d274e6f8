//! The metadata record of a database: what it is, how it was made, and how it was refined.
//!
//! Stored as JSON (serde) in the file's last section, so that it stays readable with any tool
//! and can grow fields without a format change. The refinement history lives here, with the
//! file format, and not with the refiner: a reader of the file needs it (the simulation count)
//! without depending on how rounds are computed.

use serde::{Deserialize, Serialize};

use crate::lattice::Family;
use crate::subtask::{ErrorAxis, OutputAxis};

/// The metadata record: what the database is, how it was made, and how to reproduce it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// The subtask's name (`star-3d`, `grasp-2d`, ...).
    pub subtask: String,
    /// The subtask's parameters, as it reports them.
    pub subtask_parameters: serde_json::Value,
    /// Error coordinates: names, units and scales.
    pub error_axes: Vec<ErrorAxis>,
    /// Output coordinates: names and units.
    pub output_axes: Vec<OutputAxis>,
    /// The lattice construction.
    pub lattice: Family,
    /// Jitter applied before triangulating (0 when none).
    pub hull_jitter: f64,
    /// Radial step, scaled lattice units.
    pub epsilon: f64,
    /// Maximal sampled radius D, scaled lattice units.
    pub max_radius: f64,
    /// Simulator settings (physics parameters), if any.
    pub simulator: serde_json::Value,
    /// Number of samples (origin included).
    pub samples: u64,
    /// Creation time, seconds since the Unix epoch.
    pub created_unix_s: u64,
    /// Generation: 1 for a fresh build, incremented by each refinement.
    pub generation: u64,
    /// The refinement history (`latticedb refine`, `serve --refine`); absent in a database
    /// that was never refined (and then not written, so such files stay unchanged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refinement: Option<Refinement>,
}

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
    /// Its digest (see `sampler::Step::digest`).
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

/// The creation time recorded in a new database: `SOURCE_DATE_EPOCH` if set (the
/// reproducible-builds convention, so two builds can be compared byte for byte), else now.
pub fn creation_time() -> u64 {
    if let Some(t) = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|v| v.trim().parse::<u64>().ok())
    {
        return t;
    }
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}
