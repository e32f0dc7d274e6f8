//! The background sampler: adaptive refinement of a database with more simulations, where they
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
//! towards the same total, and a step's probes are cut to what is left, in a fixed order.

use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cells::{Cells, CellsError, CellsRef};
use crate::db::metadata::{Phase, RoundState, Search, SearchStage, StepRecord};
use crate::db::{Contents, Database, DbError, Refinement, RefinementRound};
use crate::lattice::{DirectionSet, LatticeError, MAX_DIMS};
use crate::radial::{boundaries_from_observations, origin_success, success_radius, Boundary, Rays};
use crate::subtask::{Outcome, StatusFlags, Subtask, SubtaskError};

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
fn corner_centroid(view: &CellsRef<'_>, c: usize) -> Option<[f64; MAX_DIMS]> {
    let k = view.dims;
    let mut u = [0.0f64; MAX_DIMS];
    for &i in view.cell_corners(c).iter() {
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
    view: &CellsRef<'_>,
    c: usize,
    radii: &[f64],
    precision: &[f64],
    tolerance: f64,
    max_radius: f64,
) -> f64 {
    let k = view.dims;
    let corners = view.cell_corners(c);
    let Some(u) = corner_centroid(view, c) else {
        return 0.0;
    };
    let Some(w) = view.cell_weights(c, &u[..k]) else {
        return 0.0;
    };
    let (mut nearest, mut farthest, mut inverse_boundary) = (f64::INFINITY, 0.0f64, 0.0);
    for (row, &i) in corners.iter().enumerate() {
        let d = radii[i as usize];
        nearest = nearest.min(d);
        farthest = farthest.max(d);
        if w[row] > 0.0 {
            inverse_boundary += if d > 0.0 { w[row] / d } else { f64::INFINITY };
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
    mass_times_angle(sum * h / 3.0, view.corner_determinant(c))
}

fn mass_times_angle(mass: f64, determinant: f64) -> f64 {
    if determinant == 0.0 || !determinant.is_finite() {
        0.0
    } else {
        mass * determinant
    }
}

/// The cells worth splitting, best first, at most `count`: scored by width and corner
/// disagreement, or (given a density's precision) by [`uncertain_mass`].
fn choose_cells(
    view: &CellsRef<'_>,
    radii: &[f64],
    precision: Option<&[f64]>,
    tolerance: f64,
    max_radius: f64,
    count: usize,
) -> Vec<usize> {
    let mut scored: Vec<(f64, usize)> = (0..view.len())
        .into_par_iter()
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
                    let dot =
                        crate::lattice::dot(view.direction(i as usize), view.direction(j as usize));
                    min_dot = min_dot.min(dot);
                }
            }
            let angle = min_dot.clamp(-1.0, 1.0).acos();
            if angle * (mean + spread) <= tolerance {
                // Smaller than the tolerance at the boundary: nothing to gain.
                return None;
            }
            // The width of the cell times how much of the sampled radius its boundary may
            // cover: cells are split by size first (an undetected bump or dent can be
            // anywhere), and where the corners disagree the band of guessed verdicts is wider.
            // (Weighting by the corners' mean radius instead refines the bulges and leaves the
            // dents coarse: measured on the 6D star, twice the false positives.)
            let score = match precision {
                None => angle * (max_radius + 2.0 * spread),
                Some(p) => uncertain_mass(view, c, radii, p, tolerance, max_radius),
            };
            Some((score, c))
        })
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    scored.into_iter().take(count).map(|(_, c)| c).collect()
}

/// The new direction splitting cell `c`: its corner centroid, jittered like the lattice's own
/// hull jitter (a centroid can be co-spherical with its neighbours' on symmetric lattices),
/// so the refined hull is simplicial without moving old directions.
fn split_direction(view: &CellsRef<'_>, c: usize, n: usize) -> Option<Vec<f64>> {
    let centroid = corner_centroid(view, c)?;
    let mut u = centroid[..view.dims].to_vec();
    for (i, x) in u.iter_mut().enumerate() {
        *x += crate::cells::HULL_JITTER * crate::cells::jitter_value((n + c) as u64 * 8 + i as u64);
    }
    crate::lattice::normalise(&mut u);
    Some(u)
}

