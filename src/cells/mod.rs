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
//! A cell is stored compactly, as one *record* of `9K` bytes ([`record_bytes`]): its facet's
//! scaled normal `y` in f32 (the plane `y . x = 1` through its corners), its K neighbours across
//! the faces opposite its corners (24 bits each) and its K corner indices (u16): 54 bytes in 6D,
//! in one place, so that a walk step reads one or two adjacent cache lines per cell it
//! looks at. The normal only guides the search; every weight a query uses is made exact against
//! the corners' f64 directions, and [`CellsRef::validate`] checks the stored normals against
//! the corners, the structure and the geometry they imply when a file is opened (see
//! [`check`]).
//!
//! Locating is O(1) in practice ([`locate`]): a cube-map *guide* (the 2K faces of the cube
//! [-1, 1]^K, each cut into a grid) maps any direction in O(K) to a cell close to it; the ray
//! through `u` leaves the hull through the facet that maximises `y . u`, a linear objective
//! over the vertices of the polar polytope, so a greedy walk to the best neighbour cannot stop
//! early (the simplex method's argument) and costs K dot products per step. The final cell's
//! weights come from the normals the walk already read (row `j` of `A^-1` is
//! `(y_f - y_g) / (1 - y_g . c_j)` for the neighbour `g` across corner `j`), refined to f64
//! precision against the exact corner directions. Should rounding leave any doubt, an exact
//! visibility walk (Gaussian elimination per cell) takes over; a brute-force search over all
//! cells stays available as the reference and the last fallback.
//!
//! Degeneracy: the Lovisolo lattice has many co-hyperplanar directions, so the exact hull has
//! non-simplicial facets whose triangulation contains zero-volume simplices. Such sets are
//! therefore perturbed by a tiny deterministic jitter (see [`HULL_JITTER`]) before the hull is
//! built (`hull.rs`); the cells are then those of the perturbed directions, which the `Cells`
//! keep as *the* directions (every ray sampled later uses them), so the geometry is exactly
//! consistent and no zero-volume cell remains. Sets whose exact hull is fine are used
//! unchanged.

pub mod check;
mod guide;
mod hull;
pub mod locate;
mod record;

pub use guide::guide_len;
pub use hull::{corner_matrix, jitter_value, HULL_JITTER};
pub use locate::{Location, GROUP};
pub(crate) use record::{corner_of, neighbour_of, normal_of, pack_records};
pub use record::{record_bytes, CellIndices, CornerIndices, NeighbourIndices, MAX_CELLS};

use crate::lattice::{self, DirectionSet, MAX_DIMS, MIN_DIMS};

/// A weight above `-WEIGHT_TOLERANCE` counts as non-negative: the direction is in the cell.
/// Directions exactly on a shared face give weights that are zero up to rounding.
pub const WEIGHT_TOLERANCE: f64 = 1e-12;

/// Most directions a triangulation may have: corner indices are 16 bits wide (the lattice
/// families stop at [`lattice::MAX_DIRECTIONS`]; refinement stops here).
pub const MAX_CELL_DIRECTIONS: usize = u16::MAX as usize;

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
    /// Too many directions for 16-bit corner indices.
    #[error("{count} directions are more than a triangulation holds ({MAX_CELL_DIRECTIONS})")]
    TooMany {
        /// Directions given.
        count: usize,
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
    /// Too many cells for 24-bit neighbour indices.
    #[error("the triangulation has {count} cells, more than a database holds ({MAX_CELLS})")]
    TooManyCells {
        /// Cells of the triangulation.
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
    /// `cells * record_bytes(K)`: each cell's record (see [`record_bytes`]).
    records: Vec<u8>,
    /// For each direction, one cell that has it as a corner.
    start: Vec<u32>,
    /// Cube-map guide resolution (grid cells per face edge).
    guide_resolution: u32,
    /// `2K * resolution^(K-1)` cells, one per guide bucket (the cell containing its centre).
    guide: Vec<u32>,
}

/// Borrowed arrays of a triangulation: from a [`Cells`] or straight from a mapped file.
#[derive(Debug, Clone, Copy)]
pub struct CellsRef<'a> {
    /// Dimension K.
    pub dims: usize,
    /// Directions, row-major, `N * K`.
    pub directions: &'a [f64],
    /// Cell records, `C * record_bytes(K)` bytes (see [`record_bytes`]).
    pub records: &'a [u8],
    /// One cell per direction, `N`.
    pub start: &'a [u32],
    /// Guide grid resolution.
    pub guide_resolution: u32,
    /// Guide cells, `2K * resolution^(K-1)`.
    pub guide: &'a [u32],
}

