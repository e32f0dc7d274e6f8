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
//! Cost: one K x K elimination and K dot products per cell, on all cores.

use rayon::prelude::*;

use super::{guide_len, CellsRef, MAX_CELL_DIRECTIONS};
use crate::lattice::{self, MAX_DIMS, MIN_DIMS};

/// Largest ratio of the largest to the smallest elimination pivot of a corner matrix: a rough
/// condition number (built triangulations stay below about 1e5, see `HULL_JITTER`).
pub const MAX_PIVOT_RATIO: f64 = 1e9;

/// Slack of the local convexity test (`y . q <= 1 + CONVEXITY_SLACK`), as at build time.
const CONVEXITY_SLACK: f64 = 1e-9;

/// How far a stored f32 normal coordinate may be from the facet's, relative to the normal's
/// largest coordinate: f32 rounding is 6e-8.
const NORMAL_ROUNDING: f64 = 1e-6;

/// Checks `cells` (see the module documentation); the message names the first problem found.
pub fn validate(cells: &CellsRef<'_>) -> Result<(), String> {
    structure(cells)?;
    match (0..cells.len())
        .into_par_iter()
        .find_map_first(|cell| geometry(cells, cell).err())
    {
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
    let words = super::record_words(k);
    let c = cells.records.len() / words;
    if cells.directions.len() != n * k || n < k + 1 || n > MAX_CELL_DIRECTIONS {
        return Err(format!(
            "{} direction coordinates do not make between {} and {MAX_CELL_DIRECTIONS} {k}-vectors",
            cells.directions.len(),
            k + 1
        ));
    }
    if cells.records.len() != c * words || c == 0 {
        return Err(format!(
            "{} words do not make cell records of {words}",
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
    for (cell, record) in cells.records.chunks_exact(words).enumerate() {
        let corners = cells.cell_corners(cell);
        for (a, &x) in corners.iter().enumerate() {
            if x as usize >= n {
                return Err(format!("cell {cell} names direction {x} of {n}"));
            }
            if corners[..a].contains(&x) {
                return Err(format!("cell {cell} names direction {x} twice"));
            }
        }
        if k % 2 == 1 && record[words - 1] >> 16 != 0 {
            return Err(format!("cell {cell}'s record has a stray padding value"));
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
    let k = cells.dims;
    let own = cells.cell_corners(cell);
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
    let scale = y[..k].iter().map(|v| v.abs()).fold(1.0f64, f64::max);
    for (j, (s, e)) in stored[..k].iter().zip(&y[..k]).enumerate() {
        let off = (*s as f64 - e).abs();
        if off.is_nan() || off > NORMAL_ROUNDING * scale {
            return Err(format!(
                "cell {cell}'s stored normal is not its facet's (coordinate {j}: {s} instead of {e})"
            ));
        }
    }
    for j in 0..k {
        let other = cells.cell_neighbours(cell)[j] as usize;
        let theirs = cells.cell_corners(other);
        // The shared face: every corner but j, each in the neighbour too.
        let shared = own
            .iter()
            .enumerate()
            .filter(|&(a, _)| a != j)
            .all(|(_, c)| theirs.contains(c));
        if !shared || theirs.contains(&own[j]) {
            return Err(format!(
                "cells {cell} and {other} are named neighbours across corner {j} but do not share the face opposite it"
            ));
        }
        if !cells.cell_neighbours(other).contains(&(cell as u32)) {
            return Err(format!(
                "cell {other} does not name its neighbour {cell} back"
            ));
        }
        let far = theirs
            .iter()
            .find(|c| !own.contains(c))
            .copied()
            .unwrap_or(own[j]);
        let q = cells.direction(far as usize);
        let height = lattice::dot(&y[..k], q);
        if height.is_nan() || height > 1.0 + CONVEXITY_SLACK {
            return Err(format!(
                "the hull is not convex at cells {cell} and {other} (direction {far} lies {height} beyond the facet plane)"
            ));
        }
    }
    Ok(())
}