/// The boundary verdict's radius along `u` (the harmonic interpolation of the corners' first
/// boundary estimates): where a new direction's search starts.
fn predicted_boundary(view: &CellsRef<'_>, contents: &Contents, origin: bool, u: &[f64]) -> f64 {
    let d = contents.metadata.max_radius;
    let Ok(location) = view.locate(u) else {
        return d;
    };
    let rays = contents.rays.view();
    let mut inverse = 0.0;
    for j in 0..view.dims {
        let ray = rays.ray(location.corners[j] as usize);
        let b = match (origin, ray.first()) {
            (false, _) => 0.0,
            (true, None) => d,
            (true, Some(b)) => b.estimate(),
        };
        let w = location.weights[j];
        inverse += if b > 0.0 {
            w / b
        } else if w > 0.0 {
            f64::INFINITY
        } else {
            0.0
        };
    }
    if inverse > 0.0 {
        (1.0 / inverse).min(d)
    } else {
        d
    }
}

/// Plans the next step of refining `contents` with at most `budget` simulations left: the phase
/// transitions that need no simulation (a new round, the next phase, the cells to split) are
/// made here, so the step is what must be simulated next.
pub fn plan_step(
    contents: &Contents,
    params: &RefineParams,
    budget: usize,
) -> Result<Planned, RefineError> {
    let meta = &contents.metadata;
    let view = contents.cells.as_ref();
    let n = view.direction_count();
    let origin = origin_success(&contents.flags);
    if !origin {
        // The nominal execution fails: every boundary is at the origin and stays there.
        return Ok(Planned::Converged);
    }
    if budget == 0 {
        return Ok(Planned::BudgetSpent);
    }
    let precision = match &params.sigma {
        None => None,
        Some(sigma) => Some(density_precision(meta, sigma)?),
    };
    let history = meta.refinement.as_ref();
    let mut round = match history.and_then(|h| h.round.clone()) {
        Some(round) => round,
        None => {
            let tolerance = params.tolerance.unwrap_or(meta.epsilon / 2.0).max(1e-12);
            RoundState {
                number: history.map_or(0, |h| h.rounds.len() as u64) + 1,
                phase: Phase::Bisect,
                tolerance,
                sigma: params.sigma.as_ref().map(|s| {
                    (0..meta.error_axes.len())
                        .map(|i| s[i.min(s.len() - 1)])
                        .collect()
                }),
                record: RefinementRound {
                    round: history.map_or(0, |h| h.rounds.len() as u64) + 1,
                    simulations: 0,
                    directions_before: n as u64,
                    directions_added: 0,
                    directions_bisected: 0,
                    samples_filled: 0,
                    tolerance,
                    sigma: None,
                },
                searches: Vec::new(),
            }
        }
    };
    round.record.sigma = round.sigma.clone();
    let tolerance = round.tolerance;
    let step = |round: RoundState, mut probes: Vec<Probe>| {
        probes.truncate(budget);
        Ok(Planned::Step(Box::new(Step {
            generation: meta.generation,
            round,
            probes,
        })))
    };
    let rays = contents.rays.view();
    if round.phase == Phase::Bisect {
        let mut probes = Vec::new();
        for k in 0..n {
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
        if !probes.is_empty() {
            return step(round, probes);
        }
        // Every bracket is tight: choose the cells to split.
        let radii: Vec<f64> = (0..n)
            .map(|k| success_radius(origin, rays.ray(k), meta.max_radius))
            .collect();
        let count = ((n as f64 * params.growth).ceil() as usize).max(1);
        let chosen = choose_cells(
            &view,
            &radii,
            precision.as_deref(),
            tolerance,
            meta.max_radius,
            count,
        );
        round.searches = chosen
            .iter()
            .filter_map(|&c| split_direction(&view, c, n))
            .map(|u| {
                let guess = predicted_boundary(&view, contents, origin, &u);
                Search {
                    direction: u,
                    stage: SearchStage::Probe,
                    guess,
                    lo: 0.0,
                    hi: None,
                    step: 2.0 * tolerance,
                }
            })
            .collect();
        round.phase = if round.searches.is_empty() {
            Phase::Fill
        } else {
            Phase::Search
        };
    }
    if round.phase == Phase::Search {
        let probes: Vec<Probe> = round
            .searches
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                search_radius(s, meta.max_radius, tolerance).map(|r| Probe {
                    key: ProbeKey::Search { index: i as u32 },
                    point: scaled_point(&s.direction, r),
                })
            })
            .collect();
        // Every search done is applied by `apply_step` (which lands the new directions), so
        // a search phase always has probes.
        return step(round, probes);
    }
    // Phase::Fill: the unsimulated samples, nearest the origin first.
    let layout = contents.layout();
    let schedule = contents.schedule();
    let mut todo: Vec<(usize, usize)> = (0..n)
        .flat_map(|j| (1..=layout.steps).map(move |s| (j, s)))
        .filter(|&(j, s)| contents.flags[layout.index(j, s)] & StatusFlags::UNSIMULATED.0 != 0)
        .collect();
    todo.sort_by_key(|&(j, s)| (s, j));
    if todo.is_empty() {
        return Ok(if round.record.simulations == 0 {
            Planned::Converged
        } else {
            // Nothing to fill: the round ends with a step of no probes (it lands the record).
            Planned::Step(Box::new(Step {
                generation: meta.generation,
                round,
                probes: Vec::new(),
            }))
        });
    }
    let probes = todo
        .into_iter()
        .map(|(j, s)| Probe {
            key: ProbeKey::Sample {
                index: layout.index(j, s) as u64,
            },
            point: scaled_point(view.direction(j), schedule.radius(s)),
        })
        .collect();
    step(round, probes)
}

