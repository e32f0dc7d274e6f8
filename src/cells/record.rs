//! A cell's record: its facet normal (f32), its neighbours (24 bits) and its corners (u16),
//! packed back to back and read with unaligned little-endian loads.

use crate::lattice::MAX_DIMS;

/// Most cells a triangulation may have: neighbour indices are 24 bits wide in a record. A 6D
/// triangulation of [`MAX_CELL_DIRECTIONS`] directions has about 10 M cells; in 7D and 8D the
/// limit is reached first (refinement and the hull then stop with [`CellsError::TooManyCells`]).
pub const MAX_CELLS: usize = 1 << 24;

/// Bytes in a cell's record in K dimensions (formats 4 and 5): the facet normal (K f32, little
/// endian), the neighbours (K u24) and the corners (K u16): `9K`, 54 bytes in 6D, 27 in 3D.
/// Records are packed back to back with no padding, so a record need not be aligned: every
/// field is read with an unaligned little-endian load.
pub const fn record_bytes(dims: usize) -> usize {
    9 * dims
}

/// Where neighbour `j` starts in a record in K dimensions: after the K f32 normal coordinates.
const fn neighbour_at(dims: usize, j: usize) -> usize {
    4 * dims + 3 * j
}

/// Where corner `j` starts in a record in K dimensions: after the normal and the neighbours.
const fn corner_at(dims: usize, j: usize) -> usize {
    7 * dims + 2 * j
}

/// Coordinate `i` of the f32 facet normal stored in a record.
#[inline(always)]
pub(crate) fn normal_of(record: &[u8], i: usize) -> f32 {
    f32::from_le_bytes(four(record, 4 * i))
}

/// Neighbour `j` of a record in K dimensions (across the face opposite corner `j`).
#[inline(always)]
pub(crate) fn neighbour_of(record: &[u8], dims: usize, j: usize) -> u32 {
    // Four bytes read and the top one masked: one load instead of three. The fourth byte is
    // the next neighbour's or the first corner's, inside the record for every j.
    u32::from_le_bytes(four(record, neighbour_at(dims, j))) & 0x00FF_FFFF
}

/// Corner `j` of a record in K dimensions.
#[inline(always)]
pub(crate) fn corner_of(record: &[u8], dims: usize, j: usize) -> u16 {
    let o = corner_at(dims, j);
    let mut two = [0u8; 2];
    two.copy_from_slice(&record[o..o + 2]);
    u16::from_le_bytes(two)
}

/// The four bytes of `record` from `at`: one bounds check and one unaligned load (the
/// compiler drops the check where the record's length and `at` are known).
#[inline(always)]
fn four(record: &[u8], at: usize) -> [u8; 4] {
    let mut bytes = [0u8; 4];
    bytes.copy_from_slice(&record[at..at + 4]);
    bytes
}

/// Packs per-cell arrays (`C * K` each) into records (see [`record_bytes`]). Every neighbour
/// must be below [`MAX_CELLS`] (the callers check the cell count first).
pub(crate) fn pack_records(
    dims: usize,
    corners: &[u16],
    neighbours: &[u32],
    normals: &[f32],
) -> Vec<u8> {
    let count = corners.len() / dims;
    let bytes = record_bytes(dims);
    let mut records = vec![0u8; count * bytes];
    for (cell, record) in records.chunks_exact_mut(bytes).enumerate() {
        let range = cell * dims..(cell + 1) * dims;
        for (i, y) in normals[range.clone()].iter().enumerate() {
            record[4 * i..4 * i + 4].copy_from_slice(&y.to_le_bytes());
        }
        for (j, n) in neighbours[range.clone()].iter().enumerate() {
            debug_assert!((*n as usize) < MAX_CELLS);
            let o = neighbour_at(dims, j);
            record[o..o + 3].copy_from_slice(&n.to_le_bytes()[..3]);
        }
        for (j, c) in corners[range].iter().enumerate() {
            let o = corner_at(dims, j);
            record[o..o + 2].copy_from_slice(&c.to_le_bytes());
        }
    }
    records
}

/// Indices of one cell read out of its record, by value (the record packs them: corners as
/// u16, neighbours in 24 bits): its K corners ([`CornerIndices`]) or its K neighbours
/// ([`NeighbourIndices`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CellIndices<T> {
    indices: [T; MAX_DIMS],
    len: u8,
}

impl<T: Copy + Default> CellIndices<T> {
    /// The K values `get(j)` gives for `j` in `0..dims`.
    #[inline(always)]
    pub(super) fn collect(dims: usize, get: impl Fn(usize) -> T) -> Self {
        let mut indices = [T::default(); MAX_DIMS];
        for (j, out) in indices[..dims].iter_mut().enumerate() {
            *out = get(j);
        }
        CellIndices {
            indices,
            len: dims as u8,
        }
    }
}

impl<T> std::ops::Deref for CellIndices<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.indices[..self.len as usize]
    }
}

/// The corner indices of one cell (see [`CellIndices`]).
pub type CornerIndices = CellIndices<u16>;

/// The neighbour indices of one cell (see [`CellIndices`]).
pub type NeighbourIndices = CellIndices<u32>;
