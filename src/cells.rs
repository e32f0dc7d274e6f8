//! Cells: the triangulation of a direction set into spherical simplices, and the walk that finds
//! which cell a direction falls in, with its barycentric weights (paper section 6: "search for
//! the K nearest lattice vectors that correspond to the corners ... to which e_x belongs").
//!
//! The convex hull of unit vectors that surround the origin is a closed simplicial polytope; the
//! ray from the origin through any direction leaves it through exactly one facet (or a shared
//! face of several, on a boundary). Each facet, with its K corner directions as the columns of a
//! matrix `A`, is a *cell*: `w = A^-1 u` are the unnormalised weights of `u`, all >= 0 exactly
//! when `u` lies in the cell's cone, and `w / sum(w)` are the barycentric weights used to
//! interpolate between the corners' rays.
//!
//! Locating is O(1) in practice: a cube-map *guide* (the 2K faces of the cube [-1, 1]^K, each
//! cut into a grid) maps any direction in O(K) to a cell close to it, and a visibility walk over
//! facet adjacency (step to the neighbour opposite the most negative weight) finishes in a few
//! K x K products. A brute-force search over all cells stays available as the reference and as
//! the fallback should a walk ever exceed its step budget.
//!
//! Degeneracy: the Lovisolo lattice has many co-hyperplanar directions, so the exact hull has
//! non-simplicial facets whose triangulation contains zero-volume simplices. Such sets are
//! therefore perturbed by a tiny deterministic jitter (see [`HULL_JITTER`]) before the hull is
//! built; the cells and all their matrices are then those of the perturbed directions, which the
//! `Cells` keep as *the* directions (every ray sampled later uses them), so the geometry is
//! exactly consistent and no zero-volume cell remains. Sets whose exact hull is fine are used
//! unchanged.

use std::collections::HashMap;

use rayon::prelude::*;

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
const JITTERED_MAX_CONDITION: f64 = 1e9;

/// A weight above `-WEIGHT_TOLERANCE` counts as non-negative: the direction is in the cell.
/// Directions exactly on a shared face give weights that are zero up to rounding.
pub const WEIGHT_TOLERANCE: f64 = 1e-12;

/// Why cells could not be built or a direction could not be located.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CellsError {
    /// Too few directions to surround the origin.
    #[error("{count} directions cannot be triangulated in {dims} dimensions: at least {} are needed", dims + 1)]
    TooFew {
        /// Directions given.
        count: usize,
        /// Dimension.
        dims: usize,
    },
    /// The convex hull library failed.
    #[error("convex hull failed: {0}")]
    Hull(String),
    /// The directions do not surround the origin (they lie in a closed half-space).
    #[error("the directions do not surround the origin (they lie in one half-space): cell {facet}, at distance {offset:e} from the origin, faces it")]
    NotSurrounding {
        /// The offending facet.
        facet: usize,
        /// Its distance from the origin.
        offset: f64,
    },
    /// A direction is not a corner of any cell (a duplicate or a point inside the hull).
    #[error("direction {index} is not a corner of any cell: duplicate directions?")]
    NotAVertex {
        /// The direction.
        index: usize,
    },
    /// A cell's corner matrix is singular.
    #[error("cell {cell} is degenerate (corner matrix determinant {det:e})")]
    Degenerate {
        /// The cell.
        cell: usize,
        /// The determinant of its corner matrix.
        det: f64,
    },
    /// The hull is not a closed triangulation (a ridge without exactly two cells).
    #[error("the triangulation is not closed: a ridge of cell {cell} is shared by {count} cells")]
    NotClosed {
        /// A cell with the bad ridge.
        cell: usize,
        /// How many cells share it.
        count: usize,
    },
    /// The query has the wrong number of coordinates.
    #[error("direction has {got} coordinates, the lattice has {expected}")]
    WrongDims {
        /// Lattice dimension.
        expected: usize,
        /// Coordinates given.
        got: usize,
    },
    /// The query contains NaN or infinity.
    #[error("direction contains a non-finite coordinate")]
    NonFinite,
    /// The query is the zero vector, which has no direction.
    #[error("the zero vector has no direction")]
    Zero,
}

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
    /// Unnormalised weights `w = A^-1 u`: `u = sum_k w_k c_k`. The conservative boundary
    /// `1 / sum(w_k / d_k)` of the paper needs these, not the normalised ones.
    pub raw_weights: [f64; MAX_DIMS],
    /// Barycentric weights `w / sum(w)`: non-negative, summing to one.
    pub weights: [f64; MAX_DIMS],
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
    /// The unnormalised weights as a slice of length K.
    pub fn raw_weights(&self) -> &[f64] {
        &self.raw_weights[..self.dims as usize]
    }
}