impl Cells {
    /// Triangulates `set`: exactly when its hull is simplicial and well conditioned, otherwise
    /// after the jitter described in the module documentation.
    pub fn build(set: &DirectionSet) -> Result<Cells, CellsError> {
        hull::build(set)
    }

    /// Triangulates a set whose directions must not move: a refined lattice, whose old
    /// directions carry simulated samples (jittering them again would drift them away from
    /// where they were simulated) and whose new ones were jittered when they were made. Accepts
    /// the conditioning a jittered hull has; fails instead of jittering.
    pub fn build_in_place(set: &DirectionSet) -> Result<Cells, CellsError> {
        hull::build_in_place(set)
    }

    /// Cells from a stored triangulation (directions, corners, neighbours, start cells), with
    /// freshly computed normals and guide; checked as a file's cells are ([`check`]).
    pub fn from_triangulation(
        dims: usize,
        jitter: f64,
        directions: Vec<f64>,
        corners: Vec<u16>,
        neighbours: Vec<u32>,
        start: Vec<u32>,
    ) -> Result<Cells, String> {
        let k = dims.clamp(MIN_DIMS, MAX_DIMS);
        if corners.len() / k > MAX_CELLS {
            return Err(CellsError::TooManyCells {
                count: corners.len() / k,
            }
            .to_string());
        }
        if dims != k || corners.len() % k != 0 || neighbours.len() != corners.len() {
            return Err(format!(
                "{} corner indices and {} neighbours do not make cells of {dims}",
                corners.len(),
                neighbours.len()
            ));
        }
        // Checked before packing: a record keeps 24 bits of each, and a larger index would
        // otherwise be cut to another cell's.
        let count = corners.len() / k;
        if let Some(n) = neighbours.iter().find(|&&n| n as usize >= count) {
            return Err(format!("neighbour index {n} of {count} cells"));
        }
        let cells = Cells::with_normals(dims, jitter, directions, &corners, &neighbours, start)
            .map_err(|cell| format!("cell {cell} is degenerate"))?;
        cells.as_ref().validate()?;
        Ok(cells.with_guide())
    }

    /// Packs a triangulation into records, with each facet's normal solved from its corners
    /// (the same elimination whichever way the cells came, so a rebuilt file is bit for bit
    /// the built one), and a placeholder guide. Fails with the first cell whose corner matrix
    /// is singular.
    pub(crate) fn with_normals(
        dims: usize,
        jitter: f64,
        directions: Vec<f64>,
        corners: &[u16],
        neighbours: &[u32],
        start: Vec<u32>,
    ) -> Result<Cells, usize> {
        let count = corners.len() / dims;
        // Normals are filled in below, once the corners can be read back from the records.
        let mut cells = Cells {
            dims,
            jitter,
            directions,
            records: pack_records(dims, corners, neighbours, &vec![0.0; corners.len()]),
            start,
            guide_resolution: 1,
            guide: vec![0; guide_len(dims, 1)],
        };
        let mut normals = vec![0.0f32; count * dims];
        for cell in 0..count {
            let y = cells.as_ref().facet_normal(cell).ok_or(cell)?;
            for (out, v) in normals[cell * dims..(cell + 1) * dims].iter_mut().zip(&y) {
                *out = *v as f32;
            }
        }
        cells.records = pack_records(dims, corners, neighbours, &normals);
        Ok(cells)
    }

    /// The cells with their guide built (see [`locate`]).
    pub(crate) fn with_guide(mut self) -> Cells {
        let resolution = guide::choose_guide_resolution(self.dims, self.len());
        self.guide = guide::build_guide(&self.as_ref(), resolution);
        self.guide_resolution = resolution;
        self
    }

