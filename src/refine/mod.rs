//! Refinement (the background sampler of the paper's outlook): adaptive refinement of a database with more simulations, where they
//! change answers most (the paper's own proposed fix for the curse of dimension: a lattice that
//! adapts its resolution where accuracy requires it).
//!
//! A *round* goes through phases:
//!
//! 1. **Bisection.** Every ray boundary whose bracket is wider than the tolerance (a grid
//!    boundary is known to one radial step `epsilon`: the last sample on one side and the
//!    first on the other) is halved, one simulation per boundary per step, until every bracket
//!    is within the tolerance. Every boundary of a ray is refined, the holes' too.
//! 2. **Search.** Each cell is scored by how wide it is, with a bonus where its corners
//!    disagree about the boundary: `(largest angle between two corners) * (D + 2 (max d - min
//!    d))`. Width comes first because a bump or dent of the boundary between corners is
//!    invisible to them. The best scoring cells (a `growth` fraction of the directions) get a
//!    new direction at their (jittered) corner centroid, whose boundary is searched for: a
//!    probe at the current prediction, steps out (doubling) until a success and a failure
//!    bracket it, then bisection (4.5-6.4 simulations per direction measured on the 6D
//!    subtasks, no radial walk). When every search is done, the lattice is triangulated again
//!    (qhull) in place, the new directions appended after the old ones.
//!
//!    Given the error density the database will serve ([`RefineParams::sigma`]), the score is
//!    instead the cell's expected misclassified probability: its solid angle times the
//!    density's radial mass over the band of radii where its verdict is uncertain (from the
//!    conservative facet's deepest point to the farthest corner). Refinement then goes where
//!    the robot's errors meet the boundary, not into the density's tails.
//! 3. **Filling.** In a round where no cell is worth splitting, the radial samples of added
//!    directions (marked [`StatusFlags::UNSIMULATED`]: their success implied by the search,
//!    their output the previous generation's interpolation) are simulated, nearest the origin
//!    first, so that `e_y` and user criteria see them; the ray's boundaries are then recomputed
//!    from every observation.
//!
//! Each phase advances in *steps*: a batch of independent probes ([`plan_step`]), simulated in
//! any order and in parallel, whose outcomes are applied at once ([`apply_step`]) as one new
//! generation of the file. A step is a pure function of the file (and the parameters), so the
//! same steps can be computed by anyone: `latticedb refine` simulates them itself, `refine
//! --ask`/`--tell` hands them to another simulator or a cluster, with byte-identical
//! generations. The round in progress (its phase, its searches) is kept in the file's metadata,
//! so a process killed mid-round loses only the step in flight. The budget
//! (`max_simulations`) counts the simulations recorded in the file, so a rerun continues

mod apply;
mod file;
mod plan;
mod score;
mod search;

pub use apply::apply_step;
pub use file::{refine_file, simulate_step, RefineSummary};
pub use plan::plan_step;

use serde::{Deserialize, Serialize};

use crate::cells::CellsError;
use crate::db::refinement::RoundState;
use crate::db::{Contents, DbError};
use crate::lattice::LatticeError;
use crate::subtask::{Subtask, SubtaskError};

/// How a refinement runs.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineParams {
    /// Total refinement simulations the file may record (the initial build not counted).
    pub max_simulations: usize,
    /// Target tolerance on boundary brackets, scaled lattice units: bisection stops below it,
    /// and a cell narrower than it at the boundary is not split. `None`: `epsilon / 2`.
    pub tolerance: Option<f64>,
    /// New directions per round, as a fraction of the current count (rounds grow the lattice
    /// geometrically, so the number of re-triangulations stays logarithmic).
    pub growth: f64,
    /// At most this many rounds per call.
    pub max_rounds: usize,
    /// The error density the database will be used with, if known: standard deviations of a
    /// zero-mean Gaussian, one for all or one per error coordinate, physical units (as
    /// `validate --sigma`). With it, cells are split by the probability mass of their band of
    /// uncertain verdicts; without it, by width and corner disagreement alone.
    pub sigma: Option<Vec<f64>>,
}