/// `radius * u`.
fn scaled_point(u: &[f64], radius: f64) -> Vec<f64> {
    u.iter().map(|x| radius * x).collect()
}

/// The radius search `s` probes next (`None` when it is done).
fn search_radius(s: &Search, max_radius: f64, tolerance: f64) -> Option<f64> {
    match s.stage {
        SearchStage::Probe => Some(s.guess),
        SearchStage::Out => Some((s.lo + s.step).min(max_radius)),
        SearchStage::In => Some((s.hi? - s.step).max(0.0)),
        SearchStage::Bisect => {
            let hi = s.hi?;
            (hi - s.lo > tolerance).then_some(0.5 * (s.lo + hi))
        }
        SearchStage::Done => None,
    }
}

/// Advances search `s` by the outcome `success` of its probe at `radius`.
fn advance_search(s: &mut Search, radius: f64, success: bool, max_radius: f64, tolerance: f64) {
    let done_or_bisect = |s: &mut Search| {
        s.stage = match s.hi {
            Some(hi) if hi - s.lo > tolerance => SearchStage::Bisect,
            _ => SearchStage::Done,
        };
    };
    match (s.stage, success) {
        (SearchStage::Probe, true) | (SearchStage::Out, true) => {
            if s.stage == SearchStage::Out {
                s.step *= 2.0;
            }
            s.lo = radius;
            s.stage = if radius >= max_radius {
                SearchStage::Done
            } else {
                SearchStage::Out
            };
        }
        (SearchStage::Probe, false) | (SearchStage::In, false) => {
            if s.stage == SearchStage::In {
                s.step *= 2.0;
            }
            s.hi = Some(radius);
            if radius <= 0.0 {
                s.lo = 0.0;
                done_or_bisect(s);
            } else {
                s.stage = SearchStage::In;
            }
        }
        (SearchStage::Out, false) => {
            s.hi = Some(radius);
            done_or_bisect(s);
        }
        (SearchStage::In, true) => {
            s.lo = radius;
            done_or_bisect(s);
        }
        (SearchStage::Bisect, true) => {
            s.lo = radius;
            done_or_bisect(s);
        }
        (SearchStage::Bisect, false) => {
            s.hi = Some(radius);
            done_or_bisect(s);
        }
        (SearchStage::Done, _) => {}
    }
    // Inward steps that reach the origin: the origin is known to succeed.
    if s.stage == SearchStage::In && s.hi.is_some_and(|hi| hi - s.step <= 0.0) {
        s.lo = 0.0;
        done_or_bisect(s);
    }
}

