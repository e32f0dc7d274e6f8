//! Building a triangulation (build time only): the convex hull of the directions by qhull, the
//! conditioning of every cell, facet adjacency, start cells and the guide.

use std::collections::HashMap;

use rayon::prelude::*;

use super::{Cells, CellsError, MAX_CELLS, MAX_CELL_DIRECTIONS};
use crate::lattice::{self, DirectionSet, MAX_DIMS};

/// Largest change (per coordinate, before re-normalising) made to a direction whose exact hull
/// is degenerate.
///
/// The hull of near-co-hyperplanar points contains slivers, cells whose corner matrix has a
/// condition number of about 1/jitter; their weights carry rounding errors of cond * 1e-16.
/// Measured on the 6D Lovisolo lattices (98 and 1004 directions): a jitter of 1e-6 leaves
/// singular cells (determinant 3e-15), 1e-4 a worst condition number of 4e6, 1e-3 one of 8e4
/// (median 7-10 in every case), while the covering radius moves by less than 1e-3 rad. A
/// direction moves by at most sqrt(K) * 1e-3 rad (2.5e-3 in 6D): at the paper's scale of 1 cm
/// per lattice unit and D = 12 cm, 0.3 mm at the far end of a ray. Physically invisible,
/// numerically comfortable. Sets whose exact hull is already simplicial and well conditioned
/// (circles, the icosahedron) are triangulated exactly, without jitter.
pub const HULL_JITTER: f64 = 1e-3;

/// Worst corner-matrix condition number (1-norm) accepted from an exact, unjittered hull;
/// beyond it the set counts as degenerate and is jittered.
const EXACT_MAX_CONDITION: f64 = 1e6;
/// Worst condition number accepted after jitter (about 1e5 is observed; see [`HULL_JITTER`]).
pub(crate) const JITTERED_MAX_CONDITION: f64 = 1e9;

