//! The cube-map guide: for a grid on each face of the cube around the sphere, the cell holding
//! the grid cell's centre, where a walk starts.

use rayon::prelude::*;

use super::locate::{locate_brute, walk_from};
use super::CellsRef;
use crate::lattice;

/// Largest guide: 2 MB (buckets cost 4 bytes each). A refined 6D lattice of 7 000 directions
/// has about a million cells, and a guide sized by cells alone would be an eighth of its file
/// and miss the cache like the records do. Beyond the cap, walks start a step or so further
/// from their cell: about 1-2 % more instructions per prediction on refined 6D lattices, no
/// time measurable, for a file a megabyte or more smaller. Lattices of fewer cells, 6D/1004
/// among them, are below the cap.
const MAX_GUIDE_BUCKETS: usize = 1 << 19;

/// Guide buckets aimed at per cell (4 bytes each) while the guide stays small.
const BUCKETS_PER_CELL: usize = 8;

/// Guide buckets per cell beyond [`SMALL_GUIDE_BUCKETS`].
const BUCKETS_PER_CELL_LARGE: usize = 4;

/// Up to this many buckets (1 MB) a guide of [`BUCKETS_PER_CELL`] is kept; beyond, a guide of
/// [`BUCKETS_PER_CELL_LARGE`] (but not less than this). A finer guide starts walks nearer
/// their cell, but once it outgrows a core's cache its own reads miss like the records': on
/// the 6D/1004 lattice the coarser guide costs about 2 % more instructions per prediction and
/// no measurable time, for a file a fifth smaller. Small lattices (2D, 3D, 6D/98) are below
/// this size.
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
