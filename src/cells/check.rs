//! What a triangulation read from a file must satisfy before any query runs on it.
//!
//! The file stores cell records (normal, neighbours, corners), start cells and the guide; the
//! geometry they imply is recomputed here from the directions, never trusted:
//!
//! - structure: consistent lengths, every index in range, distinct corners, unit directions,
//!   start cells that hold their direction, guide entries that name cells;
//! - adjacency: the neighbour across the face opposite corner `j` shares exactly the other K-1
//!   corners and names this cell back (so the cells form a closed triangulation);
//! - the stored normals: each is its facet's (solved from the corners) to f32 rounding;
//! - geometry: every corner matrix is solvable with pivots within [`MAX_PIVOT_RATIO`] of each
//!   other, and the hull is locally convex: each neighbour's far corner lies on the origin's
//!   side of this cell's facet plane. A closed, locally convex polyhedral surface around the
//!   origin is a convex polytope, so every ray leaves it through exactly one cell and the walk
//!   finds it.
//!
//! Cost: one K x K elimination and K dot products per cell, on all cores from 2048 cells.

use rayon::prelude::*;

use super::{guide_len, CellsRef, MAX_CELLS, MAX_CELL_DIRECTIONS};
use crate::lattice::{self, MAX_DIMS, MIN_DIMS};

/// Largest ratio of the largest to the smallest elimination pivot of a corner matrix: a rough
/// condition number (built triangulations stay below about 1e5, see `HULL_JITTER`).
pub const MAX_PIVOT_RATIO: f64 = 1e9;

/// Slack of the local convexity test (`y . q <= 1 + CONVEXITY_SLACK`), as at build time.
const CONVEXITY_SLACK: f64 = 1e-9;

/// How far a stored f32 normal coordinate may be from the facet's, relative to the normal's
/// largest coordinate: f32 rounding is 6e-8.
const NORMAL_ROUNDING: f64 = 1e-6;

/// From how many cells the geometry is checked on all cores.
const PARALLEL_FROM_CELLS: usize = 2048;

/// Checks `cells` (see the module documentation); the message names the first problem found.
pub fn validate(cells: &CellsRef<'_>) -> Result<(), String> {
    structure(cells)?;
    // A few thousand cells are checked in less time than handing them to the thread pool takes.
    let first_problem = if cells.len() < PARALLEL_FROM_CELLS {
        (0..cells.len()).find_map(|cell| geometry(cells, cell).err())
    } else {
        (0..cells.len())
            .into_par_iter()
            .find_map_first(|cell| geometry(cells, cell).err())
    };
    match first_problem {
        Some(detail) => Err(detail),
        None => Ok(()),
    }
}

fn structure(cells: &CellsRef<'_>) -> Result<(), String> {
    let k = cells.dims;
    if !(MIN_DIMS..=MAX_DIMS).contains(&k) {
        return Err(format!("dimension {k} is not supported"));
    }
    let n = cells.directions.len() / k;
    let bytes = super::record_bytes(k);
    let c = cells.records.len() / bytes;
    if cells.directions.len() != n * k || n < k + 1 || n > MAX_CELL_DIRECTIONS {
        return Err(format!(
            "{} direction coordinates do not make between {} and {MAX_CELL_DIRECTIONS} {k}-vectors",
            cells.directions.len(),
            k + 1
        ));
    }
    if cells.records.len() != c * bytes || c == 0 || c > MAX_CELLS {
        return Err(format!(
            "{} bytes do not make between 1 and {MAX_CELLS} cell records of {bytes}",
            cells.records.len()
        ));
    }
    if cells.start.len() != n {
        return Err(format!(
            "{} start cells for {n} directions",
            cells.start.len()
        ));
    }
    if cells.guide_resolution == 0
        || cells.guide_resolution > 64
        || cells.guide.len() != guide_len(k, cells.guide_resolution)
    {
        return Err(format!(
            "guide of {} buckets does not match resolution {}",
            cells.guide.len(),
            cells.guide_resolution
        ));
    }
    for (i, d) in cells.directions.chunks_exact(k).enumerate() {
        let norm = lattice::dot(d, d).sqrt();
        if !norm.is_finite() || (norm - 1.0).abs() >= 1e-9 {
            return Err(format!("direction {i} has norm {norm}, not 1"));
        }
    }
    for cell in 0..c {
        let corners = cells.cell_corners(cell);
        for (a, &x) in corners.iter().enumerate() {
            if x as usize >= n {
                return Err(format!("cell {cell} names direction {x} of {n}"));
            }
            if corners[..a].contains(&x) {
                return Err(format!("cell {cell} names direction {x} twice"));
            }
        }
        if let Some(&x) = cells
            .cell_neighbours(cell)
            .iter()
            .find(|&&x| x as usize >= c || x as usize == cell)
        {
            return Err(format!("cell {cell} has invalid neighbour {x}"));
        }
    }
    for (i, &s) in cells.start.iter().enumerate() {
        if s as usize >= c || !cells.cell_corners(s as usize).contains(&(i as u16)) {
            return Err(format!("start cell {s} of direction {i} does not hold it"));
        }
    }
    if let Some(i) = cells.guide.iter().position(|&x| x as usize >= c) {
        return Err(format!(
            "guide bucket {i} names cell {} of {c}",
            cells.guide[i]
        ));
    }
    Ok(())
}

