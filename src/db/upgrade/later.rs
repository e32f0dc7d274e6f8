//! Versions 2 to 4: the current header with other cell sections (separate corner and
//! neighbour tables, then 32-bit records, then 9K-byte records) and f64 outputs.

use std::path::Path;

use super::{convert, read, read_sections};
use crate::db::{Contents, DbError};
use crate::radial::SampleLayout;

/// Sections of a version-2 file.
const SECTIONS_V2: usize = 11;

/// Sections of a version-3 or version-4 file (as many as the current format has).
const SECTIONS_V3: usize = 10;

/// The header of a version-2, 3 or 4 file (the current header layout, with `sections`
/// entries in its table), checked: section count, checksum, plausible sizes.
fn read_header(
    path: &Path,
    bytes: &[u8],
    sections: usize,
    version: u32,
) -> Result<crate::db::format::Header, DbError> {
    let bad = |detail: String| DbError::BadHeader {
        path: path.to_path_buf(),
        detail,
    };
    let header_len = std::mem::size_of::<crate::db::format::Header>();
    let table_end = header_len + 32 * sections;
    let first = table_end + crate::db::format::padding(table_end);
    if bytes.len() < first {
        return Err(DbError::TooShort {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
        });
    }
    let header: crate::db::format::Header = bytemuck::pod_read_unaligned(&bytes[..header_len]);
    if header.section_count as usize != sections || header.header_bytes as usize != table_end {
        return Err(bad(format!("not a version-{version} section table")));
    }
    if crate::db::format::header_checksum(&header, &bytes[header_len..first]) != header.checksum {
        return Err(bad("header checksum mismatch".into()));
    }
    let (k, m, n, c, steps) = (
        header.dims as usize,
        header.outputs as usize,
        header.directions as usize,
        header.cells as usize,
        header.radial_steps as usize,
    );
    if !(crate::lattice::MIN_DIMS..=crate::lattice::MAX_DIMS).contains(&k)
        || m as u64 > crate::db::format::MAX_OUTPUTS
        || n <= k
        || n > crate::cells::MAX_CELL_DIRECTIONS
        || c == 0
        || c > u32::MAX as usize / 16
        || steps == 0
        || steps > crate::radial::MAX_STEPS
        || !(1..=64).contains(&header.guide_resolution)
    {
        return Err(bad(format!(
            "implausible sizes: K={k}, M={m}, N={n}, cells={c}, steps={steps}"
        )));
    }
    Ok(header)
}

/// The payload sizes of a version-2, 3 or 4 file's sections: the directions, then `cells` (the
/// cell sections, which the versions lay out differently), then the sections they share (the
/// outputs in f64; the metadata's size is not fixed).
fn section_sizes(header: &crate::db::format::Header, cells: &[usize]) -> Vec<Option<usize>> {
    let (k, m, n) = (
        header.dims as usize,
        header.outputs as usize,
        header.directions as usize,
    );
    let samples = SampleLayout::new(n, header.radial_steps as usize).samples();
    let guide = crate::cells::guide_len(k, header.guide_resolution);
    let mut sizes = vec![Some(n * k * 8)];
    sizes.extend(cells.iter().map(|&bytes| Some(bytes)));
    sizes.extend([
        Some(n * 4),
        Some(guide * 4),
        Some(k * 8),
        Some(samples * 4),
        Some(samples * m * 8),
        Some((n + 1) * 4),
        Some(header.boundaries as usize * 16),
        None,
    ]);
    sizes
}

/// Parses and checks a version-2 file (the current header, cells as corner and neighbour
/// tables) and converts it to current [`Contents`].
pub(super) fn read_v2(path: &Path, bytes: &[u8]) -> Result<Contents, DbError> {
    let header = read_header(path, bytes, SECTIONS_V2, 2)?;
    let header_len = std::mem::size_of::<crate::db::format::Header>();
    let (k, c) = (header.dims as usize, header.cells as usize);
    // The cells as two tables: K u16 corners and K u32 neighbours per cell.
    let expected = section_sizes(&header, &[c * k * 2, c * k * 4]);
    let payloads = read_sections(path, bytes, header_len, &expected, "version-2 section")?;
    let p = |i: usize| payloads[i];
    convert(
        path,
        "version-2 content",
        &header,
        [p(0), p(3), p(6), p(7), p(8), p(9), p(10)],
        read(p(1)),
        read(p(2)),
    )
}

/// Parses and checks a version-3 file (cells as records of 32-bit words: the f32 normal, the
/// neighbours as u32, the corners as u16 pairs) and converts it to current [`Contents`].
pub(super) fn read_v3(path: &Path, bytes: &[u8]) -> Result<Contents, DbError> {
    let word = |record: &[u8], w: usize| {
        u32::from_le_bytes(record[4 * w..4 * w + 4].try_into().expect("4 bytes"))
    };
    // K normal words, K neighbour words, ceil(K/2) words of corner pairs.
    read_records(
        path,
        bytes,
        3,
        |k| 4 * (2 * k + k.div_ceil(2)),
        |record, k, j| {
            (
                (word(record, 2 * k + j / 2) >> (16 * (j % 2))) as u16,
                word(record, k + j),
            )
        },
    )
}

/// Parses and checks a version-4 file (the current layout, but outputs in f64) and converts it
/// to current [`Contents`].
pub(super) fn read_v4(path: &Path, bytes: &[u8]) -> Result<Contents, DbError> {
    read_records(
        path,
        bytes,
        4,
        crate::cells::record_bytes,
        |record, k, j| {
            (
                crate::cells::corner_of(record, k, j),
                crate::cells::neighbour_of(record, k, j),
            )
        },
    )
}

/// A version-3 or version-4 file: the current header and sections, but one section of cell
/// records of `size(K)` bytes each, whose corner `j` and neighbour `j` `decode` reads, and the
/// outputs in f64.
fn read_records(
    path: &Path,
    bytes: &[u8],
    version: u32,
    size: impl Fn(usize) -> usize,
    decode: impl Fn(&[u8], usize, usize) -> (u16, u32),
) -> Result<Contents, DbError> {
    let header = read_header(path, bytes, SECTIONS_V3, version)?;
    let header_len = std::mem::size_of::<crate::db::format::Header>();
    let (k, c) = (header.dims as usize, header.cells as usize);
    let size = size(k);
    let expected = section_sizes(&header, &[c * size]);
    let (section, content) = if version == 3 {
        ("version-3 section", "version-3 content")
    } else {
        ("version-4 section", "version-4 content")
    };
    let payloads = read_sections(path, bytes, header_len, &expected, section)?;
    let mut corners = Vec::with_capacity(c * k);
    let mut neighbours = Vec::with_capacity(c * k);
    for record in payloads[1].chunks_exact(size) {
        for j in 0..k {
            let (corner, neighbour) = decode(record, k, j);
            corners.push(corner);
            neighbours.push(neighbour);
        }
    }
    let p = |i: usize| payloads[i];
    convert(
        path,
        content,
        &header,
        [p(0), p(2), p(5), p(6), p(7), p(8), p(9)],
        corners,
        neighbours,
    )
}
