//! Several directions located together, their walks in lockstep so that their memory waits
//! overlap.

#![allow(clippy::needless_range_loop)]

use super::walk::{finish_k, objective32};
use super::{check, locate, locate_brute, record_k, step_budget, Location};
use crate::cells::guide::guide_bucket;
use crate::cells::{neighbour_of, CellsError, CellsRef};
use crate::lattice::MAX_DIMS;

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

/// The walks of one group, side by side.
struct Walks<const K: usize> {
    /// Each direction scaled into f32 range (the objective is scale invariant).
    u32s: [[f32; K]; GROUP],
    cell: [usize; GROUP],
    /// The objective at `cell`.
    here: [f32; GROUP],
    steps: [usize; GROUP],
    /// Walks started (their direction was valid and their start cell readable).
    active: [bool; GROUP],
}

/// [`locate_group`] for a dimension fixed at compile time; slots already holding an error are
/// skipped.
fn locate_group_k<const K: usize>(
    cells: &CellsRef<'_>,
    us: &[[f64; MAX_DIMS]],
    out: &mut [Result<Location, CellsError>],
) {
    let n = us.len();
    let mut walks = start_walks::<K>(cells, us, out);
    // One greedy step of every walk still going, until none is.
    let mut going = walks.active;
    while step_walks(cells, &mut walks, &mut going, n) {}
    for q in 0..n {
        if out[q].is_err() {
            continue;
        }
        let u: &[f64; K] = us[q][..K].try_into().expect("K <= MAX_DIMS");
        let found = if walks.active[q] {
            finish_k::<K>(cells, u, walks.cell[q], walks.steps[q])
        } else {
            None
        };
        out[q] = Ok(found.unwrap_or_else(|| locate_brute(cells, &u[..])));
    }
}

/// Each valid direction's walk at its guide bucket's cell.
#[inline(always)]
fn start_walks<const K: usize>(
    cells: &CellsRef<'_>,
    us: &[[f64; MAX_DIMS]],
    out: &[Result<Location, CellsError>],
) -> Walks<K> {
    let n = us.len();
    let mut walks = Walks {
        u32s: [[0.0f32; K]; GROUP],
        cell: [0usize; GROUP],
        here: [0.0f32; GROUP],
        steps: [0usize; GROUP],
        active: [false; GROUP],
    };
    for q in 0..n {
        if out[q].is_err() {
            continue;
        }
        let u: &[f64; K] = us[q][..K].try_into().expect("K <= MAX_DIMS");
        let largest = u.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        for i in 0..K {
            walks.u32s[q][i] = (u[i] / largest) as f32;
        }
        walks.cell[q] = cells
            .guide
            .get(guide_bucket(u, cells.guide_resolution))
            .map_or(0, |&c| c as usize);
        walks.active[q] = true;
    }
    for q in 0..n {
        if walks.active[q] {
            match record_k::<K>(cells, walks.cell[q]) {
                Some(record) => walks.here[q] = objective32(record, &walks.u32s[q]),
                None => walks.active[q] = false,
            }
        }
    }
    walks
}

/// One greedy step of every walk still `going`; whether any moved.
#[inline(always)]
fn step_walks<const K: usize>(
    cells: &CellsRef<'_>,
    walks: &mut Walks<K>,
    going: &mut [bool; GROUP],
    n: usize,
) -> bool {
    let budget = step_budget(cells);
    let mut any = false;
    for q in 0..n {
        if !going[q] {
            continue;
        }
        let Some(record) = record_k::<K>(cells, walks.cell[q]) else {
            going[q] = false;
            continue;
        };
        // Branch-free choice of the best neighbour: a mispredicted comparison would throw
        // away the other walks' reads already in flight.
        let mut best = (walks.here[q], K);
        for j in 0..K {
            let o = record_k::<K>(cells, neighbour_of(record, K, j) as usize)
                .map_or(f32::NEG_INFINITY, |theirs| {
                    objective32(theirs, &walks.u32s[q])
                });
            let better = o > best.0;
            best.0 = if better { o } else { best.0 };
            best.1 = if better { j } else { best.1 };
        }
        if best.1 == K || walks.steps[q] >= budget {
            going[q] = false;
        } else {
            walks.cell[q] = neighbour_of(record, K, best.1) as usize;
            walks.here[q] = best.0;
            walks.steps[q] += 1;
            any = true;
        }
    }
    any
}
