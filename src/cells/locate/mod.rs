//! Query time: the cube-map guide, the greedy walk over facet normals, the exact visibility walk
//! that backs it, and the brute-force reference.
//!
//! A query costs a guide lookup (O(K)), K + 1 dot products per cell the greedy walk visits (its
//! normal and its neighbours'), and, at the last cell, the weights from the dual formula refined
//! to f64 precision (a few K x K products). Should the f32 normals have misled the walk (a
//! direction within rounding of a shared face), the exact walk continues from there: Gaussian
//! elimination with partial pivoting on each cell's corner directions, stepping to the
//! neighbour opposite the most negative weight. Everything is monomorphised per K (2..=8) and
//! on the stack: no allocation anywhere.

// The small dense algebra below indexes rows and columns by number, as the formulas do; with
// K a constant the loops unroll and the bounds checks vanish.
#![allow(clippy::needless_range_loop)]

/// Dispatches on the dimension to a function monomorphised for it.
macro_rules! by_dims {
    ($dims:expr, $f:ident ( $($arg:expr),* )) => {
        match $dims {
            2 => $f::<2>($($arg),*),
            3 => $f::<3>($($arg),*),
            4 => $f::<4>($($arg),*),
            5 => $f::<5>($($arg),*),
            6 => $f::<6>($($arg),*),
            7 => $f::<7>($($arg),*),
            8 => $f::<8>($($arg),*),
            _ => None,
        }
    };
}

mod group;
mod solve;
mod walk;

pub use group::{locate_group, GROUP};
pub(crate) use solve::{cell_weights, facet_normal, facet_normal_with_ratio};
pub(crate) use walk::location_from_weights;

use solve::weights_k;
use walk::{location, walk_k};

use super::guide::guide_bucket;
use super::{record_bytes, CellsError, CellsRef};
use crate::lattice::MAX_DIMS;

/// Where a direction falls: its cell, the cell's corners and the weights of the direction on them.
///
/// A plain value on the stack (no allocation), so that the prediction path can use it freely.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Location {
    /// The cell index.
    pub cell: u32,
    /// Number of meaningful entries in the arrays below (the dimension K).
    pub dims: u8,
    /// Walk steps taken (0 when the start cell already contained the direction); for statistics.
    pub steps: u16,
    /// The cell's corner direction indices.
    pub corners: [u32; MAX_DIMS],
    /// Barycentric weights `w / sum(w)` of the unnormalised weights `w = A^-1 u`
    /// (`u = sum_k w_k c_k`): non-negative, summing to one.
    pub weights: [f64; MAX_DIMS],
    /// `sum(w)`: the raw weights are `weights * weight_sum` (the conservative boundary
    /// `1 / sum(w_k / d_k)` of the paper needs those). Kept as one number rather than a second
    /// array so that a location stays small enough to be moved in registers.
    pub weight_sum: f64,
}

impl Location {
    /// The corner indices as a slice of length K.
    pub fn corners(&self) -> &[u32] {
        &self.corners[..self.dims as usize]
    }
    /// The barycentric weights as a slice of length K.
    pub fn weights(&self) -> &[f64] {
        &self.weights[..self.dims as usize]
    }
    /// The unnormalised weight of corner `j`: `weights[j] * weight_sum`.
    #[inline]
    pub fn raw_weight(&self, j: usize) -> f64 {
        self.weights[j] * self.weight_sum
    }
    /// `sum(w)` of the raw weights.
    pub fn raw_weight_sum(&self) -> f64 {
        self.weight_sum
    }
}

/// Checks a query direction: K finite coordinates, not all zero.
#[inline]
fn check(cells: &CellsRef<'_>, u: &[f64]) -> Result<(), CellsError> {
    if u.len() != cells.dims {
        return Err(CellsError::WrongDims {
            expected: cells.dims,
            got: u.len(),
        });
    }
    let mut norm2 = 0.0;
    for x in u {
        norm2 += x * x;
    }
    if !norm2.is_finite() {
        return Err(CellsError::NonFinite);
    }
    if norm2 == 0.0 {
        return Err(CellsError::Zero);
    }
    Ok(())
}

