//! Converting files of older format versions to the current one (`latticedb upgrade FILE`).
//!
//! - Version 1 stored every cell's inverse corner matrix (288 bytes per cell in 6D) and one
//!   success radius per ray.
//! - Version 2 stored the cells as separate corner and neighbour tables and every success
//!   boundary of every ray.
//! - Version 3 stored each cell as one record of 32-bit words: its facet normal in f32, its
//!   neighbours (u32) and its corners (u16 pairs), 60 bytes in 6D, so that a walk step reads
//!   one place; its guide had up to 2^22 buckets.
//! - Version 4 packed the same record into `9K` bytes (neighbours 24 bits wide), 54 bytes in
//!   6D, and capped the guide at 2^20 buckets.
//! - Version 5 (current) stores the samples' output errors in f32 instead of f64 (see
//!   [`crate::db::store_output`]); an output beyond f32's range cannot be converted and is refused.
//!
//! Everything the current version holds follows from what any older one held: the cells
//! from the corners and neighbours (normals and guide are recomputed); for version 1, the rays'
//! boundaries from the simulated samples plus, for refined rays, the bisected bracket its
//! metadata kept (`radii` as the last success, `failure_radii` as the first failure). Nothing
//! is simulated again. An old file is checked as strictly as its own reader did (header and
//! section checksums, lengths), and the converted file is read back with every check of
//! [`crate::db::Database::open`] before it replaces the old one.

mod later;
mod v1;

use later::{read_v2, read_v3, read_v4};
use v1::read_v1;

use std::path::Path;

use bytemuck::{Pod, Zeroable};

use super::{Contents, DbError, Metadata, MAGIC};
use crate::cells::Cells;
use crate::radial::Rays;

/// The largest file of an older format converted: far beyond any database those formats held
/// (the largest, a 6D lattice of 1004 directions in format 1, was 36 MB).
pub const MAX_OLD_FILE_BYTES: u64 = 1 << 30;

/// What [`upgrade_file`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Upgrade {
    /// The file was already of the current version; it was not touched.
    AlreadyCurrent,
    /// The file was converted from this version and replaced atomically.
    Converted {
        /// The version it had.
        from: u32,
    },
}

/// Converts the file at `path` to the current format in place (atomically: a reader sees the
/// old file or the new one).
pub fn upgrade_file(path: &Path) -> Result<Upgrade, DbError> {
    // Checked before anything is read or allocated: a sparse file of terabytes is refused by
    // its size, not read into memory.
    let bytes = crate::input::read_bytes(path, MAX_OLD_FILE_BYTES)?;
    if bytes.len() < 12 {
        return Err(DbError::TooShort {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
        });
    }
    let magic: [u8; 8] = bytes[..8].try_into().expect("8 bytes");
    if magic != MAGIC {
        return Err(DbError::BadMagic {
            path: path.to_path_buf(),
            found: magic,
        });
    }
    match u32::from_le_bytes(bytes[8..12].try_into().expect("4 bytes")) {
        crate::db::FORMAT_VERSION => {
            // Validate it like any reader would; nothing to convert.
            crate::db::Database::open(path)?;
            Ok(Upgrade::AlreadyCurrent)
        }
        from @ (1..=4) => {
            let contents = match from {
                1 => read_v1(path, &bytes)?,
                2 => read_v2(path, &bytes)?,
                3 => read_v3(path, &bytes)?,
                _ => read_v4(path, &bytes)?,
            };
            let encoded = crate::db::encode(&contents)?;
            crate::db::Database::from_bytes(path, &encoded)?;
            crate::db::write_bytes_atomic(path, &encoded)?;
            Ok(Upgrade::Converted { from })
        }
        found => Err(DbError::UnsupportedVersion {
            path: path.to_path_buf(),
            found,
        }),
    }
}

/// A section table entry, the same in every older version.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct Entry {
    kind: u32,
    checksum: u32,
    offset: u64,
    length: u64,
    reserved: u64,
}

fn read<T: Pod>(b: &[u8]) -> Vec<T> {
    bytemuck::pod_collect_to_vec(b)
}

