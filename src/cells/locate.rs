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

use rayon::prelude::*;
use wide::f64x2;

use super::{
    corner_of, neighbour_of, normal_of, record_bytes, CellsError, CellsRef, WEIGHT_TOLERANCE,
};
use crate::lattice::{self, MAX_DIMS};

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

pub(super) fn cell_weights(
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

pub(super) fn facet_normal(cells: &CellsRef<'_>, cell: usize) -> Option<[f64; MAX_DIMS]> {
    facet_normal_with_ratio(cells, cell).map(|(y, _)| y)
}

/// [`facet_normal`] and the pivot ratio of the corner matrix (see [`eliminate`]).
pub(super) fn facet_normal_with_ratio(
    cells: &CellsRef<'_>,
    cell: usize,
) -> Option<([f64; MAX_DIMS], f64)> {
    by_dims!(cells.dims, facet_normal_k(cells, cell))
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

/// Refinement steps the dual weights may take to reach f64 precision (two suffice for any
/// cell whose neighbours are not nearly coplanar with it; beyond five, the exact solve).
const MAX_REFINEMENTS: usize = 5;

/// `y . u` in f32 for the normal `y` stored at the start of a record (the walk's objective; the
/// final weights are exact whatever its rounding).
#[inline(always)]
fn objective32<const K: usize>(record: &[u8], u: &[f32; K]) -> f32 {
    let mut s = 0.0f32;
    for i in 0..K {
        s += normal_of(record, i) * u[i];
    }
    s
}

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
fn dual_weights_k<const K: usize>(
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

/// The walk from cell `from`, with the dimension fixed at compile time so everything unrolls:
/// greedy over the f32 normals, exact weights at the end, the exact walk where those say the
/// cell does not contain `u`. `None` if it exceeds its step budget.
#[inline]
fn walk_k<const K: usize>(cells: &CellsRef<'_>, u: &[f64; K], from: u32) -> Option<Location> {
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

/// Most directions [`locate_group`] searches together: enough to keep several walks' memory
/// reads in flight at once, few enough that their state stays in registers and L1.
pub const GROUP: usize = 8;

/// Locates up to [`GROUP`] directions together (the first K coordinates of each row of `us`),
/// each starting from its guide bucket, with the same answers as [`locate`]. The walks advance
/// in lockstep, one step of each in turn: a 6D walk spends most of its time waiting for the
/// records of the next cells, and independent walks side by side let the processor wait for
/// all of them at once. Rows that fail [`locate`]'s checks get its error.
pub fn locate_group(
    cells: &CellsRef<'_>,
    us: &[[f64; MAX_DIMS]],
    out: &mut [Result<Location, CellsError>],
) {
    fn group<const K: usize>(
        cells: &CellsRef<'_>,
        us: &[[f64; MAX_DIMS]],
        out: &mut [Result<Location, CellsError>],
    ) -> Option<()> {
        locate_group_k::<K>(cells, us, out);
        Some(())
    }
    let n = us.len().min(out.len()).min(GROUP);
    for (u, slot) in us[..n].iter().zip(out.iter_mut()) {
        *slot = check(cells, &u[..cells.dims.min(MAX_DIMS)]).map(|()| EMPTY_LOCATION);
    }
    if by_dims!(cells.dims, group(cells, &us[..n], &mut out[..n])).is_none() {
        for (u, slot) in us[..n].iter().zip(out.iter_mut()) {
            if slot.is_ok() {
                *slot = locate(cells, &u[..cells.dims.min(MAX_DIMS)]);
            }
        }
    }
}

/// A placeholder for a slot the group search fills in.
const EMPTY_LOCATION: Location = Location {
    cell: 0,
    dims: 0,
    steps: 0,
    corners: [0; MAX_DIMS],
    weights: [0.0; MAX_DIMS],
    weight_sum: 0.0,
};

/// [`locate_group`] for a dimension fixed at compile time; slots already holding an error are
/// skipped.
fn locate_group_k<const K: usize>(
    cells: &CellsRef<'_>,
    us: &[[f64; MAX_DIMS]],
    out: &mut [Result<Location, CellsError>],
) {
    let n = us.len();
    let budget = step_budget(cells);
    let mut u32s = [[0.0f32; K]; GROUP];
    let mut cell = [0usize; GROUP];
    let mut here = [0.0f32; GROUP];
    let mut steps = [0usize; GROUP];
    let mut active = [false; GROUP];
    for q in 0..n {
        if out[q].is_err() {
            continue;
        }
        let u: &[f64; K] = us[q][..K].try_into().expect("K <= MAX_DIMS");
        let largest = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        for i in 0..K {
            u32s[q][i] = (u[i] / largest) as f32;
        }
        cell[q] = cells
            .guide
            .get(guide_bucket(u, cells.guide_resolution))
            .map_or(0, |&c| c as usize);
        active[q] = true;
    }
    for q in 0..n {
        if active[q] {
            match record_k::<K>(cells, cell[q]) {
                Some(record) => here[q] = objective32(record, &u32s[q]),
                None => active[q] = false,
            }
        }
    }
    // One greedy step of every walk still going, until none is.
    let mut going = active;
    loop {
        let mut any = false;
        for q in 0..n {
            if !going[q] {
                continue;
            }
            let Some(record) = record_k::<K>(cells, cell[q]) else {
                going[q] = false;
                continue;
            };
            // Branch-free choice of the best neighbour: a mispredicted comparison would throw
            // away the other walks' reads already in flight.
            let mut best = (here[q], K);
            for j in 0..K {
                let o = record_k::<K>(cells, neighbour_of(record, K, j) as usize)
                    .map_or(f32::NEG_INFINITY, |theirs| objective32(theirs, &u32s[q]));
                let better = o > best.0;
                best.0 = if better { o } else { best.0 };
                best.1 = if better { j } else { best.1 };
            }
            if best.1 == K || steps[q] >= budget {
                going[q] = false;
            } else {
                cell[q] = neighbour_of(record, K, best.1) as usize;
                here[q] = best.0;
                steps[q] += 1;
                any = true;
            }
        }
        if !any {
            break;
        }
    }
    for q in 0..n {
        if out[q].is_err() {
            continue;
        }
        let u: &[f64; K] = us[q][..K].try_into().expect("K <= MAX_DIMS");
        let found = if active[q] {
            finish_k::<K>(cells, u, cell[q], steps[q])
        } else {
            None
        };
        out[q] = Ok(found.unwrap_or_else(|| locate_brute(cells, &u[..])));
    }
}

/// The end of a greedy walk at `cell`: its exact weights from the normals, or the exact walk
/// from there where those say the cell does not contain `u`.
#[inline(always)]
fn finish_k<const K: usize>(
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
pub(super) fn location_from_weights(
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
fn location(cells: &CellsRef<'_>, cell: usize, w: &[f64], steps: usize) -> Location {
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

/// Largest guide: 2 MB (buckets cost 4 bytes each). A refined 6D lattice of 7 000 directions
/// has about a million cells: the former cap of 2^22 buckets gave its guide 12 MB, an eighth of
/// the file, and a guide that large misses the cache like the records do. Measured on a refined
/// 6D star of 536 k cells (2026-12-17): a cap of 2^20 and the 54-byte records together took the
/// file from 44.0 to 35.9 MB, and the walks that then started further away cost 2.5 % more
/// instructions per prediction (callgrind: 3 711 to 3 802). Halving it again (2^20 -> 2^19, a
/// 6D grid of 8 instead of 9 per face: 2.83 -> 1.57 MB) takes 1.26 MB off every 6D lattice of
/// more than 131 k cells: the refined grasps of 6 922 and 8 653 directions went from 69.3 to
/// 68.1 MB and 86.8 to 85.6 MB, for +1.2 % and +1.6 % instructions per prediction (3 484 ->
/// 3 525, 3 510 -> 3 567) and -0.3 % on the refined star (3 470 -> 3 459), no difference in
/// time the host could show (2026-12-17). Lattices of fewer cells, 6D/1004 among them, keep
/// their guides bit for bit.
const MAX_GUIDE_BUCKETS: usize = 1 << 19;

/// Guide buckets aimed at per cell (4 bytes each) while the guide stays small.
const BUCKETS_PER_CELL: usize = 8;

/// Guide buckets per cell beyond [`SMALL_GUIDE_BUCKETS`].
const BUCKETS_PER_CELL_LARGE: usize = 4;

/// Up to this many buckets (1 MB) a guide of [`BUCKETS_PER_CELL`] is kept; beyond, a guide of
/// [`BUCKETS_PER_CELL_LARGE`] (but not less than this). A finer guide starts walks nearer
/// their cell, but once it outgrows a core's cache its own reads miss like the records': on
/// the 6D/1004 star database, half the buckets (2 834 352 -> 807 k bytes, the file 9.74 ->
/// 7.71 MB) cost 2 % more instructions per prediction (3 615 -> 3 695) and no measurable time
/// (2026-12-16). Small lattices (2D, 3D, 6D/98) keep their guides bit for bit.
const SMALL_GUIDE_BUCKETS: usize = 1 << 18;

/// Number of guide buckets for a resolution: `2K * resolution^(K-1)`.
pub fn guide_len(dims: usize, resolution: u32) -> usize {
    2 * dims * (resolution as usize).pow(dims as u32 - 1)
}

/// The finest guide that stays within the bucket budget: [`BUCKETS_PER_CELL`] per cell for a
/// small guide, [`BUCKETS_PER_CELL_LARGE`] for a large one (see [`SMALL_GUIDE_BUCKETS`]), and
/// the cap.
pub(super) fn choose_guide_resolution(dims: usize, cells: usize) -> u32 {
    let small = BUCKETS_PER_CELL * cells;
    let budget = if small <= SMALL_GUIDE_BUCKETS {
        small
    } else {
        (BUCKETS_PER_CELL_LARGE * cells).max(SMALL_GUIDE_BUCKETS)
    };
    let budget = budget.clamp(64, MAX_GUIDE_BUCKETS);
    let mut resolution = 1u32;
    while resolution < 64 && guide_len(dims, resolution + 1) <= budget {
        resolution += 1;
    }
    resolution
}

/// The guide bucket of a direction: its cube face (largest |coordinate| and its sign) and the
/// grid cell of the other coordinates projected onto that face.
#[inline]
pub(crate) fn guide_bucket<const K: usize>(u: &[f64; K], resolution: u32) -> usize {
    let mut major = 0;
    let mut best = u[0].abs();
    for (i, x) in u.iter().enumerate().skip(1) {
        if x.abs() > best {
            best = x.abs();
            major = i;
        }
    }
    let face = 2 * major + usize::from(u[major] < 0.0);
    let g = resolution as f64;
    let scale = 0.5 * g / best;
    let mut index = face;
    for (i, x) in u.iter().enumerate() {
        if i != major {
            // (x / best + 1) / 2 * g, clamped to the grid (x / best is in [-1, 1]).
            // Through u32 (the grid is far smaller): Rust's saturating conversion to u32 is
            // shorter than to usize, and the walk starts from here on every query.
            let b = ((x * scale + 0.5 * g) as u32).min(resolution - 1);
            index = index * resolution as usize + b as usize;
        }
    }
    index
}

/// The unit direction at the centre of guide bucket `index` (inverse of [`guide_bucket`]).
fn guide_centre(dims: usize, resolution: u32, mut index: usize) -> Vec<f64> {
    let r = resolution as usize;
    let mut bins = vec![0usize; dims - 1];
    for b in bins.iter_mut().rev() {
        *b = index % r;
        index /= r;
    }
    let face = index;
    let (major, negative) = (face / 2, face % 2 == 1);
    let mut u = Vec::with_capacity(dims);
    let mut bin = bins.iter();
    for i in 0..dims {
        if i == major {
            u.push(if negative { -1.0 } else { 1.0 });
        } else {
            let b = *bin.next().expect("one bin per minor coordinate");
            u.push(-1.0 + (2 * b + 1) as f64 / resolution as f64);
        }
    }
    lattice::normalise(&mut u);
    u
}

/// For every guide bucket, the cell containing its centre. Buckets of one cube face are walked
/// in order, each walk starting from the previous bucket's cell, so building costs a few walk
/// steps per bucket; the faces run in parallel.
pub(super) fn build_guide(cells: &CellsRef<'_>, resolution: u32) -> Vec<u32> {
    let dims = cells.dims;
    let per_face = guide_len(dims, resolution) / (2 * dims);
    let mut guide = vec![0u32; per_face * 2 * dims];
    guide
        .par_chunks_mut(per_face)
        .enumerate()
        .for_each(|(face, out)| {
            let mut previous: Option<u32> = None;
            for (i, slot) in out.iter_mut().enumerate() {
                let u = guide_centre(dims, resolution, face * per_face + i);
                let from = previous.unwrap_or_else(|| cells.start[cells.nearest_direction(&u)]);
                let location =
                    walk_from(cells, &u, from).unwrap_or_else(|| locate_brute(cells, &u));
                *slot = location.cell;
                previous = Some(location.cell);
            }
        });
    guide
}