/// The triangulated lattice, owned. Every array is flat and fixed-width so that it can be
/// written to and mapped from the database file unchanged; [`CellsRef`] is the borrowed view the
/// queries run on.
#[derive(Debug, Clone, PartialEq)]
pub struct Cells {
    dims: usize,
    /// The jitter used (0 if none).
    jitter: f64,
    /// The directions the cells are built on (the lattice after [`HULL_JITTER`]), row-major.
    directions: Vec<f64>,
    /// `cells * K` corner direction indices.
    corners: Vec<u32>,
    /// `cells * K * K` inverse corner matrices, row-major: `w_i = sum_j inverse[i][j] u_j`.
    inverse: Vec<f64>,
    /// `cells * K`: the cell across the face opposite corner `j`.
    neighbours: Vec<u32>,
    /// For each direction, one cell that has it as a corner.
    start: Vec<u32>,
    /// Cube-map guide resolution (grid cells per face edge).
    guide_resolution: u32,
    /// `2K * resolution^(K-1)` cells, one per guide bucket (the cell containing its centre).
    guide: Vec<u32>,
}

impl Cells {
    /// An owned copy of borrowed cells (e.g. of a mapped database, to write a new generation
    /// of it), with the jitter it was built with.
    pub fn from_ref(cells: &CellsRef<'_>, jitter: f64) -> Cells {
        Cells {
            dims: cells.dims,
            jitter,
            directions: cells.directions.to_vec(),
            corners: cells.corners.to_vec(),
            inverse: cells.inverse.to_vec(),
            neighbours: cells.neighbours.to_vec(),
            start: cells.start.to_vec(),
            guide_resolution: cells.guide_resolution,
            guide: cells.guide.to_vec(),
        }
    }
}

/// Borrowed arrays of a triangulation: from a [`Cells`] or straight from a mapped file.
#[derive(Debug, Clone, Copy)]
pub struct CellsRef<'a> {
    /// Dimension K.
    pub dims: usize,
    /// Directions, row-major, `N * K`.
    pub directions: &'a [f64],
    /// Corner indices, `C * K`.
    pub corners: &'a [u32],
    /// Inverse corner matrices, `C * K * K`.
    pub inverse: &'a [f64],
    /// Neighbours opposite each corner, `C * K`.
    pub neighbours: &'a [u32],
    /// One cell per direction, `N`.
    pub start: &'a [u32],
    /// Guide grid resolution.
    pub guide_resolution: u32,
    /// Guide cells, `2K * resolution^(K-1)`.
    pub guide: &'a [u32],
}

/// Deterministic jitter: SplitMix64 on the coordinate index, mapped to [-1, 1].
pub(crate) fn jitter_value(index: u64) -> f64 {
    let mut z = index
        .wrapping_add(0x9E37_79B9_7F4A_7C15)
        .wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
}

/// Largest guide: buckets cost 4 bytes each, and a finer guide than ~4 buckets per cell only
/// saves a fraction of a walk step.
const MAX_GUIDE_BUCKETS: usize = 1 << 22;

/// Number of guide buckets for a resolution: `2K * resolution^(K-1)`.
pub fn guide_len(dims: usize, resolution: u32) -> usize {
    2 * dims * (resolution as usize).pow(dims as u32 - 1)
}

impl Cells {
    /// Triangulates `set`: exactly when its hull is simplicial and well conditioned, otherwise
    /// after the jitter described in the module documentation.
    pub fn build(set: &DirectionSet) -> Result<Cells, CellsError> {
        let dims = set.dims();
        let n = set.len();
        if n < dims + 1 {
            return Err(CellsError::TooFew { count: n, dims });
        }
        match Cells::triangulate(set, 0.0, EXACT_MAX_CONDITION) {
            Ok(cells) => Ok(cells),
            Err(CellsError::NotSurrounding { facet, offset }) => {
                Err(CellsError::NotSurrounding { facet, offset })
            }
            Err(_) => Cells::triangulate(set, HULL_JITTER, JITTERED_MAX_CONDITION),
        }
    }