/// Reads the sections of an old file: a table of 32-byte entries after a header of
/// `header_len` bytes, one entry per `expected` length (`None`: the metadata, bounded), kinds
/// numbered from 1, contiguous, each followed by padding to 64 bytes, each with the CRC-32 of
/// payload and padding. Returns the payloads.
fn read_sections<'b>(
    path: &Path,
    bytes: &'b [u8],
    header_len: usize,
    expected: &[Option<usize>],
    label: &'static str,
) -> Result<Vec<&'b [u8]>, DbError> {
    let bad = |detail: String| DbError::BadHeader {
        path: path.to_path_buf(),
        detail,
    };
    let table_end = header_len + 32 * expected.len();
    let first = table_end + crate::db::format::padding(table_end);
    let mut payloads = Vec::with_capacity(expected.len());
    let mut next = first;
    for (i, want) in expected.iter().enumerate() {
        let at = header_len + i * 32;
        let e: Entry = bytemuck::pod_read_unaligned(&bytes[at..at + 32]);
        let length = usize::try_from(e.length).unwrap_or(usize::MAX);
        if e.kind as usize != i + 1 || e.offset != next as u64 {
            return Err(bad(format!("section {i} out of place")));
        }
        match want {
            Some(want) if length != *want => {
                return Err(bad(format!(
                    "section {i} has {length} bytes, the header implies {want}"
                )))
            }
            None if e.length > crate::db::format::MAX_METADATA_BYTES => {
                return Err(bad(format!("metadata of {length} bytes")))
            }
            _ => {}
        }
        let end = next
            .checked_add(length)
            .filter(|&e| e <= bytes.len())
            .ok_or_else(|| DbError::Truncated {
                path: path.to_path_buf(),
                section: label,
                offset: next as u64,
                end: (next as u64).saturating_add(e.length),
                len: bytes.len() as u64,
            })?;
        let padded = (end + crate::db::format::padding(end)).min(bytes.len());
        if crc32fast::hash(&bytes[next..padded]) != e.checksum {
            return Err(DbError::Checksum {
                path: path.to_path_buf(),
                section: label,
                offset: next as u64,
            });
        }
        payloads.push(&bytes[next..end]);
        next = padded;
    }
    if next != bytes.len() {
        return Err(bad("bytes after the last section".into()));
    }
    Ok(payloads)
}

/// An old file's f64 outputs as the current format stores them (see [`crate::db::store_output`]).
/// `m` outputs per sample; the first that cannot be converted is named.
fn stored_outputs(bytes: &[u8], m: usize) -> Result<Vec<f32>, String> {
    let outputs: Vec<f64> = read(bytes);
    let mut stored = vec![0.0f32; outputs.len()];
    crate::db::store_outputs(&outputs, &mut stored).map_err(|i| {
        format!(
            "sample {} output {} is {:e}, not finite in f32 (the output type since format 5)",
            i / m.max(1),
            i % m.max(1),
            outputs[i]
        )
    })?;
    Ok(stored)
}

/// The current [`Contents`] of a version-2, 3 or 4 file from its sections (directions,
/// start cells, flags, outputs, ray offsets, boundaries, metadata) and its cells' corners and
/// neighbours: normals and guide are recomputed, and the cells checked, as a build does.
fn convert(
    path: &Path,
    section: &'static str,
    header: &crate::db::format::Header,
    [directions, start, flags, outputs, offsets, boundaries, metadata]: [&[u8]; 7],
    corners: Vec<u16>,
    neighbours: Vec<u32>,
) -> Result<Contents, DbError> {
    let content = |detail: String| DbError::BadContent {
        path: path.to_path_buf(),
        section,
        detail,
    };
    let metadata: Metadata =
        serde_json::from_slice(metadata).map_err(|e| content(e.to_string()))?;
    check_metadata(header, &metadata).map_err(content)?;
    let cells = Cells::from_triangulation(
        header.dims as usize,
        metadata.hull_jitter,
        read(directions),
        corners,
        neighbours,
        read(start),
    )
    .map_err(content)?;
    Ok(Contents {
        metadata,
        cells,
        radial_steps: header.radial_steps,
        flags: read(flags),
        outputs: stored_outputs(outputs, header.outputs as usize).map_err(content)?,
        rays: Rays {
            offsets: read(offsets),
            boundaries: read(boundaries),
        },
    })
}

/// What the metadata of an old file must agree on with its header, as the current reader
/// demands of a current file: the same epsilon and D (bit for bit), a schedule whose steps
/// are the header's, and the same generation.
fn check_metadata(header: &crate::db::format::Header, metadata: &Metadata) -> Result<(), String> {
    let schedule = crate::radial::RadialSchedule {
        epsilon: header.epsilon,
        max_radius: header.max_radius,
    };
    schedule.check_recorded(header.radial_steps as usize)?;
    if metadata.epsilon.to_bits() != header.epsilon.to_bits()
        || metadata.max_radius.to_bits() != header.max_radius.to_bits()
    {
        return Err(format!(
            "the metadata's epsilon {} and D {} are not the header's {} and {}",
            metadata.epsilon, metadata.max_radius, header.epsilon, header.max_radius
        ));
    }
    if metadata.generation != header.generation {
        return Err(format!(
            "the metadata's generation {} is not the header's {}",
            metadata.generation, header.generation
        ));
    }
    Ok(())
}
