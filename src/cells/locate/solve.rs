//! The small dense algebra of a cell: Gaussian elimination with partial pivoting on its corner
//! directions, its facet normal, and the weights from the stored normals refined to f64.

// The formulas index rows and columns by number; with K a constant the loops unroll and the
// bounds checks vanish.
#![allow(clippy::needless_range_loop)]

use wide::f64x2;

use super::record_k;
use crate::cells::{corner_of, normal_of, CellsRef};
use crate::lattice::MAX_DIMS;

/// Solves `M x = b` for a K x K matrix by Gaussian elimination with partial pivoting; `None` if
/// a pivot is zero (or not finite). Also returns the ratio of the largest to the smallest pivot,
/// a rough condition number (what validation bounds).
///
/// Every loop runs over the full width K (a constant), so the compiler unrolls and vectorises
/// them; the row update also rewrites the entries left of the pivot, which are never read again,
/// so every entry that is read sees the same operations in the same order as a textbook
/// elimination over the active block, and the answers are the same bits. Every cell check at
/// open and every final weight solve of a query runs this.
#[inline(always)]
fn eliminate<const K: usize>(mut m: [[f64; K]; K], mut b: [f64; K]) -> Option<([f64; K], f64)> {
    let (mut largest, mut smallest) = (0.0f64, f64::INFINITY);
    for col in 0..K {
        let mut pivot = col;
        for row in 0..K {
            if row > col && m[row][col].abs() > m[pivot][col].abs() {
                pivot = row;
            }
        }
        if pivot != col {
            m.swap(pivot, col);
            b.swap(pivot, col);
        }
        let p = m[col][col];
        if p == 0.0 || !p.is_finite() {
            return None;
        }
        largest = largest.max(p.abs());
        smallest = smallest.min(p.abs());
        let inv = 1.0 / p;
        let pivot_row = m[col];
        for row in 0..K {
            if row > col {
                let f = m[row][col] * inv;
                for (x, y) in m[row].iter_mut().zip(&pivot_row) {
                    *x -= f * y;
                }
                b[row] -= f * b[col];
            }
        }
    }
    let mut x = [0.0; K];
    for row in (0..K).rev() {
        let mut s = b[row];
        for c in 0..K {
            if c > row {
                s -= m[row][c] * x[c];
            }
        }
        x[row] = s / m[row][row];
    }
    Some((x, largest / smallest))
}

/// The raw weights `w = A^-1 u` of `u` in `cell` (columns of A: the corner directions).
#[inline(always)]
pub(super) fn weights_k<const K: usize>(
    cells: &CellsRef<'_>,
    cell: usize,
    u: &[f64; K],
) -> Option<[f64; K]> {
    let record = record_k::<K>(cells, cell)?;
    let mut m = [[0.0f64; K]; K];
    for j in 0..K {
        let c = corner_of(record, K, j);
        let d: &[f64; K] = cells
            .directions
            .get(c as usize * K..(c as usize + 1) * K)?
            .try_into()
            .ok()?;
        for i in 0..K {
            m[i][j] = d[i];
        }
    }
    eliminate(m, *u).map(|(w, _)| w)
}

pub(crate) fn cell_weights(
    cells: &CellsRef<'_>,
    cell: usize,
    v: &[f64],
) -> Option<[f64; MAX_DIMS]> {
    fn weights<const K: usize>(
        cells: &CellsRef<'_>,
        cell: usize,
        v: &[f64],
    ) -> Option<[f64; MAX_DIMS]> {
        let w = weights_k::<K>(cells, cell, v.try_into().ok()?)?;
        let mut out = [0.0; MAX_DIMS];
        out[..K].copy_from_slice(&w);
        Some(out)
    }
    by_dims!(cells.dims, weights(cells, cell, v))
}

/// The facet normal `y` with `A^T y = 1` (rows of `A^T`: the corner directions), and the
/// elimination's pivot ratio.
fn facet_normal_k<const K: usize>(
    cells: &CellsRef<'_>,
    cell: usize,
) -> Option<([f64; MAX_DIMS], f64)> {
    let record = record_k::<K>(cells, cell)?;
    let mut m = [[0.0f64; K]; K];
    for (j, row) in m.iter_mut().enumerate() {
        let c = corner_of(record, K, j) as usize;
        *row = cells.directions.get(c * K..(c + 1) * K)?.try_into().ok()?;
    }
    let (y, ratio) = eliminate(m, [1.0; K])?;
    let mut out = [0.0; MAX_DIMS];
    out[..K].copy_from_slice(&y);
    Some((out, ratio))
}

pub(crate) fn facet_normal(cells: &CellsRef<'_>, cell: usize) -> Option<[f64; MAX_DIMS]> {
    facet_normal_with_ratio(cells, cell).map(|(y, _)| y)
}

/// [`facet_normal`] and the pivot ratio of the corner matrix (see [`eliminate`]).
pub(crate) fn facet_normal_with_ratio(
    cells: &CellsRef<'_>,
    cell: usize,
) -> Option<([f64; MAX_DIMS], f64)> {
    by_dims!(cells.dims, facet_normal_k(cells, cell))
}

