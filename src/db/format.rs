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

use super::DbError;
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
