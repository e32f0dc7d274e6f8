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
//!   [`super::store_output`]); an output beyond f32's range cannot be converted and is refused.
//!
//! Everything the current version holds follows from what any older one held: the cells
//! from the corners and neighbours (normals and guide are recomputed); for version 1, the rays'
//! boundaries from the simulated samples plus, for refined rays, the bisected bracket its
//! metadata kept (`radii` as the last success, `failure_radii` as the first failure). Nothing
//! is simulated again. An old file is checked as strictly as its own reader did (header and
//! section checksums, lengths), and the converted file is read back with every check of
//! [`super::Database::open`] before it replaces the old one.

use std::io::Read;
use std::path::Path;

use bytemuck::{Pod, Zeroable};
use serde::Deserialize;

use super::{open_regular, Contents, DbError, Metadata, MAGIC};
use crate::cells::Cells;
use crate::radial::{
    boundaries_from_observations, origin_success, RadialSchedule, Rays, SampleLayout,
};
use crate::subtask::StatusFlags;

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
    let (mut file, len) = open_regular(path)?;
    let io = |error| DbError::Io {
        path: path.to_path_buf(),
        error,
    };
    let mut bytes = Vec::with_capacity(len as usize);
    file.read_to_end(&mut bytes).map_err(io)?;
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
        super::FORMAT_VERSION => {
            // Validate it like any reader would; nothing to convert.
            super::Database::open(path)?;
            Ok(Upgrade::AlreadyCurrent)
        }
        from @ (1..=4) => {
            let contents = match from {
                1 => read_v1(path, &bytes)?,
                2 => read_v2(path, &bytes)?,
                3 => read_v3(path, &bytes)?,
                _ => read_v4(path, &bytes)?,
            };
            let encoded = super::encode(&contents)?;
            super::Database::from_bytes(path, &encoded)?;
            super::write_bytes_atomic(path, &encoded)?;
            Ok(Upgrade::Converted { from })
        }
        found => Err(DbError::UnsupportedVersion {
            path: path.to_path_buf(),
            found,
        }),
    }
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct HeaderV1 {
    magic: [u8; 8],
    version: u32,
    header_bytes: u32,
    dims: u32,
    outputs: u32,
    directions: u32,
    cells: u32,
    radial_steps: u32,
    guide_resolution: u32,
    section_count: u32,
    checksum: u32,
    max_radius: f64,
    epsilon: f64,
    generation: u64,
    reserved: [u64; 8],
}

#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable)]
struct EntryV1 {
    kind: u32,
    checksum: u32,
    offset: u64,
    length: u64,
    reserved: u64,
}

/// The part of a version-1 metadata record that version 2 keeps elsewhere.
#[derive(Deserialize)]
struct MetadataV1Extra {
    #[serde(default)]
    refinement: Option<RefinementV1Extra>,
}

#[derive(Deserialize)]
struct RefinementV1Extra {
    #[serde(default)]
    failure_radii: Vec<Option<f64>>,
}

const SECTIONS_V1: usize = 11;

/// Parses and checks a version-1 file and converts it to current [`Contents`].
fn read_v1(path: &Path, bytes: &[u8]) -> Result<Contents, DbError> {
    let header_len = std::mem::size_of::<HeaderV1>();
    let header = read_header_v1(path, bytes)?;
    let (k, m, n, c, steps) = (
        header.dims as usize,
        header.outputs as usize,
        header.directions as usize,
        header.cells as usize,
        header.radial_steps as usize,
    );
    let samples = SampleLayout::new(n, steps).samples();
    let guide = crate::cells::guide_len(k, header.guide_resolution.clamp(1, 64));
    let expected = [
        n * k * 8,
        c * k * 4,
        c * k * k * 8,
        c * k * 4,
        n * 4,
        guide * 4,
        k * 8,
        samples * 4,
        samples * m * 8,
        n * 8,
    ];
    let mut expected: Vec<Option<usize>> = expected.iter().map(|&e| Some(e)).collect();
    expected.push(None);
    let payloads = read_sections(path, bytes, header_len, &expected, "version-1 section")?;
    let content = |detail: String| DbError::BadContent {
        path: path.to_path_buf(),
        section: "version-1 content",
        detail,
    };
    let outputs = stored_outputs(payloads[8], m).map_err(content)?;
    let mut metadata: Metadata =
        serde_json::from_slice(payloads[10]).map_err(|e| content(e.to_string()))?;
    let extra: MetadataV1Extra =
        serde_json::from_slice(payloads[10]).map_err(|e| content(e.to_string()))?;
    let corners = read::<u32>(payloads[1])
        .iter()
        .map(|&x| u16::try_from(x).map_err(|_| content(format!("corner index {x}"))))
        .collect::<Result<Vec<u16>, _>>()?;
    let cells = Cells::from_triangulation(
        k,
        metadata.hull_jitter,
        read(payloads[0]),
        corners,
        read(payloads[3]),
        read(payloads[4]),
    )
    .map_err(content)?;
    // Version 1 recorded D as given, even where it was not a whole number of steps.
    let schedule = RadialSchedule::new(header.epsilon, header.max_radius)
        .map_err(|e| content(e.to_string()))?;
    if schedule.steps() != steps {
        return Err(content(format!(
            "{steps} steps do not follow from epsilon {} and D {}",
            header.epsilon, header.max_radius
        )));
    }
    metadata.max_radius = schedule.max_radius;
    let flags: Vec<u32> = read(payloads[7]);
    let failures = extra
        .refinement
        .map(|r| r.failure_radii)
        .filter(|f| f.len() == n)
        .unwrap_or_else(|| vec![None; n]);
    let rays = rays_v1(&flags, &read(payloads[9]), &failures, &schedule, n);
    Ok(Contents {
        metadata,
        cells,
        radial_steps: steps as u32,
        flags,
        outputs,
        rays,
    })
}

