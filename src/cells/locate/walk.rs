//! The walks: greedy over the cells' f32 normals with the exact weights at its end, and the
//! exact visibility walk behind it; what a search returns.

#![allow(clippy::needless_range_loop)]

use super::solve::{dual_weights_k, weights_k};
use super::{record_k, step_budget, Location};
use crate::cells::{corner_of, neighbour_of, normal_of, CellsRef, WEIGHT_TOLERANCE};
use crate::lattice::MAX_DIMS;

/// `y . u` in f32 for the normal `y` stored at the start of a record (the walk's objective; the
/// final weights are exact whatever its rounding).
#[inline(always)]
pub(super) fn objective32<const K: usize>(record: &[u8], u: &[f32; K]) -> f32 {
    let mut s = 0.0f32;
    for i in 0..K {
        s += normal_of(record, i) * u[i];
    }
    s
}

/// The walk from cell `from`, with the dimension fixed at compile time so everything unrolls:
/// greedy over the f32 normals, exact weights at the end, the exact walk where those say the
/// cell does not contain `u`. `None` if it exceeds its step budget.
#[inline]
pub(super) fn walk_k<const K: usize>(
    cells: &CellsRef<'_>,
    u: &[f64; K],
    from: u32,
) -> Option<Location> {
    let budget = step_budget(cells);
    // The objective is scale invariant: bring u to f32 range first.
    let largest = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
    let mut u32s = [0.0f32; K];
    for i in 0..K {
        u32s[i] = (u[i] / largest) as f32;
    }
    let mut cell = from as usize;
    let mut record = record_k::<K>(cells, cell)?;
    let mut here = objective32(record, &u32s);
    let mut steps = 0;
    loop {
        let mut theirs: [&[u8]; K] = [&[]; K];
        let mut best = (here, usize::MAX);
        for j in 0..K {
            theirs[j] = record_k::<K>(cells, neighbour_of(record, K, j) as usize)?;
            let o = objective32(theirs[j], &u32s);
            if o > best.0 {
                best = (o, j);
            }
        }
        if best.1 == usize::MAX || steps >= budget {
            if let Some(w) = dual_weights_k::<K>(cells, record, &theirs, u) {
                if w.iter().all(|&x| x >= -WEIGHT_TOLERANCE) {
                    return Some(location_k::<K>(record, cell, &w, steps));
                }
            }
            return exact_walk_k::<K>(cells, u, cell as u32, steps);
        }
        cell = neighbour_of(record, K, best.1) as usize;
        (here, record) = (best.0, theirs[best.1]);
        steps += 1;
    }
}

/// The end of a greedy walk at `cell`: its exact weights from the normals, or the exact walk
/// from there where those say the cell does not contain `u`.
#[inline(always)]
pub(super) fn finish_k<const K: usize>(
    cells: &CellsRef<'_>,
    u: &[f64; K],
    cell: usize,
    steps: usize,
) -> Option<Location> {
    let record = record_k::<K>(cells, cell)?;
    let mut theirs: [&[u8]; K] = [&[]; K];
    for j in 0..K {
        theirs[j] = record_k::<K>(cells, neighbour_of(record, K, j) as usize)?;
    }
    if let Some(w) = dual_weights_k::<K>(cells, record, &theirs, u) {
        if w.iter().all(|&x| x >= -WEIGHT_TOLERANCE) {
            return Some(location_k::<K>(record, cell, &w, steps));
        }
    }
    exact_walk_k::<K>(cells, u, cell as u32, steps)
}

/// The exact visibility walk from cell `from`: Gaussian elimination in every cell visited,
/// stepping to the neighbour opposite the most negative weight. `steps` already taken count
/// against the budget.
#[inline(never)]
fn exact_walk_k<const K: usize>(
    cells: &CellsRef<'_>,
    u: &[f64; K],
    from: u32,
    steps: usize,
) -> Option<Location> {
    let budget = step_budget(cells);
    let mut cell = from as usize;
    for steps in steps..budget {
        let w = weights_k::<K>(cells, cell, u)?;
        let mut worst = 0;
        for i in 1..K {
            if w[i] < w[worst] {
                worst = i;
            }
        }
        if w[worst] >= -WEIGHT_TOLERANCE {
            return Some(location(cells, cell, &w, steps));
        }
        cell = neighbour_of(record_k::<K>(cells, cell)?, K, worst) as usize;
    }
    None
}

/// [`location`] with the dimension fixed at compile time and the cell's record at hand.
#[inline(always)]
fn location_k<const K: usize>(record: &[u8], cell: usize, w: &[f64; K], steps: usize) -> Location {
    let mut corners = [0u32; MAX_DIMS];
    for j in 0..K {
        corners[j] = corner_of(record, K, j) as u32;
    }
    assemble(cell, corners, w, steps)
}

/// [`location`] for a caller outside this module (no walk: `steps` is 0); `None` for a cell
/// out of range. Missing weights count as 0.
pub(crate) fn location_from_weights(
    cells: &CellsRef<'_>,
    cell: usize,
    w: &[f64],
) -> Option<Location> {
    /// With K known at compile time: the record's corners and the normalisation unroll (a
    /// line's evaluations in one cell, the directional estimator's, are mostly this).
    fn fixed<const K: usize>(cells: &CellsRef<'_>, cell: usize, w: &[f64]) -> Option<Location> {
        let record = record_k::<K>(cells, cell)?;
        let mut padded = [0.0; K];
        let n = w.len().min(K);
        padded[..n].copy_from_slice(&w[..n]);
        Some(location_k::<K>(record, cell, &padded, 0))
    }
    if cell >= cells.len() {
        return None;
    }
    by_dims!(cells.dims, fixed(cells, cell, w))
}

/// Builds the returned value from the raw weights of the cell that contains the direction.
#[inline(always)]
pub(super) fn location(cells: &CellsRef<'_>, cell: usize, w: &[f64], steps: usize) -> Location {
    let mut corners = [0u32; MAX_DIMS];
    for (out, &c) in corners.iter_mut().zip(cells.cell_corners(cell).iter()) {
        *out = c as u32;
    }
    assemble(cell, corners, &w[..cells.dims], steps)
}

/// The value a search returns: the cell, its corners, and the raw weights `w` (one per corner)
/// clamped at 0 (the rounding-level negatives the tolerance let through) and normalised.
#[inline(always)]
fn assemble(cell: usize, corners: [u32; MAX_DIMS], w: &[f64], steps: usize) -> Location {
    let k = w.len();
    let mut location = Location {
        cell: cell as u32,
        dims: k as u8,
        steps: steps.min(u16::MAX as usize) as u16,
        corners,
        weights: [0.0; MAX_DIMS],
        weight_sum: 0.0,
    };
    let mut raw = [0.0f64; MAX_DIMS];
    let mut sum = 0.0;
    for (raw, wi) in raw.iter_mut().zip(w) {
        *raw = wi.max(0.0);
        sum += *raw;
    }
    let inverse = 1.0 / sum;
    for (out, raw) in location.weights.iter_mut().zip(&raw[..k]) {
        *out = raw * inverse;
    }
    location.weight_sum = sum;
    location
}