    /// An owned copy of borrowed cells (e.g. of a mapped database, to write a new generation
    /// of it), with the jitter it was built with.
    pub fn from_ref(cells: &CellsRef<'_>, jitter: f64) -> Cells {
        Cells {
            dims: cells.dims,
            jitter,
            directions: cells.directions.to_vec(),
            records: cells.records.to_vec(),
            start: cells.start.to_vec(),
            guide_resolution: cells.guide_resolution,
            guide: cells.guide.to_vec(),
        }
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
            records: &self.records,
            start: &self.start,
            guide_resolution: self.guide_resolution,
            guide: &self.guide,
        }
    }

    /// Number of cells.
    pub fn len(&self) -> usize {
        self.records.len() / record_bytes(self.dims)
    }

    /// Whether there are no cells (never true for a built triangulation).
    pub fn is_empty(&self) -> bool {
        self.records.is_empty()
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

impl<'a> CellsRef<'a> {
    /// Number of cells.
    pub fn len(&self) -> usize {
        self.records.len() / record_bytes(self.dims)
    }

    /// Whether there are no cells.
    pub fn is_empty(&self) -> bool {
        self.records.len() < record_bytes(self.dims)
    }

    /// Number of directions.
    pub fn direction_count(&self) -> usize {
        self.directions.len() / self.dims
    }

    /// Direction `i`.
    #[inline]
    pub fn direction(&self, i: usize) -> &'a [f64] {
        &self.directions[i * self.dims..(i + 1) * self.dims]
    }

    /// The record of `cell` (see [`record_bytes`]).
    #[inline]
    fn record(&self, cell: usize) -> &'a [u8] {
        let bytes = record_bytes(self.dims);
        &self.records[cell * bytes..(cell + 1) * bytes]
    }

    /// The corner indices of `cell`.
    #[inline]
    pub fn cell_corners(&self, cell: usize) -> CornerIndices {
        let record = self.record(cell);
        CellIndices::collect(self.dims, |j| corner_of(record, self.dims, j))
    }

    /// The neighbours of `cell` (across the face opposite each corner).
    #[inline]
    pub fn cell_neighbours(&self, cell: usize) -> NeighbourIndices {
        let record = self.record(cell);
        CellIndices::collect(self.dims, |j| neighbour_of(record, self.dims, j))
    }

    /// The stored f32 scaled normal of `cell`'s facet (first K entries).
    #[inline]
    pub fn stored_normal(&self, cell: usize) -> [f32; MAX_DIMS] {
        let mut y = [0.0f32; MAX_DIMS];
        let record = self.record(cell);
        for (i, out) in y[..self.dims].iter_mut().enumerate() {
            *out = normal_of(record, i);
        }
        y
    }

    /// The direction closest to `u` (O(N K); for set-up, not for queries).
    pub fn nearest_direction(&self, u: &[f64]) -> usize {
        lattice::nearest_row(self.directions, self.dims, u)
    }

    /// The normal `y` of the cell's facet hyperplane `y . x = 1` (through its corners), `None`
    /// for a singular corner matrix. `y . v` is `sum(A^-1 v)`, the raw weight sum of `v` in this
    /// cell: 1 on the facet, below 1 on the origin's side.
    pub fn facet_normal(&self, cell: usize) -> Option<[f64; MAX_DIMS]> {
        locate::facet_normal(self, cell)
    }

    /// The raw weights `w = A^-1 v` of `v` in `cell` (first K entries), `None` for a singular
    /// corner matrix.
    pub fn cell_weights(&self, cell: usize, v: &[f64]) -> Option<[f64; MAX_DIMS]> {
        locate::cell_weights(self, cell, v)
    }

    /// `|det A|` of the cell's corner matrix: proportional to its solid angle for small cells.
    pub fn corner_determinant(&self, cell: usize) -> f64 {
        let corners = self.cell_corners(cell);
        corner_matrix(self.dims, self.directions, &corners)
            .determinant()
            .abs()
    }

    /// `sum_i (A^-1 v)_i` for the cell: 1 on the cell's facet hyperplane, below 1 on the
    /// origin's side.
    pub fn raw_weight_sum(&self, cell: usize, v: &[f64]) -> f64 {
        match self.facet_normal(cell) {
            Some(y) => lattice::dot(&y[..self.dims], v),
            None => f64::NAN,
        }
    }

    /// Distance from the origin to the hyperplane through the cell's corners: `1 / |y|` with
    /// `y` the [`Self::facet_normal`]. The corners are unit vectors at angle `acos(distance)`
    /// from the plane's normal, which is the centre of the cell's circumscribed cap.
    pub fn facet_offset(&self, cell: usize) -> f64 {
        match self.facet_normal(cell) {
            Some(y) => 1.0 / lattice::dot(&y[..self.dims], &y[..self.dims]).sqrt(),
            None => f64::NAN,
        }
    }

    /// The covering radius: the largest angle from any direction on the sphere to its nearest
    /// lattice direction, in radians, computed exactly from the cells.
    ///
    /// The hull's facets are the spherical Delaunay triangulation of the directions: every
    /// cell's circumscribed cap is empty, so its centre is a vertex of the spherical Voronoi
    /// diagram, at angle `acos(facet_offset)` from its nearest directions (the corners). The
    /// farthest point from the set is such a Voronoi vertex, hence the maximum over cells.
    pub fn covering_radius_rad(&self) -> f64 {
        use rayon::prelude::*;
        (0..self.len())
            .into_par_iter()
            .map(|c| self.facet_offset(c).clamp(-1.0, 1.0).acos())
            .reduce(|| 0.0, f64::max)
    }

    /// Checks the structural and geometric invariants that queries rely on; see [`check`].
    pub fn validate(&self) -> Result<(), String> {
        check::validate(self)
    }

    /// Finds the cell whose cone contains `u` and the weights of `u` on its corners; see
    /// [`locate`].
    pub fn locate(&self, u: &[f64]) -> Result<Location, CellsError> {
        locate::locate(self, u)
    }

    /// [`Self::locate`] of up to [`GROUP`] directions together (rows of `us`, first K
    /// coordinates), their walks interleaved so that their memory reads overlap; see
    /// [`locate::locate_group`]. Same answers, more of them per second.
    pub fn locate_group(&self, us: &[[f64; MAX_DIMS]], out: &mut [Result<Location, CellsError>]) {
        locate::locate_group(self, us, out)
    }

    /// [`Self::locate`] of a direction already checked (see [`locate::locate_checked`]).
    #[inline]
    pub(crate) fn locate_checked(&self, u: &[f64], hint: Option<u32>) -> Location {
        locate::locate_checked(self, u, hint)
    }

    /// [`Self::locate`] starting from a cell known to be close (the previous query's, along a
    /// ray or a batch sorted by direction): a query in the same cell costs one solve.
    pub fn locate_near(&self, u: &[f64], hint: u32) -> Result<Location, CellsError> {
        locate::locate_near(self, u, hint)
    }

    /// The visibility walk from cell `from`: `None` if it exceeds its step budget. Exposed so
    /// tests can check the walk alone against brute force.
    pub fn walk_from(&self, u: &[f64], from: u32) -> Option<Location> {
        locate::walk_from(self, u, from)
    }

    /// The location of a direction in `cell` given its raw weights `w = A^-1 u` there (first K
    /// entries, each at least `-WEIGHT_TOLERANCE`: the caller knows the cell contains it), the
    /// value [`Self::locate`] returns for that cell; `None` for a cell out of range. For
    /// callers that update weights along a line instead of searching again.
    pub fn location_from_weights(&self, cell: usize, w: &[f64]) -> Option<Location> {
        locate::location_from_weights(self, cell, w)
    }

    /// The reference search: tests every cell and returns the one whose smallest weight is
    /// largest (the containing cell; on a shared face, one of the containing cells). O(C K^3);
    /// for tests, benchmarks and as the walk's fallback.
    pub fn locate_brute(&self, u: &[f64]) -> Location {
        locate::locate_brute(self, u)
    }
}