    /// Triangulates a set whose directions must not move: a refined lattice, whose old
    /// directions carry simulated samples (jittering them again would drift them away from
    /// where they were simulated) and whose new ones were jittered when they were made. Accepts
    /// the conditioning a jittered hull has; fails instead of jittering.
    pub fn build_in_place(set: &DirectionSet) -> Result<Cells, CellsError> {
        let (dims, n) = (set.dims(), set.len());
        if n < dims + 1 {
            return Err(CellsError::TooFew { count: n, dims });
        }
        Cells::triangulate(set, 0.0, JITTERED_MAX_CONDITION)
    }

    /// One triangulation attempt with a given jitter; fails on any degenerate or
    /// ill-conditioned cell.
    fn triangulate(
        set: &DirectionSet,
        jitter: f64,
        max_condition: f64,
    ) -> Result<Cells, CellsError> {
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

        let inverse = invert_cells(dims, &directions, &corners, max_condition)?;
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

        let mut cells = Cells {
            dims,
            jitter,
            directions,
            corners,
            inverse,
            neighbours,
            start,
            guide_resolution: 0,
            guide: Vec::new(),
        };
        // Every facet must have the origin on its inner side, or some rays would leave through
        // no cell. Facet `y . x = 1` (y = column sums of A^-1): the rest of the hull is on the
        // origin's side iff each neighbour's far corner q has y . q = sum(A^-1 q) <= 1.
        let view = cells.as_ref();
        for cell in 0..count {
            let h = view.facet_offset(cell);
            let outward = (0..dims).any(|j| {
                let other = view.neighbours[cell * dims + j] as usize;
                let corners = view.cell_corners(cell);
                view.cell_corners(other)
                    .iter()
                    .find(|c| !corners.contains(c))
                    .is_some_and(|&q| {
                        view.raw_weight_sum(cell, view.direction(q as usize)) > 1.0 + 1e-9
                    })
            });
            if outward || h.is_nan() || h < 1e-9 {
                return Err(CellsError::NotSurrounding {
                    facet: cell,
                    offset: h,
                });
            }
        }
        let resolution = choose_guide_resolution(dims, count);
        cells.guide = build_guide(&cells.as_ref(), resolution);
        cells.guide_resolution = resolution;
        Ok(cells)
    }

    /// The jitter applied before the hull: 0 when the exact directions were triangulated.
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    /// The borrowed view every query runs on.
    pub fn as_ref(&self) -> CellsRef<'_> {
        CellsRef {
            dims: self.dims,
            directions: &self.directions,
            corners: &self.corners,
            inverse: &self.inverse,
            neighbours: &self.neighbours,
            start: &self.start,
            guide_resolution: self.guide_resolution,
            guide: &self.guide,
        }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.corners.len() / self.dims
    }

    /// Whether there are no cells (never true for a built triangulation).
    pub fn is_empty(&self) -> bool {
        self.corners.is_empty()
    }

    /// Dimension K.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// The directions the cells are built on (after jitter), row-major.
    pub fn directions(&self) -> &[f64] {
        &self.directions
    }

    /// Locates `u`; see [`CellsRef::locate`].
    pub fn locate(&self, u: &[f64]) -> Result<Location, CellsError> {
        self.as_ref().locate(u)
    }

    /// The covering radius in radians; see [`CellsRef::covering_radius_rad`].
    pub fn covering_radius_rad(&self) -> f64 {
        self.as_ref().covering_radius_rad()
    }
}

/// Runs qhull on the jittered directions and returns the facets' corner indices (`C * K`).
fn hull_facets(dims: usize, directions: &[f64]) -> Result<Vec<u32>, CellsError> {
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
            corners.push(index as u32);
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
/// cell whose 1-norm condition number exceeds `max_condition`.
fn invert_cells(
    dims: usize,
    directions: &[f64],
    corners: &[u32],
    max_condition: f64,
) -> Result<Vec<f64>, CellsError> {
    let k2 = dims * dims;
    let mut inverse = vec![0.0; corners.len() / dims * k2];
    inverse
        .par_chunks_exact_mut(k2)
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
            for i in 0..dims {
                for j in 0..dims {
                    out[i * dims + j] = inv[(i, j)];
                }
            }
            Ok(())
        })?;
    Ok(inverse)
}

