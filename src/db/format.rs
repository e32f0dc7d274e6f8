//! The bytes of a `.ldb` file, format version 5: the fixed header, the section table, the
//! sections, and their checksums.
//!
//! ```text
//! offset 0    Header (128 bytes): magic, format version, K, M, N, cells, steps, guide
//!             resolution, boundary count, section count, D, epsilon, generation, CRC-32 of the
//!             header and section table
//! offset 128  section table: one 32-byte entry per section (kind, CRC-32, offset, length)
//! ...         sections, each starting on a 64-byte boundary:
//!             directions f64[N K] | cell records u8[C 9K] (normal f32[K], neighbours u24[K],
//!             corners u16[K]; unaligned, little endian) | start u32[N] | guide u32[2K g^(K-1)] | scales f64[K] | flags u32[S] | outputs f32[S M]
//!             | ray offsets u32[N + 1] | boundaries (f64, f64)[B] | metadata (JSON)
//! ```
//!
//! Every byte is covered by a checksum: the header's covers the header, the table and the
//! padding after it; each section's covers its payload and the padding after it; the sections
//! are contiguous and the last one ends the file. Every section's length follows from the
//! header's counts (the metadata's is bounded by [`MAX_METADATA_BYTES`]), so the file's whole
//! length is known, and checked against the real one, before anything else is read.

use bytemuck::{Pod, Zeroable};

use super::{Contents, DbError};
use crate::lattice::{MAX_DIMS, MIN_DIMS};
use std::path::Path;

/// The first eight bytes of every database file.
pub const MAGIC: [u8; 8] = *b"LATTICDB";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 5;
/// Alignment of every section: a cache line, and more than any element type needs.
pub const SECTION_ALIGN: usize = 64;
/// Largest metadata record read (a JSON object of a few kilobytes in practice).
pub const MAX_METADATA_BYTES: u64 = 64 << 20;
/// Largest output dimension M.
pub const MAX_OUTPUTS: u64 = 64;

/// The fixed header at the start of the file.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub(super) struct Header {
    pub(super) magic: [u8; 8],
    pub(super) version: u32,
    /// Bytes of header plus section table.
    pub(super) header_bytes: u32,
    pub(super) dims: u32,
    pub(super) outputs: u32,
    pub(super) directions: u32,
    pub(super) cells: u32,
    pub(super) radial_steps: u32,
    pub(super) guide_resolution: u32,
    pub(super) section_count: u32,
    /// CRC-32 of the header (with this field zero) and the section table.
    pub(super) checksum: u32,
    /// Boundaries of every ray together.
    pub(super) boundaries: u32,
    pub(super) reserved0: u32,
    pub(super) max_radius: f64,
    pub(super) epsilon: f64,
    pub(super) generation: u64,
    pub(super) reserved: [u64; 6],
}

pub(super) const HEADER_BYTES: usize = std::mem::size_of::<Header>();

/// One entry of the section table.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
pub(super) struct SectionEntry {
    pub(super) kind: u32,
    pub(super) checksum: u32,
    pub(super) offset: u64,
    pub(super) length: u64,
    pub(super) reserved: u64,
}

pub(super) const ENTRY_BYTES: usize = std::mem::size_of::<SectionEntry>();

/// The sections of a database file, in file order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Section {
    /// Unit directions, f64.
    Directions = 1,
    /// Cell records (normal, neighbours, corners), bytes.
    Cells = 2,
    /// A start cell per direction, u32.
    Start = 3,
    /// Cube-map guide, u32.
    Guide = 4,
    /// Physical units per lattice unit of each error coordinate, f64.
    Scales = 5,
    /// Status flags per sample, u32.
    Flags = 6,
    /// Output error per sample, f64.
    Outputs = 7,
    /// Where each ray's boundaries start, u32.
    RayOffsets = 8,
    /// Every ray's success boundaries (bracket pairs), f64.
    Boundaries = 9,
    /// The metadata record, JSON.
    Metadata = 10,
}

/// Number of sections.
pub(super) const SECTION_COUNT: usize = 10;

pub(super) const SECTIONS: [Section; SECTION_COUNT] = [
    Section::Directions,
    Section::Cells,
    Section::Start,
    Section::Guide,
    Section::Scales,
    Section::Flags,
    Section::Outputs,
    Section::RayOffsets,
    Section::Boundaries,
    Section::Metadata,
];