/// The header of a version-1 file, its checksum and counts checked.
fn read_header_v1(path: &Path, bytes: &[u8]) -> Result<HeaderV1, DbError> {
    let bad = |detail: String| DbError::BadHeader {
        path: path.to_path_buf(),
        detail,
    };
    let header_len = std::mem::size_of::<HeaderV1>();
    let table_end = header_len + std::mem::size_of::<EntryV1>() * SECTIONS_V1;
    let first = table_end + super::format::padding(table_end);
    if bytes.len() < first {
        return Err(DbError::TooShort {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
        });
    }
    let header: HeaderV1 = bytemuck::pod_read_unaligned(&bytes[..header_len]);
    if header.section_count as usize != SECTIONS_V1 || header.header_bytes as usize != table_end {
        return Err(bad("not a version-1 section table".into()));
    }
    let mut h = header;
    h.checksum = 0;
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(bytemuck::bytes_of(&h));
    hasher.update(&bytes[header_len..first]);
    if hasher.finalize() != header.checksum {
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
        || m > 64
        || n <= k
        || n > crate::cells::MAX_CELL_DIRECTIONS
        || c == 0
        || steps == 0
        || steps > crate::radial::MAX_STEPS
    {
        return Err(bad(format!(
            "implausible sizes: K={k}, M={m}, N={n}, cells={c}, steps={steps}"
        )));
    }
    Ok(header)
}

/// The rays of a version-1 file: each ray's boundaries from its simulated samples plus, for a
/// refined ray, the bracket its metadata kept (`radii` as the last success, `failures` as the
/// first failure).
fn rays_v1(
    flags: &[u32],
    radii: &[f64],
    failures: &[Option<f64>],
    schedule: &RadialSchedule,
    n: usize,
) -> Rays {
    let layout = SampleLayout::new(n, schedule.steps());
    let ok = StatusFlags::succeeded;
    let origin = origin_success(flags);
    Rays::from_lists((0..n).map(|j| {
        let mut observations: Vec<(f64, bool)> = layout
            .ray(j)
            .enumerate()
            .filter(|&(_, i)| flags[i] & StatusFlags::UNSIMULATED.0 == 0)
            .map(|(s, i)| (schedule.radius(s + 1), ok(flags[i])))
            .collect();
        if origin && radii[j] > 0.0 && radii[j] < schedule.max_radius {
            observations.push((radii[j], true));
        }
        if let Some(f) = failures[j] {
            observations.push((f.min(schedule.max_radius), false));
        }
        observations.sort_by(|a, b| a.0.total_cmp(&b.0));
        observations.dedup_by(|a, b| a.0 == b.0);
        boundaries_from_observations(origin, observations)
    }))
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
    let first = table_end + super::format::padding(table_end);
    let mut payloads = Vec::with_capacity(expected.len());
    let mut next = first;
    for (i, want) in expected.iter().enumerate() {
        let at = header_len + i * 32;
        let e: EntryV1 = bytemuck::pod_read_unaligned(&bytes[at..at + 32]);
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
            None if e.length > super::format::MAX_METADATA_BYTES => {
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
        let padded = (end + super::format::padding(end)).min(bytes.len());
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
) -> Result<super::format::Header, DbError> {
    let bad = |detail: String| DbError::BadHeader {
        path: path.to_path_buf(),
        detail,
    };
    let header_len = std::mem::size_of::<super::format::Header>();
    let table_end = header_len + 32 * sections;
    let first = table_end + super::format::padding(table_end);
    if bytes.len() < first {
        return Err(DbError::TooShort {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
        });
    }
    let header: super::format::Header = bytemuck::pod_read_unaligned(&bytes[..header_len]);
    if header.section_count as usize != sections || header.header_bytes as usize != table_end {
        return Err(bad(format!("not a version-{version} section table")));
    }
    if super::format::header_checksum(&header, &bytes[header_len..first]) != header.checksum {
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
        || m as u64 > super::format::MAX_OUTPUTS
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
fn section_sizes(header: &super::format::Header, cells: &[usize]) -> Vec<Option<usize>> {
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
fn read_v2(path: &Path, bytes: &[u8]) -> Result<Contents, DbError> {
    let header = read_header(path, bytes, SECTIONS_V2, 2)?;
    let header_len = std::mem::size_of::<super::format::Header>();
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
fn read_v3(path: &Path, bytes: &[u8]) -> Result<Contents, DbError> {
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
fn read_v4(path: &Path, bytes: &[u8]) -> Result<Contents, DbError> {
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
    let header_len = std::mem::size_of::<super::format::Header>();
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

/// An old file's f64 outputs as the current format stores them (see [`super::store_output`]).
/// `m` outputs per sample; the first that cannot be converted is named.
fn stored_outputs(bytes: &[u8], m: usize) -> Result<Vec<f32>, String> {
    let outputs: Vec<f64> = read(bytes);
    let mut stored = vec![0.0f32; outputs.len()];
    super::store_outputs(&outputs, &mut stored).map_err(|i| {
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
    header: &super::format::Header,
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
