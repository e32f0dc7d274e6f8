//! The background sampler: adaptive refinement of a database with more simulations, where they
//! change answers most (the paper's own proposed fix for the curse of dimension: a lattice that
//! adapts its resolution where accuracy requires it).
//!
//! A round does, within its simulation budget:
//!
//! 1. **Boundary search.** Every direction whose success radius `d_k` is known only to within
//!    more than the tolerance (a grid direction knows it to one radial step `epsilon`: its last
//!    success and its first failure) is bisected between its last known success and first
//!    known failure, one simulation per halving. The conservative verdict depends on the
//!    directions' `d_k` alone, and a grid `d_k` is always up to `epsilon` short.
//! 2. **Splitting.** Each cell is scored by how wide it is, with a bonus where its corners
//!    disagree about the boundary: `(largest angle between two corners) * (D + 2 (max d - min
//!    d))`. Width comes first because a bump or dent of the boundary between corners is
//!    invisible to them. The best scoring cells (a `growth` fraction of the directions) get a
//!    new direction at their (jittered) corner centroid; its `d_k` is found by probing at the
//!    current prediction, stepping out until a success and a failure bracket it, and
//!    bisecting: 4.5-6.4 simulations per direction measured on the 6D subtasks, no radial walk. The lattice is then triangulated
//!    again (qhull) in place, the new directions appended after the old ones.
//!
//!    Given the error density the database will serve ([`RefineParams::sigma`]), the score is
//!    instead the cell's expected misclassified probability: its solid angle times the
//!    density's radial mass over the band of radii where its verdict is uncertain (from the
//!    conservative facet's deepest point to the farthest corner). Refinement then goes where
//!    the robot's errors meet the boundary, not into the density's tails; measured on the 6D
//!    star and the 6D Rapier grasp, this is what halves the false negatives of the uniform
//!    lattice within its budget (docs/validation.md).
//! 3. **Filling.** Once no cell is worth splitting, the radial samples of added directions
//!    (marked [`StatusFlags::UNSIMULATED`]: their success implied by `d_k`, their output
//!    unknown) are simulated, nearest the origin first, so that `e_y` and user criteria see
//!    them.
//!
//! Each round's result is a complete new generation of the database, written atomically by
//! [`refine_file`]; a process killed mid-round loses only that round, and the next run goes on
//! from the last generation on disk. The budget (`max_simulations`) counts the simulations
//! recorded in the file's refinement history, so a rerun continues towards the same total.
//!
//! Success along a ray is assumed to be an interval `[0, d_k)` (the paper's star-shaped
//! region): bisection finds one transition, not holes inside the region.

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cells::{Cells, CellsError};
use crate::db::{Contents, Database, DbError};
use crate::lattice::{DirectionSet, LatticeError};
use crate::subtask::{Outcome, StatusFlags, Subtask, SubtaskError};

/// How a refinement runs.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineParams {
    /// Total refinement simulations the file may record (the initial build not counted).
    pub max_simulations: usize,
    /// Target tolerance on success radii, scaled lattice units: bisection stops below it, and a
    /// cell narrower than it at the boundary is not split. `None`: `epsilon / 2` (finer than
    /// the grid; finer still trades false negatives for false positives, because the grid's
    /// own shortfall of up to `epsilon` is what kept the verdict conservative between corners).
    pub tolerance: Option<f64>,
    /// New directions per round, as a fraction of the current count (rounds grow the lattice
    /// geometrically, so the number of re-triangulations stays logarithmic).
    pub growth: f64,
    /// At most this many rounds per call.
    pub max_rounds: usize,
    /// The error density the database will be used with, if known: standard deviations of a
    /// zero-mean Gaussian, one for all or one per error coordinate, physical units (as
    /// `validate --sigma`). With it, cells are split by the probability mass of their band of
    /// uncertain verdicts (where a misclassification costs most); without it, by width and
    /// corner disagreement alone.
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

/// What one round did (kept in the file's metadata).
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
    /// Directions whose success radius was bisected.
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