impl Section {
    /// A readable name for error messages.
    pub fn name(self) -> &'static str {
        match self {
            Section::Directions => "directions",
            Section::Cells => "cell records",
            Section::Start => "start cells",
            Section::Guide => "guide",
            Section::Scales => "scales",
            Section::Flags => "sample flags",
            Section::Outputs => "sample outputs",
            Section::RayOffsets => "ray offsets",
            Section::Boundaries => "ray boundaries",
            Section::Metadata => "metadata",
        }
    }

    /// Position in [`SECTIONS`].
    pub(super) fn position(self) -> usize {
        self as usize - 1
    }
}

pub(super) fn padding(len: usize) -> usize {
    (SECTION_ALIGN - len % SECTION_ALIGN) % SECTION_ALIGN
}

/// Where the sections start: after the header, the table and their padding.
pub(super) fn first_section() -> usize {
    let table_end = HEADER_BYTES + ENTRY_BYTES * SECTION_COUNT;
    table_end + padding(table_end)
}

/// Serialises `contents` to the file format, in memory.
pub fn encode(contents: &Contents) -> Result<Vec<u8>, DbError> {
    let view = contents.cells.as_ref();
    let k = view.dims;
    let m = contents.metadata.output_axes.len();
    let n = view.direction_count();
    let samples = 1 + n * contents.radial_steps as usize;
    let check = |ok: bool, what: &str| {
        if ok {
            Ok(())
        } else {
            Err(DbError::Inconsistent(what.to_string()))
        }
    };
    check(
        contents.metadata.error_axes.len() == k,
        "one error axis per lattice dimension",
    )?;
    check(
        view.len() <= crate::cells::MAX_CELLS,
        "at most 2^24 cells (24-bit neighbour indices)",
    )?;
    check(contents.flags.len() == samples, "one flag word per sample")?;
    check(
        contents.outputs.len() == samples * m,
        "M outputs per sample",
    )?;
    check(
        contents.rays.offsets.len() == n + 1,
        "one boundary list per direction",
    )?;
    check(
        contents.metadata.samples == samples as u64,
        "metadata sample count",
    )?;
    check(
        contents.rays.boundaries.len() <= u32::MAX as usize,
        "at most 2^32 boundaries",
    )?;
    let scales: Vec<f64> = contents
        .metadata
        .error_axes
        .iter()
        .map(|a| a.physical_per_lattice_unit)
        .collect();
    let metadata =
        serde_json::to_vec(&contents.metadata).map_err(|e| DbError::Inconsistent(e.to_string()))?;
    // Never write a file that would not open again (e.g. a non-finite number JSON turns into
    // null): the record must read back as the metadata it came from.
    match serde_json::from_slice::<super::Metadata>(&metadata) {
        Ok(back) if back == contents.metadata => {}
        Ok(_) => {
            return Err(DbError::Inconsistent(
                "the metadata does not read back as written (a non-finite number?)".into(),
            ))
        }
        Err(e) => {
            return Err(DbError::Inconsistent(format!(
                "the metadata would not read back: {e}"
            )))
        }
    }

    let payloads: [&[u8]; SECTION_COUNT] = [
        bytemuck::cast_slice(view.directions),
        view.records,
        bytemuck::cast_slice(view.start),
        bytemuck::cast_slice(view.guide),
        bytemuck::cast_slice(&scales),
        bytemuck::cast_slice(&contents.flags),
        bytemuck::cast_slice(&contents.outputs),
        bytemuck::cast_slice(&contents.rays.offsets),
        bytemuck::cast_slice(&contents.rays.boundaries),
        &metadata,
    ];
    let mut offset = first_section();
    let mut entries = Vec::with_capacity(SECTION_COUNT);
    for (section, payload) in SECTIONS.iter().zip(payloads) {
        let mut hasher = crc32fast::Hasher::new();
        hasher.update(payload);
        hasher.update(&[0u8; SECTION_ALIGN][..padding(payload.len())]);
        entries.push(SectionEntry {
            kind: *section as u32,
            checksum: hasher.finalize(),
            offset: offset as u64,
            length: payload.len() as u64,
            reserved: 0,
        });
        offset += payload.len() + padding(payload.len());
    }
    let mut header = Header {
        magic: MAGIC,
        version: FORMAT_VERSION,
        header_bytes: (HEADER_BYTES + ENTRY_BYTES * SECTION_COUNT) as u32,
        dims: k as u32,
        outputs: m as u32,
        directions: n as u32,
        cells: view.len() as u32,
        radial_steps: contents.radial_steps,
        guide_resolution: view.guide_resolution,
        section_count: SECTION_COUNT as u32,
        checksum: 0,
        boundaries: contents.rays.boundaries.len() as u32,
        reserved0: 0,
        max_radius: contents.metadata.max_radius,
        epsilon: contents.metadata.epsilon,
        generation: contents.metadata.generation,
        reserved: [0; 6],
    };
    let mut table: Vec<u8> = bytemuck::cast_slice(&entries).to_vec();
    table.resize(first_section() - HEADER_BYTES, 0);
    header.checksum = header_checksum(&header, &table);
    let mut out = Vec::with_capacity(offset);
    out.extend_from_slice(bytemuck::bytes_of(&header));
    out.extend_from_slice(&table);
    for (entry, payload) in entries.iter().zip(payloads) {
        out.resize(entry.offset as usize, 0);
        out.extend_from_slice(payload);
    }
    out.resize(offset, 0);
    Ok(out)
}