impl Default for RefineParams {
    fn default() -> Self {
        RefineParams {
            max_simulations: 10_000,
            tolerance: None,
            growth: 0.25,
            max_rounds: 1000,
            sigma: None,
        }
    }
}

/// What a probe is for: the key its outcome is applied by.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ProbeKey {
    /// Halving boundary `index` of ray `ray`.
    Boundary {
        /// The ray.
        ray: u32,
        /// The boundary along it.
        index: u32,
    },
    /// The next probe of search `index`.
    Search {
        /// The search.
        index: u32,
    },
    /// Simulating sample `index`.
    Sample {
        /// The sample index.
        index: u64,
    },
}

/// One simulation a step asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct Probe {
    /// What it is for.
    pub key: ProbeKey,
    /// The scaled error to simulate.
    pub point: Vec<f64>,
}

/// The next step of a refinement: the probes of one batch and the state they belong to.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    /// The generation the step was planned from (and applies to).
    pub generation: u64,
    /// The round and phase after the transitions planning made (a new round, the next
    /// phase, the chosen searches).
    pub round: RoundState,
    /// The probes, in a fixed order.
    pub probes: Vec<Probe>,
}

impl Step {
    /// A digest of the step (generation, phase, every probe's key and point), identifying
    /// what outcomes were computed for.
    pub fn digest(&self) -> u32 {
        let mut h = crc32fast::Hasher::new();
        h.update(&self.generation.to_le_bytes());
        h.update(&[self.round.phase as u8]);
        h.update(&self.round.number.to_le_bytes());
        for p in &self.probes {
            h.update(serde_json::to_string(&p.key).unwrap_or_default().as_bytes());
            for x in &p.point {
                h.update(&x.to_le_bytes());
            }
        }
        h.finalize()
    }
}

/// What planning found.
#[derive(Debug, Clone, PartialEq)]
pub enum Planned {
    /// A step to simulate.
    Step(Box<Step>),
    /// Nothing left worth simulating at this tolerance.
    Converged,
    /// The budget is spent.
    BudgetSpent,
}

/// Why a refinement failed.
#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    /// The database file.
    #[error(transparent)]
    Db(#[from] DbError),
    /// A simulation failed.
    #[error("simulating at {error:?}: {cause}")]
    Simulation {
        /// The physical error.
        error: Vec<f64>,
        /// The cause (named so that it is printed once: a source would be printed again).
        cause: SubtaskError,
    },
    /// The refined lattice could not be triangulated.
    #[error("re-triangulating the refined lattice: {0}")]
    Cells(#[from] CellsError),
    /// The refined directions were rejected.
    #[error(transparent)]
    Lattice(#[from] LatticeError),
    /// The subtask does not match the database.
    #[error("{0}")]
    Mismatch(String),
    /// The refinement parameters are unusable (e.g. a density of the wrong dimension).
    #[error("{0}")]
    BadParams(String),
}

/// Checks that `subtask` is the one `contents` was built with.
pub fn check_subtask(contents: &Contents, subtask: &dyn Subtask) -> Result<(), RefineError> {
    let meta = &contents.metadata;
    let k = meta.error_axes.len();
    if subtask.error_dims() != k || subtask.name() != meta.subtask {
        return Err(RefineError::Mismatch(format!(
            "the database holds {} ({k}D); refining it needs that subtask, not {} ({}D)",
            meta.subtask,
            subtask.name(),
            subtask.error_dims()
        )));
    }
    Ok(())
}

/// Simulations left of `params.max_simulations` for `contents`.
pub fn budget_left(contents: &Contents, params: &RefineParams) -> usize {
    let recorded = contents
        .metadata
        .refinement
        .as_ref()
        .map_or(0, |r| r.simulations) as usize;
    params.max_simulations.saturating_sub(recorded)
}

/// `radius * u`.
pub(super) fn scaled_point(u: &[f64], radius: f64) -> Vec<f64> {
    u.iter().map(|x| radius * x).collect()
}