/// Finds the cell whose cone contains `u` and the weights of `u` on its corners.
///
/// `u` need not be normalised (cones are scale invariant). Starts from the guide bucket's cell
/// and walks. Falls back to [`locate_brute`] in the (never observed) case that the walk exceeds
/// its step budget, so the answer is always exact.
pub fn locate(cells: &CellsRef<'_>, u: &[f64]) -> Result<Location, CellsError> {
    check(cells, u)?;
    Ok(locate_checked(cells, u, None))
}

/// [`locate`] (from `hint`'s cell if given, cell 0 for a hint out of range) of a direction the
/// caller has already checked: K finite coordinates, not all zero. [`locate`] and
/// [`locate_near`] are [`check`] and this; the predictor checks every error as it scales it,
/// so its queries skip the second pass over the coordinates. A direction that breaks the
/// promise gets a wrong answer (never a panic).
pub(crate) fn locate_checked(cells: &CellsRef<'_>, u: &[f64], hint: Option<u32>) -> Location {
    let location = match hint {
        Some(hint) => {
            let from = if (hint as usize) < cells.len() {
                hint
            } else {
                0
            };
            walk_from(cells, u, from)
        }
        None => by_dims!(cells.dims, locate_k(cells, u)),
    };
    location.unwrap_or_else(|| locate_brute(cells, u))
}

/// [`locate`] from a nearby cell instead of the guide's.
pub fn locate_near(cells: &CellsRef<'_>, u: &[f64], hint: u32) -> Result<Location, CellsError> {
    check(cells, u)?;
    Ok(locate_checked(cells, u, Some(hint)))
}

fn locate_k<const K: usize>(cells: &CellsRef<'_>, u: &[f64]) -> Option<Location> {
    let u: &[f64; K] = u.try_into().ok()?;
    let start = cells
        .guide
        .get(guide_bucket(u, cells.guide_resolution))
        .copied()
        .unwrap_or(0);
    walk_k::<K>(cells, u, start)
}

/// The visibility walk from cell `from`: `None` if it exceeds its step budget.
pub fn walk_from(cells: &CellsRef<'_>, u: &[f64], from: u32) -> Option<Location> {
    fn walk<const K: usize>(cells: &CellsRef<'_>, u: &[f64], from: u32) -> Option<Location> {
        walk_k::<K>(cells, u.try_into().ok()?, from)
    }
    by_dims!(cells.dims, walk(cells, u, from))
}

/// Steps at most a walk takes before the brute-force fallback (never reached on a valid
/// triangulation: walks take one or two steps from the guide).
fn step_budget(cells: &CellsRef<'_>) -> usize {
    cells.len().min(512) + 16
}

/// The record of `cell`, its length known at compile time.
#[inline(always)]
fn record_k<'a, const K: usize>(cells: &CellsRef<'a>, cell: usize) -> Option<&'a [u8]> {
    // Two steps, so that the slice's length is the constant `9K` to the compiler and every
    // field read below needs no bounds check of its own.
    let bytes = record_bytes(K);
    cells.records.get(cell.checked_mul(bytes)?..)?.get(..bytes)
}

/// The reference search: every cell is solved; the one whose smallest weight is largest wins
/// (the containing cell; on a shared face, one of the containing cells). O(C K^3).
pub fn locate_brute(cells: &CellsRef<'_>, u: &[f64]) -> Location {
    fn brute<const K: usize>(cells: &CellsRef<'_>, u: &[f64]) -> Option<Location> {
        let u: &[f64; K] = u.try_into().ok()?;
        let mut best: Option<(f64, usize, [f64; K])> = None;
        for cell in 0..cells.len() {
            let Some(w) = weights_k::<K>(cells, cell, u) else {
                continue;
            };
            let min = w.iter().copied().fold(f64::INFINITY, f64::min);
            if best.is_none_or(|(m, _, _)| min > m) {
                best = Some((min, cell, w));
            }
        }
        let (_, cell, w) = best?;
        Some(location(cells, cell, &w, 0))
    }
    by_dims!(cells.dims, brute(cells, u)).unwrap_or_else(|| {
        // Only reachable for a dimension outside 2..=8 or a triangulation without one solvable
        // cell, which validation refuses: a harmless answer instead of a panic.
        let k = cells.dims.min(MAX_DIMS);
        let mut w = [0.0; MAX_DIMS];
        w[0] = 1.0;
        location(cells, 0, &w[..k], 0)
    })
}