/// The matrix 1-norm (largest absolute column sum).
fn norm_1(m: &nalgebra::DMatrix<f64>) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// The K x K matrix whose columns are the corner directions of a cell.
pub fn corner_matrix(dims: usize, directions: &[f64], corners: &[u32]) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(dims, dims, |i, j| {
        directions[corners[j] as usize * dims + i]
    })
}

/// Pairs up cells across their shared ridges (K-1 common corners).
fn facet_adjacency(dims: usize, corners: &[u32]) -> Result<Vec<u32>, CellsError> {
    let count = corners.len() / dims;
    let mut ridges: HashMap<[u32; MAX_DIMS], (u32, u8, u32)> =
        HashMap::with_capacity(count * dims / 2 + 1);
    let mut neighbours = vec![u32::MAX; corners.len()];
    for cell in 0..count {
        let cs = &corners[cell * dims..(cell + 1) * dims];
        for opposite in 0..dims {
            let mut key = [u32::MAX; MAX_DIMS];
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

/// The finest guide that stays within about four buckets per cell (and the global cap).
fn choose_guide_resolution(dims: usize, cells: usize) -> u32 {
    let budget = (4 * cells).clamp(64, MAX_GUIDE_BUCKETS);
    let mut resolution = 1u32;
    while resolution < 64 && guide_len(dims, resolution + 1) <= budget {
        resolution += 1;
    }
    resolution
}

/// The guide bucket of a direction: its cube face (largest |coordinate| and its sign) and the
/// grid cell of the other coordinates projected onto that face.
#[inline]
fn guide_bucket<const K: usize>(u: &[f64; K], resolution: u32) -> usize {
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
            let b = ((x * scale + 0.5 * g) as usize).min(resolution as usize - 1);
            index = index * resolution as usize + b;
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
fn build_guide(cells: &CellsRef<'_>, resolution: u32) -> Vec<u32> {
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
                let location = cells
                    .walk_from(&u, from)
                    .unwrap_or_else(|| cells.locate_brute(&u));
                *slot = location.cell;
                previous = Some(location.cell);
            }
        });
    guide
}

impl<'a> CellsRef<'a> {
    /// Checks the structural invariants that queries rely on: consistent lengths, indices in
    /// range, finite matrices, unit directions, start cells that hold their direction. O(C K^2).
    /// A triangulation read from a file passes this before it is used; the message says what
    /// is wrong.
    pub fn validate(&self) -> Result<(), String> {
        let k = self.dims;
        if !(lattice::MIN_DIMS..=MAX_DIMS).contains(&k) {
            return Err(format!("dimension {k} is not supported"));
        }
        let n = self.directions.len() / k;
        let c = self.corners.len() / k;
        if self.directions.len() != n * k || n < k + 1 {
            return Err(format!(
                "{} direction coordinates do not make {k}-vectors",
                self.directions.len()
            ));
        }
        if self.corners.len() != c * k || c == 0 {
            return Err(format!(
                "{} corner indices do not make cells of {k}",
                self.corners.len()
            ));
        }
        if self.inverse.len() != c * k * k {
            return Err(format!(
                "{} inverse entries for {c} cells (expected {})",
                self.inverse.len(),
                c * k * k
            ));
        }
        if self.neighbours.len() != c * k {
            return Err(format!(
                "{} neighbours for {c} cells (expected {})",
                self.neighbours.len(),
                c * k
            ));
        }
        if self.start.len() != n {
            return Err(format!(
                "{} start cells for {n} directions",
                self.start.len()
            ));
        }
        if self.guide_resolution == 0
            || self.guide_resolution > 64
            || self.guide.len() != guide_len(k, self.guide_resolution)
        {
            return Err(format!(
                "guide of {} buckets does not match resolution {}",
                self.guide.len(),
                self.guide_resolution
            ));
        }
        for (i, d) in self.directions.chunks_exact(k).enumerate() {
            let norm = lattice::dot(d, d).sqrt();
            if norm.is_nan() || (norm - 1.0).abs() >= 1e-9 {
                return Err(format!("direction {i} has norm {norm}, not 1"));
            }
        }
        if let Some(i) = self.corners.iter().position(|&x| x as usize >= n) {
            return Err(format!(
                "cell {} names direction {} of {n}",
                i / k,
                self.corners[i]
            ));
        }
        if let Some(i) = (0..self.neighbours.len()).find(|&i| {
            let x = self.neighbours[i] as usize;
            x >= c || x == i / k
        }) {
            return Err(format!(
                "cell {} has invalid neighbour {}",
                i / k,
                self.neighbours[i]
            ));
        }
        if let Some(i) = self.inverse.iter().position(|x| !x.is_finite()) {
            return Err(format!(
                "cell {} has a non-finite inverse matrix",
                i / (k * k)
            ));
        }
        for (i, &s) in self.start.iter().enumerate() {
            if s as usize >= c || !self.cell_corners(s as usize).contains(&(i as u32)) {
                return Err(format!("start cell {s} of direction {i} does not hold it"));
            }
        }
        if let Some(i) = self.guide.iter().position(|&x| x as usize >= c) {
            return Err(format!(
                "guide bucket {i} names cell {} of {c}",
                self.guide[i]
            ));
        }
        Ok(())
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.corners.len() / self.dims
    }

    /// Whether there are no cells.
    pub fn is_empty(&self) -> bool {
        self.corners.is_empty()
    }

    /// Number of directions.
    pub fn direction_count(&self) -> usize {
        self.directions.len() / self.dims
    }

    /// Direction `i`.
    pub fn direction(&self, i: usize) -> &'a [f64] {
        &self.directions[i * self.dims..(i + 1) * self.dims]
    }

    /// The corner indices of `cell`.
    pub fn cell_corners(&self, cell: usize) -> &'a [u32] {
        &self.corners[cell * self.dims..(cell + 1) * self.dims]
    }

    /// The direction closest to `u` (O(N K); for set-up, not for queries).
    pub fn nearest_direction(&self, u: &[f64]) -> usize {
        lattice::nearest_row(self.directions, self.dims, u)
    }

    /// Distance from the origin to the hyperplane through the cell's corners.
    ///
    /// The hyperplane is `y . x = 1` with `A^T y = 1`, so `y` is the column sums of `A^-1` and the
    /// distance is `1 / |y|`. The corners are unit vectors at angle `acos(distance)` from the
    /// plane's normal, which is the centre of the cell's circumscribed cap.
    pub fn facet_offset(&self, cell: usize) -> f64 {
        let k = self.dims;
        let inv = &self.inverse[cell * k * k..(cell + 1) * k * k];
        let mut norm2 = 0.0;
        for j in 0..k {
            let column: f64 = (0..k).map(|i| inv[i * k + j]).sum();
            norm2 += column * column;
        }
        1.0 / norm2.sqrt()
    }

    /// `sum_i (A^-1 v)_i` for the cell: 1 on the cell's facet hyperplane, below 1 on the
    /// origin's side.
    pub fn raw_weight_sum(&self, cell: usize, v: &[f64]) -> f64 {
        let k = self.dims;
        let inv = &self.inverse[cell * k * k..(cell + 1) * k * k];
        (0..k)
            .map(|i| lattice::dot(&inv[i * k..(i + 1) * k], v))
            .sum()
    }

    /// The covering radius: the largest angle from any direction on the sphere to its nearest
    /// lattice direction, in radians, computed exactly from the cells.
    ///
    /// The hull's facets are the spherical Delaunay triangulation of the directions: every
    /// cell's circumscribed cap is empty, so its centre is a vertex of the spherical Voronoi
    /// diagram, at angle `acos(facet_offset)` from its nearest directions (the corners). The
    /// farthest point from the set is such a Voronoi vertex, hence the maximum over cells.
    pub fn covering_radius_rad(&self) -> f64 {
        (0..self.len())
            .map(|c| self.facet_offset(c).clamp(-1.0, 1.0).acos())
            .fold(0.0, f64::max)
    }

    /// Checks a query direction: K finite coordinates, not all zero.
    #[inline]
    fn check(&self, u: &[f64]) -> Result<(), CellsError> {
        if u.len() != self.dims {
            return Err(CellsError::WrongDims {
                expected: self.dims,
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
    /// `u` need not be normalised (cones are scale invariant). Starts from the guide bucket's
    /// cell and walks; O(K^2) per step, a few steps. Falls back to [`Self::locate_brute`] in
    /// the (never observed) case that the walk exceeds its step budget, so the answer is always
    /// exact.
    pub fn locate(&self, u: &[f64]) -> Result<Location, CellsError> {
        self.check(u)?;
        let location = match self.dims {
            2 => self.locate_k::<2>(u),
            3 => self.locate_k::<3>(u),
            4 => self.locate_k::<4>(u),
            5 => self.locate_k::<5>(u),
            6 => self.locate_k::<6>(u),
            7 => self.locate_k::<7>(u),
            8 => self.locate_k::<8>(u),
            _ => None,
        };
        Ok(location.unwrap_or_else(|| self.locate_brute(u)))
    }

    fn locate_k<const K: usize>(&self, u: &[f64]) -> Option<Location> {
        let u: &[f64; K] = u.try_into().ok()?;
        let start = if self.guide.is_empty() {
            0
        } else {
            self.guide[guide_bucket(u, self.guide_resolution)]
        };
        self.walk_k::<K>(u, start)
    }

    /// The visibility walk from cell `from`: `None` if it exceeds its step budget. Exposed so
    /// tests can check the walk alone against brute force.
    pub fn walk_from(&self, u: &[f64], from: u32) -> Option<Location> {
        match self.dims {
            2 => self.walk_k::<2>(u.try_into().ok()?, from),
            3 => self.walk_k::<3>(u.try_into().ok()?, from),
            4 => self.walk_k::<4>(u.try_into().ok()?, from),
            5 => self.walk_k::<5>(u.try_into().ok()?, from),
            6 => self.walk_k::<6>(u.try_into().ok()?, from),
            7 => self.walk_k::<7>(u.try_into().ok()?, from),
            8 => self.walk_k::<8>(u.try_into().ok()?, from),
            _ => None,
        }
    }

    /// The walk with the dimension fixed at compile time, so the K x K product is unrolled.
    #[inline]
    fn walk_k<const K: usize>(&self, u: &[f64; K], from: u32) -> Option<Location> {
        let budget = self.len().min(512) + 16;
        let mut cell = from as usize;
        for steps in 0..budget {
            let inv = self.inverse.get(cell * K * K..(cell + 1) * K * K)?;
            let mut w = [0.0f64; K];
            for i in 0..K {
                let mut s = 0.0;
                for j in 0..K {
                    s += inv[i * K + j] * u[j];
                }
                w[i] = s;
            }
            let mut worst = 0;
            for i in 1..K {
                if w[i] < w[worst] {
                    worst = i;
                }
            }
            if w[worst] >= -WEIGHT_TOLERANCE {
                return Some(self.location(cell, &w, steps));
            }
            cell = self.neighbours[cell * K + worst] as usize;
        }
        None
    }

    /// Builds the returned value from the raw weights of the cell that contains the direction.
    #[inline]
    fn location(&self, cell: usize, w: &[f64], steps: usize) -> Location {
        let k = self.dims;
        let mut location = Location {
            cell: cell as u32,
            dims: k as u8,
            steps: steps.min(u16::MAX as usize) as u16,
            corners: [0; MAX_DIMS],
            raw_weights: [0.0; MAX_DIMS],
            weights: [0.0; MAX_DIMS],
        };
        let mut sum = 0.0;
        for (raw, wi) in location.raw_weights.iter_mut().zip(&w[..k]) {
            // Clamp the rounding-level negatives the tolerance let through.
            *raw = wi.max(0.0);
            sum += *raw;
        }
        location.corners[..k].copy_from_slice(&self.corners[cell * k..(cell + 1) * k]);
        for (out, raw) in location.weights.iter_mut().zip(&location.raw_weights[..k]) {
            *out = raw / sum;
        }
        location
    }

    /// The reference search: tests every cell and returns the one whose smallest weight is
    /// largest (the containing cell; on a shared face, one of the containing cells).
    /// O(C K^2); for tests, benchmarks and as the walk's fallback.
    pub fn locate_brute(&self, u: &[f64]) -> Location {
        let k = self.dims;
        let mut best_cell = 0;
        let mut best_min = f64::NEG_INFINITY;
        let mut w = [0.0f64; MAX_DIMS];
        let mut best_w = [0.0f64; MAX_DIMS];
        for cell in 0..self.len() {
            let inv = &self.inverse[cell * k * k..(cell + 1) * k * k];
            let mut min = f64::INFINITY;
            for i in 0..k {
                let s = lattice::dot(&inv[i * k..(i + 1) * k], u);
                w[i] = s;
                min = min.min(s);
                if min <= best_min {
                    break;
                }
            }
            if min > best_min {
                best_min = min;
                best_cell = cell;
                best_w = w;
            }
        }
        self.location(best_cell, &best_w[..k], 0)
    }
}