/// Refinement steps the dual weights may take to reach f64 precision (two suffice for any
/// cell whose neighbours are not nearly coplanar with it; beyond five, the exact solve).
const MAX_REFINEMENTS: usize = 5;

/// The raw weights of `u` in the cell of `record` whose neighbours' records are `theirs`, from
/// the normals: row `j` of `A^-1` is `(y_f - y_g) / (1 - y_g . c_j)` for the neighbour `g`
/// across corner `j` (both planes hold every corner but `c_j`), accurate to the f32 normals'
/// rounding; then iterative refinement against the exact f64 corner directions
/// (`w += B (u - A w)`), each step multiplying the error by about the f32 rounding. It stops
/// once the error estimated from the last two corrections (`d_i^2 / d_(i-1)`, the contraction
/// times the last correction) is below 1e-15 of the weights: after two steps in practice.
/// `None` if a denominator is not safely positive (a nearly flat pair of cells) or the
/// refinement does not converge in [`MAX_REFINEMENTS`]; the exact walk then decides. Measured
/// faster than an elimination with pivoting on the corners in 3D and 6D alike; one refinement
/// step is not enough (the f32 rows of adjacent cells' normals cancel: after one step the
/// weights are still 1e-9 off on the jittered 6D lattices).
#[inline(always)]
pub(super) fn dual_weights_k<const K: usize>(
    cells: &CellsRef<'_>,
    record: &[u8],
    theirs: &[&[u8]; K],
    u: &[f64; K],
) -> Option<[f64; K]> {
    // bt[i][j] = B[j][i]: the inner loops below then run over j, contiguous.
    let mut bt = [[0.0f64; K]; K];
    let mut dirs = [[0.0f64; K]; K];
    let mut yf = [0.0f64; K];
    for i in 0..K {
        yf[i] = normal_of(record, i) as f64;
    }
    // Gather first, then compute: the K heights and divisions are independent chains that
    // the processor overlaps only if no early exit sits between them.
    let mut yg = [[0.0f64; K]; K];
    for j in 0..K {
        let c = corner_of(record, K, j) as usize;
        dirs[j] = *<&[f64; K]>::try_from(cells.directions.get(c * K..(c + 1) * K)?).ok()?;
        for i in 0..K {
            yg[j][i] = normal_of(theirs[j], i) as f64;
        }
    }
    let mut denominators = [0.0f64; K];
    for j in 0..K {
        let mut height = 0.0;
        for i in 0..K {
            height += yg[j][i] * dirs[j][i];
        }
        denominators[j] = 1.0 - height;
    }
    if !denominators.iter().all(|&d| d > 1e-9) {
        return None;
    }
    for j in 0..K {
        let inverse = 1.0 / denominators[j];
        for i in 0..K {
            bt[i][j] = (yf[i] - yg[j][i]) * inverse;
        }
    }
    let mut w = [0.0f64; K];
    for i in 0..K {
        add_scaled(&mut w, u[i], &bt[i]);
    }
    // Sizes as 1-norms: cheaper than maxima (no NaN handling), as good for a stopping rule.
    let mut previous: f64 = w.iter().map(|x| x.abs()).sum();
    for _ in 0..MAX_REFINEMENTS {
        let mut r = *u;
        for j in 0..K {
            // `r - w x` as `r + (-w) x`: IEEE negation is exact and subtraction is the
            // addition of the negation, so these are the scalar `r[i] -= w[j] * x[i]` bits.
            add_scaled(&mut r, -w[j], &dirs[j]);
        }
        let mut d = [0.0f64; K];
        for i in 0..K {
            add_scaled(&mut d, r[i], &bt[i]);
        }
        let (mut largest, mut change) = (0.0f64, 0.0f64);
        for j in 0..K {
            w[j] += d[j];
            largest += w[j].abs();
            change += d[j].abs();
        }
        // The next error is about the contraction (change / previous) times this change.
        if change * change <= 1e-15 * largest * previous || change == 0.0 {
            return Some(w);
        }
        previous = change;
    }
    None
}

/// `y[i] += a * x[i]` for every `i`, two lanes at a time: each lane does the scalar loop's
/// multiply and add in the same order (no fused multiply-add), so the bits are the same. The
/// compiler leaves the scalar loop unvectorised at K = 6 (measured: scalar `mulsd`/`addsd` with
/// the operands reloaded from the stack), and these loops are most of the weights' cost.
#[inline(always)]
fn add_scaled<const K: usize>(y: &mut [f64; K], a: f64, x: &[f64; K]) {
    let a2 = f64x2::splat(a);
    let mut i = 0;
    while i + 1 < K {
        let sum = f64x2::from([y[i], y[i + 1]]) + a2 * f64x2::from([x[i], x[i + 1]]);
        [y[i], y[i + 1]] = sum.to_array();
        i += 2;
    }
    if i < K {
        y[i] += a * x[i];
    }
}