pub(super) fn header_checksum(header: &Header, table: &[u8]) -> u32 {
    let mut h = *header;
    h.checksum = 0;
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(bytemuck::bytes_of(&h));
    hasher.update(table);
    hasher.finalize()
}

/// What the header and table say about the file: every section's byte range (payload, without
/// padding) and checksum, checked against each other and against the file's length `len`.
#[derive(Debug, Clone)]
pub(super) struct Plan {
    pub(super) header: Header,
    pub(super) entries: [SectionEntry; SECTION_COUNT],
}

impl Plan {
    /// The byte range of a section's payload.
    pub(super) fn range(&self, section: Section) -> (usize, usize) {
        let e = &self.entries[section.position()];
        (e.offset as usize, (e.offset + e.length) as usize)
    }
}

/// Checks the header and section table (the first [`first_section`] bytes of a file of `len`
/// bytes): magic, version, checksum, plausible counts, and section lengths that follow from
/// them and tile the file exactly. Nothing beyond the table is read.
pub(super) fn plan(path: &Path, prefix: &[u8], len: u64) -> Result<Plan, DbError> {
    let path_buf = || path.to_path_buf();
    if prefix.len() < 12 {
        return Err(DbError::TooShort {
            path: path_buf(),
            len,
        });
    }
    let magic: [u8; 8] = prefix[..8].try_into().expect("8 bytes");
    if magic != MAGIC {
        return Err(DbError::BadMagic {
            path: path_buf(),
            found: magic,
        });
    }
    let version = u32::from_le_bytes(prefix[8..12].try_into().expect("4 bytes"));
    if version != FORMAT_VERSION {
        return Err(DbError::UnsupportedVersion {
            path: path_buf(),
            found: version,
        });
    }
    if prefix.len() < first_section() {
        return Err(DbError::TooShort {
            path: path_buf(),
            len,
        });
    }
    let header: Header = bytemuck::pod_read_unaligned(&prefix[..HEADER_BYTES]);
    let bad_header = |detail: String| DbError::BadHeader {
        path: path_buf(),
        detail,
    };
    let table_end = HEADER_BYTES + ENTRY_BYTES * SECTION_COUNT;
    if header.section_count as usize != SECTION_COUNT || header.header_bytes as usize != table_end {
        return Err(bad_header(format!(
            "{} sections in {} header bytes (expected {SECTION_COUNT} in {table_end})",
            header.section_count, header.header_bytes,
        )));
    }
    let table = &prefix[HEADER_BYTES..first_section()];
    if header_checksum(&header, table) != header.checksum {
        return Err(bad_header("header checksum mismatch".into()));
    }
    let (k, m, n, c) = (
        header.dims as u64,
        header.outputs as u64,
        header.directions as u64,
        header.cells as u64,
    );
    if !(MIN_DIMS as u64..=MAX_DIMS as u64).contains(&k)
        || m > MAX_OUTPUTS
        || n <= k
        || n > crate::cells::MAX_CELL_DIRECTIONS as u64
        || c == 0
        || c > crate::cells::MAX_CELLS as u64
    {
        return Err(bad_header(format!(
            "implausible sizes: K={k}, M={m}, N={n}, cells={c}"
        )));
    }
    if header.radial_steps == 0 || header.radial_steps as usize > crate::radial::MAX_STEPS {
        return Err(bad_header(format!(
            "{} radial steps (1 to {} supported)",
            header.radial_steps,
            crate::radial::MAX_STEPS
        )));
    }
    let schedule = crate::radial::RadialSchedule {
        epsilon: header.epsilon,
        max_radius: header.max_radius,
    };
    schedule
        .check_recorded(header.radial_steps as usize)
        .map_err(bad_header)?;
    if header.guide_resolution == 0 || header.guide_resolution > 64 {
        return Err(bad_header(format!(
            "guide resolution {}",
            header.guide_resolution
        )));
    }
    // All products below fit easily in u64: K <= 8, M <= 64, N < 2^16, C <= 2^24, B < 2^32, steps
    // <= 1e5, guide <= 16 * 64^7 = 2^46.
    let samples = 1 + n * header.radial_steps as u64;
    let guide = crate::cells::guide_len(k as usize, header.guide_resolution) as u64;
    let boundaries = header.boundaries as u64;
    if boundaries > n * (header.radial_steps as u64 + 1) {
        return Err(bad_header(format!(
            "{boundaries} boundaries on {n} rays of {} steps",
            header.radial_steps
        )));
    }
    let expected: [Option<u64>; SECTION_COUNT] = [
        Some(n * k * 8),
        Some(c * crate::cells::record_bytes(k as usize) as u64),
        Some(n * 4),
        Some(guide * 4),
        Some(k * 8),
        Some(samples * 4),
        Some(samples * m * 4),
        Some((n + 1) * 4),
        Some(boundaries * 16),
        None,
    ];
    let mut entries = [SectionEntry::zeroed(); SECTION_COUNT];
    let mut next = first_section() as u64;
    for (i, section) in SECTIONS.iter().enumerate() {
        let entry: SectionEntry =
            bytemuck::pod_read_unaligned(&table[i * ENTRY_BYTES..(i + 1) * ENTRY_BYTES]);
        if entry.kind != *section as u32 {
            return Err(bad_header(format!(
                "section {i} has kind {} (expected {})",
                entry.kind,
                section.name()
            )));
        }
        if entry.offset != next {
            return Err(bad_header(format!(
                "section {} at offset {} (expected {next})",
                section.name(),
                entry.offset
            )));
        }
        match expected[i] {
            Some(want) if entry.length != want => {
                return Err(bad_header(format!(
                    "section {} has {} bytes, the header implies {want}",
                    section.name(),
                    entry.length
                )))
            }
            None if entry.length > MAX_METADATA_BYTES => {
                return Err(bad_header(format!(
                    "section {} has {} bytes (at most {MAX_METADATA_BYTES} are read)",
                    section.name(),
                    entry.length
                )))
            }
            _ => {}
        }
        let end = entry.offset + entry.length;
        let padded_end = end + padding(end as usize) as u64;
        if padded_end > len {
            return Err(DbError::Truncated {
                path: path_buf(),
                section: section.name(),
                offset: entry.offset,
                end: padded_end,
                len,
            });
        }
        entries[i] = entry;
        next = padded_end;
    }
    if next != len {
        return Err(bad_header(format!(
            "{} bytes after the last section",
            len - next
        )));
    }
    Ok(Plan { header, entries })
}