/// Adjacency and geometry of one cell (indices already checked).
fn geometry(cells: &CellsRef<'_>, cell: usize) -> Result<(), String> {
    match cells.dims {
        2 => geometry_k::<2>(cells, cell),
        3 => geometry_k::<3>(cells, cell),
        4 => geometry_k::<4>(cells, cell),
        5 => geometry_k::<5>(cells, cell),
        6 => geometry_k::<6>(cells, cell),
        7 => geometry_k::<7>(cells, cell),
        8 => geometry_k::<8>(cells, cell),
        k => Err(format!("dimension {k} is not supported")),
    }
}

/// The corners of `cell` as a fixed-size array.
#[inline(always)]
fn corners_k<const K: usize>(cells: &CellsRef<'_>, cell: usize) -> [u16; K] {
    let corners = cells.cell_corners(cell);
    std::array::from_fn(|j| corners[j])
}

/// Whether `x` is one of `set` (every element compared: no early exit to mispredict).
#[inline(always)]
fn holds<T: Copy + PartialEq>(set: &[T], x: T) -> bool {
    set.iter().fold(false, |found, &s| found | (s == x))
}

/// [`geometry`] for K dimensions: fixed-size corner sets that the compiler unrolls (this runs
/// for every cell at every open; most of an open's time).
fn geometry_k<const K: usize>(cells: &CellsRef<'_>, cell: usize) -> Result<(), String> {
    let own = corners_k::<K>(cells, cell);
    // The neighbours' records are scattered over the file: read them all first, so that their
    // cache misses overlap with each other and with the elimination below.
    let named = cells.cell_neighbours(cell);
    let neighbours: [u32; K] = std::array::from_fn(|j| named[j]);
    let all_theirs: [[u16; K]; K] =
        std::array::from_fn(|j| corners_k::<K>(cells, neighbours[j] as usize));
    let y = match super::locate::facet_normal_with_ratio(cells, cell) {
        Some((y, ratio)) if ratio <= MAX_PIVOT_RATIO => y,
        Some((_, ratio)) => {
            return Err(format!(
                "cell {cell} is degenerate (pivot ratio {ratio:e} above {MAX_PIVOT_RATIO:e})"
            ))
        }
        None => {
            return Err(format!(
                "cell {cell} is degenerate (singular corner matrix)"
            ))
        }
    };
    // The stored f32 normal is the facet's, to its rounding: it guides every walk.
    let stored = cells.stored_normal(cell);
    let scale = y[..K].iter().map(|v| v.abs()).fold(1.0f64, f64::max);
    for (j, (s, e)) in stored[..K].iter().zip(&y[..K]).enumerate() {
        let off = (*s as f64 - e).abs();
        if off.is_nan() || off > NORMAL_ROUNDING * scale {
            return Err(format!(
                "cell {cell}'s stored normal is not its facet's (coordinate {j}: {s} instead of {e})"
            ));
        }
    }
    for (j, (&other, theirs)) in neighbours.iter().zip(&all_theirs).enumerate() {
        let other = other as usize;
        // The shared face: every corner but j is the neighbour's too, and j is not.
        let mut shared = true;
        for (a, &c) in own.iter().enumerate() {
            shared &= holds(theirs, c) != (a == j);
        }
        if !shared {
            return Err(format!(
                "cells {cell} and {other} are named neighbours across corner {j} but do not share the face opposite it"
            ));
        }
        if !holds(&cells.cell_neighbours(other), cell as u32) {
            return Err(format!(
                "cell {other} does not name its neighbour {cell} back"
            ));
        }
        // The neighbour's far corner: its one corner that is not ours.
        let far = theirs
            .iter()
            .find(|&&c| !holds(&own, c))
            .copied()
            .unwrap_or(own[j]);
        let q = cells.direction(far as usize);
        let height = lattice::dot(&y[..K], q);
        if height.is_nan() || height > 1.0 + CONVEXITY_SLACK {
            return Err(format!(
                "the hull is not convex at cells {cell} and {other} (direction {far} lies {height} beyond the facet plane)"
            ));
        }
    }
    Ok(())
}