/// Deterministic jitter: SplitMix64 on the coordinate index, mapped to [-1, 1].
pub fn jitter_value(index: u64) -> f64 {
    let mut z = index
        .wrapping_add(0x9E37_79B9_7F4A_7C15)
        .wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

pub(super) fn build(set: &DirectionSet) -> Result<Cells, CellsError> {
    check_count(set)?;
    match triangulate(set, 0.0, EXACT_MAX_CONDITION) {
        Ok(cells) => Ok(cells),
        // Jitter cannot help these.
        Err(e @ (CellsError::NotSurrounding { .. } | CellsError::TooManyCells { .. })) => Err(e),
        Err(_) => triangulate(set, HULL_JITTER, JITTERED_MAX_CONDITION),
    }
}

pub(super) fn build_in_place(set: &DirectionSet) -> Result<Cells, CellsError> {
    check_count(set)?;
    triangulate(set, 0.0, JITTERED_MAX_CONDITION)
}

fn check_count(set: &DirectionSet) -> Result<(), CellsError> {
    let (dims, n) = (set.dims(), set.len());
    if n < dims + 1 {
        return Err(CellsError::TooFew { count: n, dims });
    }
    if n > MAX_CELL_DIRECTIONS {
        return Err(CellsError::TooMany { count: n });
    }
    Ok(())
}

/// One triangulation attempt with a given jitter; fails on any degenerate or ill-conditioned
/// cell.
fn triangulate(set: &DirectionSet, jitter: f64, max_condition: f64) -> Result<Cells, CellsError> {
    let dims = set.dims();
    let n = set.len();
    let mut directions = set.coords().to_vec();
    if jitter > 0.0 {
        for (i, x) in directions.iter_mut().enumerate() {
            *x += jitter * jitter_value(i as u64);
        }
        for row in directions.chunks_exact_mut(dims) {
            lattice::normalise(row);
        }
    }

    let corners = hull_facets(dims, &directions)?;
    let count = corners.len() / dims;
    if count > MAX_CELLS {
        return Err(CellsError::TooManyCells { count });
    }
    // The facet normals (column sums of each inverse corner matrix) serve the checks below;
    // the stored ones are solved again as a file's are (`Cells::with_normals`).
    let normals = facet_normals_checked(dims, &directions, &corners, max_condition)?;
    let neighbours = facet_adjacency(dims, &corners)?;

    let mut start = vec![u32::MAX; n];
    for (cell, cs) in corners.chunks_exact(dims).enumerate() {
        for &c in cs {
            if start[c as usize] == u32::MAX {
                start[c as usize] = cell as u32;
            }
        }
    }
    if let Some(index) = start.iter().position(|&s| s == u32::MAX) {
        return Err(CellsError::NotAVertex { index });
    }
    // Every facet must have the origin on its inner side, or some rays would leave through no
    // cell: the rest of the hull is on the origin's side iff each neighbour's far corner q has
    // y . q <= 1.
    for cell in 0..count {
        let y = &normals[cell * dims..(cell + 1) * dims];
        let h = 1.0 / lattice::dot(y, y).sqrt();
        let own = &corners[cell * dims..(cell + 1) * dims];
        let outward = (0..dims).any(|j| {
            let other = neighbours[cell * dims + j] as usize;
            corners[other * dims..(other + 1) * dims]
                .iter()
                .find(|c| !own.contains(c))
                .is_some_and(|&q| {
                    let q = &directions[q as usize * dims..(q as usize + 1) * dims];
                    lattice::dot(y, q) > 1.0 + 1e-9
                })
        });
        if outward || h.is_nan() || h < 1e-9 {
            return Err(CellsError::NotSurrounding {
                facet: cell,
                offset: h,
            });
        }
    }

    let cells = Cells::with_normals(dims, jitter, directions, &corners, &neighbours, start)
        .map_err(|cell| CellsError::Degenerate { cell, det: 0.0 })?;
    Ok(cells.with_guide())
}

/// Runs qhull on the (jittered) directions and returns the facets' corner indices (`C * K`).
fn hull_facets(dims: usize, directions: &[f64]) -> Result<Vec<u16>, CellsError> {
    let points = directions.chunks_exact(dims).map(|p| p.to_vec());
    let qh = qhull::Qh::builder()
        .compute(true)
        .triangulate(true)
        .build_from_iter(points)
        .map_err(|e| CellsError::Hull(e.to_string()))?;
    let mut corners = Vec::with_capacity(qh.num_facets() * dims);
    for facet in qh.facets() {
        if facet.tricoplanar() {
            return Err(CellsError::Hull(
                "a non-simplicial facet was split (co-hyperplanar directions)".into(),
            ));
        }
        let vertices = facet
            .vertices()
            .ok_or_else(|| CellsError::Hull("a facet without vertices".into()))?;
        let before = corners.len();
        for v in vertices.iter() {
            let index = v
                .index(&qh)
                .ok_or_else(|| CellsError::Hull("a vertex that is not an input point".into()))?;
            corners.push(
                u16::try_from(index)
                    .map_err(|_| CellsError::Hull(format!("vertex index {index} overflows")))?,
            );
        }
        if corners.len() - before != dims {
            return Err(CellsError::Hull(format!(
                "a facet with {} corners in {dims} dimensions",
                corners.len() - before
            )));
        }
    }
    Ok(corners)
}

/// Inverts every cell's corner matrix (columns = corner directions), in parallel, refusing any
/// cell whose 1-norm condition number exceeds `max_condition`, and returns the facet normals
/// (column sums of the inverses), `C * K`.
fn facet_normals_checked(
    dims: usize,
    directions: &[f64],
    corners: &[u16],
    max_condition: f64,
) -> Result<Vec<f64>, CellsError> {
    let mut normals = vec![0.0; corners.len()];
    normals
        .par_chunks_exact_mut(dims)
        .zip(corners.par_chunks_exact(dims))
        .enumerate()
        .try_for_each(|(cell, (out, cs))| {
            let a = corner_matrix(dims, directions, cs);
            let lu = a.clone().lu();
            let det = lu.determinant();
            let inv = lu
                .try_inverse()
                .ok_or(CellsError::Degenerate { cell, det })?;
            let condition = norm_1(&a) * norm_1(&inv);
            if !(condition.is_finite() && condition <= max_condition) {
                return Err(CellsError::Degenerate { cell, det });
            }
            for (j, y) in out.iter_mut().enumerate() {
                *y = (0..dims).map(|i| inv[(i, j)]).sum();
            }
            Ok(())
        })?;
    Ok(normals)
}

/// The matrix 1-norm (largest absolute column sum).
fn norm_1(m: &nalgebra::DMatrix<f64>) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// The K x K matrix whose columns are the corner directions of a cell.
pub fn corner_matrix(dims: usize, directions: &[f64], corners: &[u16]) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(dims, dims, |i, j| {
        directions[corners[j] as usize * dims + i]
    })
}

/// Pairs up cells across their shared ridges (K-1 common corners).
fn facet_adjacency(dims: usize, corners: &[u16]) -> Result<Vec<u32>, CellsError> {
    let count = corners.len() / dims;
    let mut ridges: HashMap<[u16; MAX_DIMS], (u32, u8, u32)> =
        HashMap::with_capacity(count * dims / 2 + 1);
    let mut neighbours = vec![u32::MAX; corners.len()];
    for cell in 0..count {
        let cs = &corners[cell * dims..(cell + 1) * dims];
        for opposite in 0..dims {
            let mut key = [u16::MAX; MAX_DIMS];
            let mut n = 0;
            for (j, &c) in cs.iter().enumerate() {
                if j != opposite {
                    key[n] = c;
                    n += 1;
                }
            }
            key[..n].sort_unstable();
            let entry = ridges
                .entry(key)
                .or_insert((cell as u32, opposite as u8, 0));
            entry.2 += 1;
            if entry.2 == 2 {
                let (other, other_opposite, _) = *entry;
                neighbours[cell * dims + opposite] = other;
                neighbours[other as usize * dims + other_opposite as usize] = cell as u32;
            } else if entry.2 > 2 {
                return Err(CellsError::NotClosed {
                    cell,
                    count: entry.2 as usize,
                });
            }
        }
    }
    if let Some(i) = neighbours.iter().position(|&n| n == u32::MAX) {
        return Err(CellsError::NotClosed {
            cell: i / dims,
            count: 1,
        });
    }
    Ok(neighbours)
}