/// Checks every section's checksum (payload and padding) in `bytes`, the whole file.
pub(super) fn check_sections(path: &Path, plan: &Plan, bytes: &[u8]) -> Result<(), DbError> {
    for (section, entry) in SECTIONS.iter().zip(&plan.entries) {
        let end = (entry.offset + entry.length) as usize;
        let padded_end = end + padding(end);
        if crc32fast::hash(&bytes[entry.offset as usize..padded_end]) != entry.checksum {
            return Err(DbError::Checksum {
                path: path.to_path_buf(),
                section: section.name(),
                offset: entry.offset,
            });
        }
    }
    Ok(())
}

/// Recomputes the header's and every section's checksum of an encoded file in place (as far
/// as its header and table can be read): what a writer with a bug, or a crafted file, looks
/// like to a reader. For tests and fuzzing, which must get past the checksums to exercise the
/// content checks behind them.
pub fn reseal(bytes: &mut [u8]) {
    if bytes.len() < first_section() {
        return;
    }
    let mut entries = [SectionEntry::zeroed(); SECTION_COUNT];
    for (i, e) in entries.iter_mut().enumerate() {
        let at = HEADER_BYTES + i * ENTRY_BYTES;
        *e = bytemuck::pod_read_unaligned(&bytes[at..at + ENTRY_BYTES]);
        let start = e.offset as usize;
        let end = e.offset.saturating_add(e.length) as usize;
        let padded = end.saturating_add(padding(end));
        if start <= padded && padded <= bytes.len() {
            e.checksum = crc32fast::hash(&bytes[start..padded]);
        }
        bytes[at..at + ENTRY_BYTES].copy_from_slice(bytemuck::bytes_of(e));
    }
    let mut header: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_BYTES]);
    header.checksum = header_checksum(&header, &bytes[HEADER_BYTES..first_section()]);
    bytes[..HEADER_BYTES].copy_from_slice(bytemuck::bytes_of(&header));
}