/// Applies the outcomes of `step` (one per probe, in order; `None` for a probe not simulated)
/// to `contents` and returns the next generation, and the round's record if the step ended it.
pub fn apply_step(
    contents: &Contents,
    step: &Step,
    outcomes: &[Option<Outcome>],
) -> Result<(Contents, Option<RefinementRound>), RefineError> {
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
    let mut next = contents.clone();
    let mut round = step.round.clone();
    let spent = outcomes.iter().filter(|o| o.is_some()).count() as u64;
    round.record.simulations = round.record.simulations.saturating_add(spent);
    let origin = origin_success(&contents.flags);
    let max_radius = meta.max_radius;
    let tolerance = round.tolerance;
    let mut finished = false;
    match round.phase {
        Phase::Bisect => {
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
                round.record.directions_bisected += 1;
            }
            next.rays = Rays::from_lists(lists);
        }
        Phase::Search => {
            for (probe, outcome) in step.probes.iter().zip(outcomes) {
                let (ProbeKey::Search { index }, Some(o)) = (probe.key, outcome) else {
                    continue;
                };
                let s = &mut round.searches[index as usize];
                if let Some(r) = search_radius(s, max_radius, tolerance) {
                    advance_search(s, r, o.success(), max_radius, tolerance);
                }
            }
            if round.searches.iter().all(|s| s.stage == SearchStage::Done) {
                land_searches(contents, &round.searches, &mut next)?;
                round.record.directions_added = round.searches.len() as u64;
                round.searches.clear();
                finished = true;
            }
        }
        Phase::Fill => {
            let layout = contents.layout();
            let schedule = contents.schedule();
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
                round.record.samples_filled += 1;
            }
            // Every ray that got new samples: its boundaries from every observation (the
            // searched brackets' ends and every simulated sample).
            let lists = (0..layout.directions).map(|j| {
                let ray = contents.rays.ray(j);
                if !touched[j] {
                    return ray.to_vec();
                }
                let ok = StatusFlags::succeeded;
                let mut observations: Vec<(f64, bool)> = Vec::new();
                for (index, b) in ray.iter().enumerate() {
                    let near = origin ^ (index % 2 == 1);
                    observations.push((b.inner, near));
                    observations.push((b.outer, !near));
                }
                for (s, i) in layout.ray(j).enumerate() {
                    if next.flags[i] & StatusFlags::UNSIMULATED.0 == 0 {
                        observations.push((schedule.radius(s + 1), ok(next.flags[i])));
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
            });
            next.rays = Rays::from_lists(lists.collect::<Vec<_>>());
            finished = true;
        }
    }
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
    let record = if finished {
        history.rounds.push(round.record.clone());
        history.round = None;
        Some(round.record.clone())
    } else {
        history.round = Some(round);
        None
    };
    next.metadata.refinement = Some(history);
    next.metadata.generation = next.metadata.generation.checked_add(1).ok_or_else(|| {
        RefineError::Mismatch(format!(
            "the database is at generation {}, the last one a file can have",
            meta.generation
        ))
    })?;
    next.metadata.samples = next.flags.len() as u64;
    next.metadata.hull_jitter = next.cells.jitter();
    Ok((next, record))
}

/// Appends the searched directions to `next`: the refined triangulation (old directions
/// first, unmoved), each new ray's boundary, its samples (success implied by the search,
/// outputs estimated by the previous generation's interpolation, the last known value beyond
/// its reach).
fn land_searches(
    contents: &Contents,
    searches: &[Search],
    next: &mut Contents,
) -> Result<(), RefineError> {
    let meta = &contents.metadata;
    let view = contents.cells.as_ref();
    let k = view.dims;
    let m = meta.output_axes.len();
    let mut coords = view.directions.to_vec();
    for s in searches {
        coords.extend_from_slice(&s.direction);
    }
    let set = DirectionSet::from_rows(k, meta.lattice, coords)?;
    next.cells = Cells::build_in_place(&set)?;
    let scales: Vec<f64> = meta
        .error_axes
        .iter()
        .map(|a| a.physical_per_lattice_unit)
        .collect();
    let previous = crate::predict::Predictor::from_contents(contents, &scales);
    let layout = contents.layout();
    let schedule = contents.schedule();
    let mut lists: Vec<Vec<Boundary>> = (0..layout.directions)
        .map(|j| contents.rays.ray(j).to_vec())
        .collect();
    let mut y = vec![0.0; m];
    for s in searches {
        lists.push(match s.hi {
            Some(hi) => vec![Boundary {
                inner: s.lo,
                outer: hi,
            }],
            None => Vec::new(),
        });
        let mut last = contents.outputs[..m].to_vec();
        for step in 1..=layout.steps {
            let r = schedule.radius(step);
            let mut f = StatusFlags::UNSIMULATED.0;
            if r <= s.lo {
                f |= StatusFlags::SUCCESS.0;
            }
            next.flags.push(f);
            let e: Vec<f64> = s
                .direction
                .iter()
                .zip(&scales)
                .map(|(x, sc)| r * x * sc)
                .collect();
            // An interpolation that cannot be stored leaves the previous step's in `last`.
            if previous.predict_into(&e, &mut y).is_ok() {
                let _ = crate::db::store_outputs(&y, &mut last);
            }
            next.outputs.extend_from_slice(&last);
        }
    }
    next.rays = Rays::from_lists(lists);
    Ok(())
}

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
        .map_err(|source| RefineError::Simulation { error, source })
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

/// What identifies the version of a file on disk (a rename gives a new inode).
fn stamp(path: &Path) -> Option<(u64, u64, i64, i64)> {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(path).ok()?;
    Some((m.ino(), m.len(), m.mtime(), m.mtime_nsec()))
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
    let mut seen = stamp(path);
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
        if stamp(path) != seen {
            return Err(RefineError::Mismatch(format!(
                "{} was replaced by another writer during the refinement; its generation is \
                 kept, this refinement's step is dropped",
                path.display()
            )));
        }
        crate::db::write_atomic(path, &next)?;
        seen = stamp(path);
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