/// The refinement history and state of a database (in its metadata).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Refinement {
    /// Every round so far.
    pub rounds: Vec<RefinementRound>,
    /// Simulations of all rounds.
    pub simulations: u64,
    /// Simulations of the initial build (its simulated samples).
    pub initial_simulations: u64,
    /// The success criterion the radii refer to (the subtask's recorded one).
    pub criterion: String,
    /// Per direction, the smallest radius known to fail (scaled units; `None` when no failure
    /// is known up to D). Together with the success radius it brackets the boundary.
    pub failure_radii: Vec<Option<f64>>,
}

impl Refinement {
    /// Simulations behind the database: the initial build's plus every round's.
    pub fn total_simulations(&self) -> u64 {
        self.initial_simulations + self.simulations
    }
}

/// Simulations behind a database's contents (its simulated samples plus refinement searches).
pub fn simulations_of(contents_flags: &[u32], refinement: Option<&Refinement>) -> u64 {
    match refinement {
        Some(r) => r.total_simulations(),
        None => contents_flags
            .iter()
            .filter(|&&f| f & StatusFlags::UNSIMULATED.0 == 0)
            .count() as u64,
    }
}

/// Why a refinement failed.
#[derive(Debug, thiserror::Error)]
pub enum RefineError {
    /// The database file.
    #[error(transparent)]
    Db(#[from] DbError),
    /// A simulation failed.
    #[error("simulating at {error:?}: {source}")]
    Simulation {
        /// The physical error.
        error: Vec<f64>,
        /// The cause.
        source: SubtaskError,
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

/// The outcome of one call of [`refine_round`].
#[derive(Debug)]
pub enum RoundOutcome {
    /// A new generation.
    Refined(Box<Contents>, RefinementRound),
    /// Nothing left worth simulating at this tolerance.
    Converged,
    /// The budget is spent.
    BudgetSpent,
}

/// Counts simulations and stops at the budget (shared by the round's worker threads).
struct Budget<'a> {
    left: AtomicUsize,
    spent: AtomicUsize,
    on_simulation: &'a (dyn Fn() + Sync),
}

impl Budget<'_> {
    /// Takes one simulation from the budget; false when none is left.
    fn take(&self) -> bool {
        let ok = self
            .left
            .fetch_update(Ordering::Relaxed, Ordering::Relaxed, |l| l.checked_sub(1))
            .is_ok();
        if ok {
            self.spent.fetch_add(1, Ordering::Relaxed);
            (self.on_simulation)();
        }
        ok
    }
}

/// Simulates `radius * u` (scaled) and returns the subtask's verdict; `None` when the budget
/// is spent.
fn succeeds(
    subtask: &dyn Subtask,
    u: &[f64],
    radius: f64,
    budget: &Budget<'_>,
) -> Result<Option<bool>, RefineError> {
    if !budget.take() {
        return Ok(None);
    }
    Ok(Some(simulate_at(subtask, u, radius)?.success()))
}

/// Simulates the scaled error `radius * u` (converted to the subtask's physical units).
fn simulate_at(subtask: &dyn Subtask, u: &[f64], radius: f64) -> Result<Outcome, RefineError> {
    let error: Vec<f64> = subtask
        .error_axes()
        .iter()
        .zip(u)
        .map(|(a, x)| a.to_physical(radius * x))
        .collect();
    subtask
        .simulate(&error)
        .map_err(|source| RefineError::Simulation { error, source })
}

/// Bisects `[lo, hi]` (success at `lo`, failure at `hi`) until it is narrower than
/// `tolerance` or the budget is spent.
fn bisect(
    subtask: &dyn Subtask,
    u: &[f64],
    mut lo: f64,
    mut hi: f64,
    tolerance: f64,
    budget: &Budget<'_>,
) -> Result<(f64, f64), RefineError> {
    while hi - lo > tolerance {
        let mid = 0.5 * (lo + hi);
        match succeeds(subtask, u, mid, budget)? {
            Some(true) => lo = mid,
            Some(false) => hi = mid,
            None => break,
        }
    }
    Ok((lo, hi))
}

/// Per direction, the smallest grid radius whose sample failed (infinite if none up to D).
fn grid_failure_radii(contents: &Contents) -> Vec<f64> {
    let n = contents.cells.as_ref().direction_count();
    let steps = contents.radial_steps as usize;
    let eps = contents.metadata.epsilon;
    let ok = |f: u32| StatusFlags(f).contains(StatusFlags::SUCCESS);
    (0..n)
        .map(|k| {
            if !ok(contents.flags[0]) {
                return 0.0;
            }
            let ray = &contents.flags[1 + k * steps..1 + (k + 1) * steps];
            match ray.iter().position(|&f| !ok(f)) {
                None => f64::INFINITY,
                Some(i) => (i + 1) as f64 * eps,
            }
        })
        .collect()
}

/// Per scaled error coordinate, the precision `1 / sigma^2` of the zero-mean Gaussian with
/// standard deviations `sigma` (physical units).
fn density_precision(meta: &crate::db::Metadata, sigma: &[f64]) -> Result<Vec<f64>, RefineError> {
    let k = meta.error_axes.len();
    if !(sigma.len() == k || sigma.len() == 1) || sigma.iter().any(|s| !s.is_finite() || *s <= 0.0)
    {
        return Err(RefineError::BadParams(format!(
            "the refinement density needs positive, finite standard deviations, one for all \
             or one per error coordinate ({k}), got {sigma:?}"
        )));
    }
    Ok(meta
        .error_axes
        .iter()
        .enumerate()
        .map(|(i, a)| (a.physical_per_lattice_unit / sigma[i.min(sigma.len() - 1)]).powi(2))
        .collect())
}

/// The unit centroid of cell `c`'s corner directions, where a split puts its new direction and
/// where the cell's facet sags most (`None` if the corners cancel out).
fn corner_centroid(
    view: &crate::cells::CellsRef<'_>,
    c: usize,
) -> Option<[f64; crate::lattice::MAX_DIMS]> {
    let k = view.dims;
    let mut u = [0.0f64; crate::lattice::MAX_DIMS];
    for &i in view.cell_corners(c) {
        for (x, y) in u[..k].iter_mut().zip(view.direction(i as usize)) {
            *x += y;
        }
    }
    (crate::lattice::normalise(&mut u[..k]) >= 1e-9).then_some(u)
}

/// The probability mass, up to the density's constant factor, of the band of cell `c` where
/// the verdict is uncertain: the cell's solid angle (`|det|` of its corner matrix, which is
/// proportional to it for small cells) times the radial mass `int r^(K-1) p(r u) dr` along
/// its centroid `u` between the lower of the conservative facet (at the centroid, where it
/// sags most) and the nearest corner radius, and the farthest corner radius, each widened by
/// the tolerance. This is the expected misclassified probability the split can remove: a
/// wide band far out in the density's tail costs less than a thin one where the errors are.
fn uncertain_mass(
    view: &crate::cells::CellsRef<'_>,
    c: usize,
    radii: &[f64],
    precision: &[f64],
    tolerance: f64,
    max_radius: f64,
) -> f64 {
    let k = view.dims;
    let corners = view.cell_corners(c);
    let inverse = &view.inverse[c * k * k..(c + 1) * k * k];
    let Some(u) = corner_centroid(view, c) else {
        return 0.0;
    };
    let (mut nearest, mut farthest, mut inverse_boundary) = (f64::INFINITY, 0.0f64, 0.0);
    for (row, &i) in corners.iter().enumerate() {
        let w = crate::lattice::dot(&inverse[row * k..(row + 1) * k], &u[..k]);
        let d = radii[i as usize];
        nearest = nearest.min(d);
        farthest = farthest.max(d);
        if w > 0.0 {
            inverse_boundary += if d > 0.0 { w / d } else { f64::INFINITY };
        }
    }
    let facet = if inverse_boundary > 0.0 {
        1.0 / inverse_boundary
    } else {
        max_radius
    };
    let lo = (facet.min(nearest) - tolerance).max(0.0);
    let hi = (farthest + tolerance).min(max_radius);
    if hi <= lo {
        return 0.0;
    }
    let q: f64 = u[..k].iter().zip(precision).map(|(x, p)| x * x * p).sum();
    let radial = |r: f64| r.powi(k as i32 - 1) * (-0.5 * q * r * r).exp();
    // Simpson's rule: the integrand is smooth and the band narrow.
    const INTERVALS: usize = 16;
    let h = (hi - lo) / INTERVALS as f64;
    let mut sum = radial(lo) + radial(hi);
    for i in 1..INTERVALS {
        sum += radial(lo + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    let mass = sum * h / 3.0;
    let determinant = nalgebra::DMatrix::from_row_slice(k, k, inverse).determinant();
    if determinant == 0.0 || !determinant.is_finite() {
        return 0.0;
    }
    mass / determinant.abs()
}

/// One refinement round of `contents` with `subtask` (the one it was built with), spending at
/// most `budget` simulations; `on_simulation` is called after each (progress bars).
pub fn refine_round(
    contents: &Contents,
    subtask: &dyn Subtask,
    params: &RefineParams,
    budget: usize,
    on_simulation: &(dyn Fn() + Sync),
) -> Result<RoundOutcome, RefineError> {
    let meta = &contents.metadata;
    let view = contents.cells.as_ref();
    let k = view.dims;
    if subtask.error_dims() != k || subtask.name() != meta.subtask {
        return Err(RefineError::Mismatch(format!(
            "the database holds {} ({k}D); refining it needs that subtask, not {} ({}D)",
            meta.subtask,
            subtask.name(),
            subtask.error_dims()
        )));
    }
    if budget == 0 {
        return Ok(RoundOutcome::BudgetSpent);
    }
    let eps = meta.epsilon;
    let max_radius = meta.max_radius;
    let tolerance = params.tolerance.unwrap_or(eps / 2.0).max(1e-12);
    let n = view.direction_count();
    let steps = contents.radial_steps as usize;
    if !StatusFlags(contents.flags[0]).contains(StatusFlags::SUCCESS) {
        // The nominal execution fails: every radius is 0 and stays 0.
        return Ok(RoundOutcome::Converged);
    }
    let mut radii = contents.radii.clone();
    let mut failures = match &meta.refinement {
        Some(r) if r.failure_radii.len() == n => r
            .failure_radii
            .iter()
            .map(|f| f.unwrap_or(f64::INFINITY))
            .collect(),
        _ => grid_failure_radii(contents),
    };
    let precision = match &params.sigma {
        None => None,
        Some(sigma) => Some(density_precision(meta, sigma)?),
    };
    let budget = Budget {
        left: AtomicUsize::new(budget),
        spent: AtomicUsize::new(0),
        on_simulation,
    };

    // 1. Boundary search on every direction known too loosely.
    let loose: Vec<usize> = (0..n)
        .filter(|&j| radii[j] < max_radius && failures[j].min(max_radius) - radii[j] > tolerance)
        .collect();
    let bisected: Vec<(usize, f64, f64)> = loose
        .par_iter()
        .map(|&j| {
            let hi = failures[j].min(max_radius);
            let (lo, hi) = bisect(subtask, view.direction(j), radii[j], hi, tolerance, &budget)?;
            Ok((j, lo, hi))
        })
        .collect::<Result<_, RefineError>>()?;
    for &(j, lo, hi) in &bisected {
        radii[j] = lo;
        failures[j] = hi;
    }

    // 2. Split the widest cells (a bonus where their corners disagree), if budget is left.
    let mut added: Vec<(Vec<f64>, f64, f64)> = Vec::new();
    if budget.left.load(Ordering::Relaxed) > 0 {
        let mut scored: Vec<(f64, usize)> = (0..view.len())
            .filter_map(|c| {
                let corners = view.cell_corners(c);
                let (lo, hi) = corners.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &i| {
                    (a.min(radii[i as usize]), b.max(radii[i as usize]))
                });
                let spread = hi - lo;
                let mean =
                    corners.iter().map(|&i| radii[i as usize]).sum::<f64>() / corners.len() as f64;
                let mut min_dot = 1.0f64;
                for (a, &i) in corners.iter().enumerate() {
                    for &j in &corners[a + 1..] {
                        let dot: f64 = view
                            .direction(i as usize)
                            .iter()
                            .zip(view.direction(j as usize))
                            .map(|(x, y)| x * y)
                            .sum();
                        min_dot = min_dot.min(dot);
                    }
                }
                let angle = min_dot.clamp(-1.0, 1.0).acos();
                // The width of the cell times how much of the sampled radius its boundary
                // may cover: cells are split by size first (an undetected bump or dent can be
                // anywhere), and where the corners disagree the band of guessed verdicts is
                // wider. (Weighting by the corners' mean radius instead refines the bulges
                // and leaves the dents coarse: measured on the 6D star, twice the false
                // positives.)
                let score = match &precision {
                    None => angle * (max_radius + 2.0 * spread),
                    Some(p) => uncertain_mass(&view, c, &radii, p, tolerance, max_radius),
                };
                if angle * (mean + spread) <= tolerance {
                    // Smaller than the tolerance at the boundary: nothing to gain.
                    return None;
                }
                Some((score, c))
            })
            .collect();
        scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let count = ((n as f64 * params.growth).ceil() as usize).max(1);
        let chosen: Vec<usize> = scored.iter().take(count).map(|&(_, c)| c).collect();
        let found: Vec<Option<(Vec<f64>, f64, f64)>> = chosen
            .par_iter()
            .map(|&c| {
                let Some(centroid) = corner_centroid(&view, c) else {
                    return Ok(None);
                };
                let mut u = centroid[..k].to_vec();
                // A centroid can be co-spherical with its neighbours' (symmetric lattices):
                // jitter it like the lattice's own hull jitter, before anything is simulated
                // on it, so the refined hull is simplicial without moving old directions.
                for (i, x) in u.iter_mut().enumerate() {
                    *x += crate::cells::HULL_JITTER
                        * crate::cells::jitter_value((n + c) as u64 * 8 + i as u64);
                }
                crate::lattice::normalise(&mut u);
                // Start from the current conservative prediction along `u` (the harmonic
                // interpolation of the cell's corner radii), then step outwards by doubling
                // steps until a success and a failure bracket the boundary: a few simulations
                // when the prediction is good, never more than a bisection from scratch.
                let location = view.locate(&u)?;
                let inverse: f64 = location
                    .weights
                    .iter()
                    .zip(location.corners.iter())
                    .map(|(w, &c)| {
                        let d = radii[c as usize];
                        if d > 0.0 {
                            w / d
                        } else if *w > 0.0 {
                            f64::INFINITY
                        } else {
                            0.0
                        }
                    })
                    .sum();
                let guess = if inverse > 0.0 {
                    (1.0 / inverse).min(max_radius)
                } else {
                    max_radius
                };
                let step0 = 2.0 * tolerance;
                let (mut lo, mut hi) = (0.0, f64::INFINITY);
                match succeeds(subtask, &u, guess, &budget)? {
                    None => return Ok(None),
                    Some(true) => {
                        lo = guess;
                        let mut step = step0;
                        while lo < max_radius {
                            let probe = (lo + step).min(max_radius);
                            match succeeds(subtask, &u, probe, &budget)? {
                                None => return Ok(None),
                                Some(true) => lo = probe,
                                Some(false) => {
                                    hi = probe;
                                    break;
                                }
                            }
                            step *= 2.0;
                        }
                    }
                    Some(false) => {
                        hi = guess;
                        let mut step = step0;
                        loop {
                            let probe = (hi - step).max(0.0);
                            if probe <= 0.0 {
                                break; // the origin is known to succeed
                            }
                            match succeeds(subtask, &u, probe, &budget)? {
                                None => return Ok(None),
                                Some(true) => {
                                    lo = probe;
                                    break;
                                }
                                Some(false) => hi = probe,
                            }
                            step *= 2.0;
                        }
                    }
                }
                if hi.is_infinite() {
                    return Ok(Some((u, max_radius, f64::INFINITY)));
                }
                let (lo, hi) = bisect(subtask, &u, lo, hi, tolerance, &budget)?;
                Ok(Some((u, lo, hi)))
            })
            .collect::<Result<_, RefineError>>()?;
        added = found.into_iter().flatten().collect();
    }

    // 3. Fill unsimulated samples once nothing is worth splitting.
    let mut flags = contents.flags.clone();
    let mut outputs = contents.outputs.clone();
    let m = meta.output_axes.len();
    let mut filled = 0u64;
    if added.is_empty() && budget.left.load(Ordering::Relaxed) > 0 {
        let mut todo: Vec<(usize, usize)> = (0..n)
            .flat_map(|j| (1..=steps).map(move |s| (j, s)))
            .filter(|&(j, s)| flags[1 + j * steps + s - 1] & StatusFlags::UNSIMULATED.0 != 0)
            .collect();
        todo.sort_by_key(|&(j, s)| (s, j));
        let left = budget.left.load(Ordering::Relaxed);
        todo.truncate(left);
        let results: Vec<(usize, u32, Vec<f64>)> = todo
            .par_iter()
            .map(|&(j, s)| {
                budget.take();
                let outcome = simulate_at(subtask, view.direction(j), s as f64 * eps)?;
                Ok((1 + j * steps + s - 1, outcome.flags.0, outcome.output))
            })
            .collect::<Result<_, RefineError>>()?;
        for (sample, f, y) in results {
            if y.len() != m || y.iter().any(|v| !v.is_finite()) {
                return Err(RefineError::Mismatch(format!(
                    "the subtask returned {} outputs (or non-finite ones); the database has {m}",
                    y.len()
                )));
            }
            flags[sample] = f;
            outputs[sample * m..(sample + 1) * m].copy_from_slice(&y);
            // A filled sample that fails below the searched radius lowers it (conservative).
            let (j, s) = ((sample - 1) / steps, (sample - 1) % steps + 1);
            if !StatusFlags(f).contains(StatusFlags::SUCCESS) {
                let r = s as f64 * eps;
                if r <= radii[j] {
                    radii[j] = (s - 1) as f64 * eps;
                    failures[j] = failures[j].min(r);
                }
            }
            filled += 1;
        }
    }

    let spent = budget.spent.load(Ordering::Relaxed) as u64;
    if spent == 0 {
        return Ok(if budget.left.load(Ordering::Relaxed) == 0 {
            RoundOutcome::BudgetSpent
        } else {
            RoundOutcome::Converged
        });
    }

    // The new generation: old directions first (indices and samples unchanged), then the new.
    let cells = if added.is_empty() {
        contents.cells.clone()
    } else {
        let mut coords = view.directions.to_vec();
        for (u, _, _) in &added {
            coords.extend_from_slice(u);
        }
        let set = DirectionSet::from_rows(k, meta.lattice, coords)?;
        Cells::build_in_place(&set)?
    };
    // New directions' samples: success implied by the searched radius, outputs estimated by
    // the previous generation's interpolation (the last known value beyond its reach).
    let scales: Vec<f64> = meta
        .error_axes
        .iter()
        .map(|a| a.physical_per_lattice_unit)
        .collect();
    let previous = crate::predict::Predictor::from_contents(contents, &scales);
    let mut implied_flags = Vec::with_capacity(added.len() * steps);
    let mut estimates = Vec::with_capacity(added.len() * steps * m);
    for (u, lo, hi) in &added {
        radii.push(*lo);
        failures.push(*hi);
        let mut last = contents.outputs[..m].to_vec();
        let mut y = vec![0.0; m];
        for s in 1..=steps {
            let r = s as f64 * eps;
            let mut f = StatusFlags::UNSIMULATED.0;
            if r <= *lo {
                f |= StatusFlags::SUCCESS.0;
            }
            implied_flags.push(f);
            let e: Vec<f64> = u.iter().zip(&scales).map(|(x, sc)| r * x * sc).collect();
            if previous.predict_into(&e, &mut y).is_ok() && y.iter().all(|v| v.is_finite()) {
                last.copy_from_slice(&y);
            }
            estimates.extend_from_slice(&last);
        }
    }
    flags.extend_from_slice(&implied_flags);
    outputs.extend_from_slice(&estimates);
    let mut metadata = meta.clone();
    let mut refinement = meta.refinement.clone().unwrap_or_else(|| Refinement {
        rounds: Vec::new(),
        simulations: 0,
        initial_simulations: simulations_of(&contents.flags, None),
        criterion: "recorded".to_string(),
        failure_radii: Vec::new(),
    });
    let round = RefinementRound {
        round: refinement.rounds.len() as u64 + 1,
        simulations: spent,
        directions_before: n as u64,
        directions_added: added.len() as u64,
        directions_bisected: bisected.len() as u64,
        samples_filled: filled,
        tolerance,
        // Recorded per coordinate, as `validate --sigma` takes it back.
        sigma: params
            .sigma
            .as_ref()
            .map(|s| (0..k).map(|i| s[i.min(s.len() - 1)]).collect()),
    };
    refinement.rounds.push(round.clone());
    refinement.simulations += spent;
    refinement.failure_radii = failures
        .iter()
        .map(|&f| f.is_finite().then_some(f))
        .collect();
    metadata.refinement = Some(refinement);
    metadata.generation += 1;
    metadata.samples = flags.len() as u64;
    metadata.hull_jitter = cells.jitter();
    Ok(RoundOutcome::Refined(
        Box::new(Contents {
            metadata,
            cells,
            radial_steps: contents.radial_steps,
            flags,
            outputs,
            radii,
        }),
        round,
    ))
}

/// What [`refine_file`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineSummary {
    /// The rounds of this call.
    pub rounds: Vec<RefinementRound>,
    /// Why it stopped.
    pub stopped: &'static str,
    /// Refinement simulations recorded in the file now.
    pub total_refinement_simulations: u64,
    /// Directions now.
    pub directions: usize,
}

/// Refines the database at `path` round by round, replacing the file atomically after each
/// (a daemon serving it swaps each generation in). Stops at the file's budget, at convergence
/// or after `params.max_rounds`. `on_round` sees each round as it lands; `on_simulation` each
/// simulation.
pub fn refine_file(
    path: &Path,
    subtask: &dyn Subtask,
    params: &RefineParams,
    on_round: &mut dyn FnMut(&RefinementRound, &Contents),
    on_simulation: &(dyn Fn() + Sync),
) -> Result<RefineSummary, RefineError> {
    let mut rounds = Vec::new();
    let mut stopped = "round limit";
    for _ in 0..params.max_rounds {
        let db = Database::open(path)?;
        let contents = Contents::from_database(&db);
        drop(db);
        let recorded = contents
            .metadata
            .refinement
            .as_ref()
            .map(|r| r.simulations)
            .unwrap_or(0) as usize;
        let budget = params.max_simulations.saturating_sub(recorded);
        match refine_round(&contents, subtask, params, budget, on_simulation)? {
            RoundOutcome::Refined(next, round) => {
                crate::db::write_atomic(path, &next)?;
                on_round(&round, &next);
                rounds.push(round);
            }
            RoundOutcome::Converged => {
                stopped = "converged";
                break;
            }
            RoundOutcome::BudgetSpent => {
                stopped = "budget spent";
                break;
            }
        }
    }
    let db = Database::open(path)?;
    Ok(RefineSummary {
        rounds,
        stopped,
        total_refinement_simulations: db
            .metadata()
            .refinement
            .as_ref()
            .map(|r| r.simulations)
            .unwrap_or(0),
        directions: db.direction_count(),
    })
}
