//! The `.ldb` file: a lattice outcome database that is written once, atomically, and then mapped
//! and used in place by every reader.
//!
//! Layout (little-endian; see `../shared/design.md`):
//!
//! ```text
//! offset 0    Header (128 bytes): magic, format version, K, M, counts, D, epsilon, generation,
//!             section count, CRC-32 of the header and section table
//! offset 128  section table: one 32-byte entry per section (kind, CRC-32, offset, length)
//! ...         sections, each starting on a 64-byte boundary:
//!             directions f64[N K] | corners u32[C K] | inverse f64[C K K] | neighbours u32[C K]
//!             | start u32[N] | guide u32[2K g^(K-1)] | scales f64[K] | flags u32[S]
//!             | outputs f64[S M] | radii f64[N] | metadata (JSON, serde)
//! ```
//!
//! Samples: index 0 is the origin (shared by every ray); sample `i` (1-based radial step) of
//! direction `k` is at `1 + k * steps + (i - 1)`, at scaled radius `i * epsilon`.
//!
//! Reading validates everything before anything is used: a truncated, corrupted, foreign or
//! future-version file is refused with an error that names the problem and where it is, never a
//! panic. The mapping is only ever of a complete file, because writers never modify a file in
//! place: [`write_atomic`] writes a temporary file beside the target, syncs it and renames it over.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use bytemuck::{Pod, Zeroable};
use memmap2::Mmap;
use serde::{Deserialize, Serialize};

use crate::cells::{Cells, CellsRef};
use crate::lattice::{Family, MAX_DIMS, MIN_DIMS};
use crate::subtask::{ErrorAxis, OutputAxis};

/// The first eight bytes of every database file.
pub const MAGIC: [u8; 8] = *b"LATTICDB";
/// The format version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// Alignment of every section: a cache line, and more than any element type needs.
pub const SECTION_ALIGN: usize = 64;

/// The fixed header at the start of the file.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
struct Header {
    magic: [u8; 8],
    version: u32,
    /// Bytes of header plus section table.
    header_bytes: u32,
    dims: u32,
    outputs: u32,
    directions: u32,
    cells: u32,
    radial_steps: u32,
    guide_resolution: u32,
    section_count: u32,
    /// CRC-32 of the header (with this field zero) and the section table.
    checksum: u32,
    max_radius: f64,
    epsilon: f64,
    generation: u64,
    reserved: [u64; 8],
}

const HEADER_BYTES: usize = std::mem::size_of::<Header>();

/// One entry of the section table.
#[repr(C)]
#[derive(Debug, Clone, Copy, Pod, Zeroable, PartialEq)]
struct SectionEntry {
    kind: u32,
    checksum: u32,
    offset: u64,
    length: u64,
    reserved: u64,
}

const ENTRY_BYTES: usize = std::mem::size_of::<SectionEntry>();

/// The sections of a database file, in file order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Section {
    /// Unit directions, f64.
    Directions = 1,
    /// Cell corner indices, u32.
    Corners = 2,
    /// Inverse corner matrices, f64.
    Inverse = 3,
    /// Facet adjacency, u32.
    Neighbours = 4,
    /// A start cell per direction, u32.
    Start = 5,
    /// Cube-map guide, u32.
    Guide = 6,
    /// Physical units per lattice unit of each error coordinate, f64.
    Scales = 7,
    /// Status flags per sample, u32.
    Flags = 8,
    /// Output error per sample, f64.
    Outputs = 9,
    /// Success radius per direction (scaled units), f64.
    Radii = 10,
    /// The metadata record, JSON.
    Metadata = 11,
}

const SECTIONS: [Section; 11] = [
    Section::Directions,
    Section::Corners,
    Section::Inverse,
    Section::Neighbours,
    Section::Start,
    Section::Guide,
    Section::Scales,
    Section::Flags,
    Section::Outputs,
    Section::Radii,
    Section::Metadata,
];

impl Section {
    /// A readable name for error messages.
    pub fn name(self) -> &'static str {
        match self {
            Section::Directions => "directions",
            Section::Corners => "corners",
            Section::Inverse => "inverse matrices",
            Section::Neighbours => "neighbours",
            Section::Start => "start cells",
            Section::Guide => "guide",
            Section::Scales => "scales",
            Section::Flags => "sample flags",
            Section::Outputs => "sample outputs",
            Section::Radii => "success radii",
            Section::Metadata => "metadata",
        }
    }
}

/// What went wrong with a database file. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DbError {
    /// The file could not be opened, read, written or renamed.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Shorter than a header.
    #[error("{path}: truncated: {len} bytes, shorter than the {HEADER_BYTES}-byte header")]
    TooShort {
        /// The file.
        path: PathBuf,
        /// Its length.
        len: u64,
    },
    /// Not a latticedb file.
    #[error("{path}: not a latticedb database (bad magic bytes {found:02x?})")]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// The first eight bytes.
        found: [u8; 8],
    },
    /// Written by a newer (or unknown) format version.
    #[error("{path}: format version {found} is not supported (this build reads version {FORMAT_VERSION}); upgrade latticedb")]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
    },
    /// Header fields that contradict each other or the file.
    #[error("{path}: corrupt header: {detail}")]
    BadHeader {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A section lies (partly) outside the file: the file was cut short.
    #[error(
        "{path}: truncated: section {section} needs bytes {offset}..{end} but the file has {len}"
    )]
    Truncated {
        /// The file.
        path: PathBuf,
        /// The section.
        section: &'static str,
        /// Where it starts.
        offset: u64,
        /// Where it ends.
        end: u64,
        /// File length.
        len: u64,
    },
    /// A section's bytes do not match its checksum.
    #[error("{path}: section {section} at offset {offset} is corrupted (checksum mismatch)")]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The section.
        section: &'static str,
        /// Where it starts.
        offset: u64,
    },
    /// Content that passed the checksum but breaks an invariant (a bug in the writer).
    #[error("{path}: section {section} is invalid: {detail}")]
    BadContent {
        /// The file.
        path: PathBuf,
        /// The section.
        section: &'static str,
        /// What is wrong.
        detail: String,
    },
    /// The contents to be written are inconsistent.
    #[error("cannot write database: {0}")]
    Inconsistent(String),
}

/// The metadata record: what the database is, how it was made, and how to reproduce it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Metadata {
    /// The subtask's name (`star-3d`, `grasp-2d`, ...).
    pub subtask: String,
    /// The subtask's parameters, as it reports them.
    pub subtask_parameters: serde_json::Value,
    /// Error coordinates: names, units and scales.
    pub error_axes: Vec<ErrorAxis>,
    /// Output coordinates: names and units.
    pub output_axes: Vec<OutputAxis>,
    /// The lattice construction.
    pub lattice: Family,
    /// Jitter applied before triangulating (0 when none).
    pub hull_jitter: f64,
    /// Radial step, scaled lattice units.
    pub epsilon: f64,
    /// Maximal sampled radius D, scaled lattice units.
    pub max_radius: f64,
    /// Simulator settings (physics parameters), if any.
    pub simulator: serde_json::Value,
    /// Number of samples (origin included).
    pub samples: u64,
    /// Creation time, seconds since the Unix epoch.
    pub created_unix_s: u64,
    /// Generation: 1 for a fresh build, incremented by each refinement.
    pub generation: u64,
    /// The refinement history and state (`latticedb refine`, `serve --refine`); absent in a
    /// database that was never refined (and then not written, so such files stay unchanged).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub refinement: Option<crate::sampler::Refinement>,
}

/// Everything a database file holds, owned: what a build produces and [`write_atomic`] writes.
#[derive(Debug, Clone)]
pub struct Contents {
    /// Metadata record.
    pub metadata: Metadata,
    /// The triangulated lattice.
    pub cells: Cells,
    /// Radial steps per direction (`ceil(D / epsilon)`).
    pub radial_steps: u32,
    /// Status flags per sample (`1 + N * steps`).
    pub flags: Vec<u32>,
    /// Output errors per sample (`(1 + N * steps) * M`).
    pub outputs: Vec<f64>,
    /// Success radius per direction, scaled units.
    pub radii: Vec<f64>,
}

impl Contents {
    /// An owned copy of a mapped database: the starting point of a new generation.
    pub fn from_database(db: &Database) -> Contents {
        Contents {
            metadata: db.metadata().clone(),
            cells: Cells::from_ref(&db.cells(), db.metadata().hull_jitter),
            radial_steps: db.radial_steps() as u32,
            flags: db.flags().to_vec(),
            outputs: db.outputs().to_vec(),
            radii: db.radii().to_vec(),
        }
    }
}

fn padding(len: usize) -> usize {
    (SECTION_ALIGN - len % SECTION_ALIGN) % SECTION_ALIGN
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
    check(contents.flags.len() == samples, "one flag word per sample")?;
    check(
        contents.outputs.len() == samples * m,
        "M outputs per sample",
    )?;
    check(contents.radii.len() == n, "one radius per direction")?;
    check(
        contents.metadata.samples == samples as u64,
        "metadata sample count",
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
    match serde_json::from_slice::<Metadata>(&metadata) {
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

    let payloads: [&[u8]; 11] = [
        bytemuck::cast_slice(view.directions),
        bytemuck::cast_slice(view.corners),
        bytemuck::cast_slice(view.inverse),
        bytemuck::cast_slice(view.neighbours),
        bytemuck::cast_slice(view.start),
        bytemuck::cast_slice(view.guide),
        bytemuck::cast_slice(&scales),
        bytemuck::cast_slice(&contents.flags),
        bytemuck::cast_slice(&contents.outputs),
        bytemuck::cast_slice(&contents.radii),
        &metadata,
    ];
    let table_end = HEADER_BYTES + ENTRY_BYTES * SECTIONS.len();
    let mut offset = table_end + padding(table_end);
    let mut entries = Vec::with_capacity(SECTIONS.len());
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
        header_bytes: table_end as u32,
        dims: k as u32,
        outputs: m as u32,
        directions: n as u32,
        cells: view.len() as u32,
        radial_steps: contents.radial_steps,
        guide_resolution: view.guide_resolution,
        section_count: SECTIONS.len() as u32,
        checksum: 0,
        max_radius: contents.metadata.max_radius,
        epsilon: contents.metadata.epsilon,
        generation: contents.metadata.generation,
        reserved: [0; 8],
    };
    let mut table: Vec<u8> = bytemuck::cast_slice(&entries).to_vec();
    table.resize(table.len() + padding(table_end), 0);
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

fn header_checksum(header: &Header, table: &[u8]) -> u32 {
    let mut h = *header;
    h.checksum = 0;
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(bytemuck::bytes_of(&h));
    hasher.update(table);
    hasher.finalize()
}

/// Writes `contents` to `path` atomically: a temporary file in the same directory, fsync, rename
/// over the target, fsync of the directory. Readers of the old file keep their mapping; a crash
/// leaves either the old or the new file, never a mix.
pub fn write_atomic(path: &Path, contents: &Contents) -> Result<(), DbError> {
    let bytes = encode(contents)?;
    write_bytes_atomic(path, &bytes)
}

/// The atomic replace of [`write_atomic`] for any bytes (checkpoints use it too).
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), DbError> {
    let io = |source| DbError::Io {
        path: path.to_path_buf(),
        source,
    };
    let dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| DbError::Inconsistent(format!("{} is not a file path", path.display())))?;
    let tmp = dir.join(format!(
        ".{}.tmp-{}",
        name.to_string_lossy(),
        std::process::id()
    ));
    let result = (|| {
        let mut file = File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        fs::rename(&tmp, path)?;
        if let Ok(d) = File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = fs::remove_file(&tmp);
    }
    result.map_err(io)
}

/// A validated, memory-mapped database. All accessors are zero-copy views into the mapping.
#[derive(Debug)]
pub struct Database {
    path: PathBuf,
    map: Mmap,
    header: Header,
    ranges: [(usize, usize); 11],
    metadata: Metadata,
}

impl Database {
    /// Maps and validates the file at `path`.
    pub fn open(path: impl AsRef<Path>) -> Result<Database, DbError> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|source| DbError::Io {
            path: path.clone(),
            source,
        })?;
        // SAFETY: the file is mapped read-only. Writers never modify database files in place
        // (they rename a new file over the old one), so the mapped bytes do not change under us.
        let map = unsafe { Mmap::map(&file) }.map_err(|source| DbError::Io {
            path: path.clone(),
            source,
        })?;
        Database::from_map(path, map)
    }

    fn from_map(path: PathBuf, map: Mmap) -> Result<Database, DbError> {
        let (header, ranges) = parse(&path, &map)?;
        let meta_bytes = &map[ranges[10].0..ranges[10].1];
        let metadata: Metadata =
            serde_json::from_slice(meta_bytes).map_err(|e| DbError::BadContent {
                path: path.clone(),
                section: Section::Metadata.name(),
                detail: e.to_string(),
            })?;
        let db = Database {
            path,
            map,
            header,
            ranges,
            metadata,
        };
        db.validate_content()?;
        Ok(db)
    }

    fn bad(&self, section: Section, detail: impl Into<String>) -> DbError {
        DbError::BadContent {
            path: self.path.clone(),
            section: section.name(),
            detail: detail.into(),
        }
    }

    fn validate_content(&self) -> Result<(), DbError> {
        let h = &self.header;
        let k = h.dims as usize;
        let meta = &self.metadata;
        if meta.error_axes.len() != k || meta.output_axes.len() != h.outputs as usize {
            return Err(self.bad(
                Section::Metadata,
                "axes do not match the header's dimensions",
            ));
        }
        if meta.samples != self.sample_count() as u64 || meta.generation != h.generation {
            return Err(self.bad(
                Section::Metadata,
                "sample count or generation differ from the header",
            ));
        }
        if meta.epsilon.to_bits() != h.epsilon.to_bits()
            || meta.max_radius.to_bits() != h.max_radius.to_bits()
        {
            return Err(self.bad(Section::Metadata, "epsilon or D differ from the header"));
        }
        for (axis, scale) in meta.error_axes.iter().zip(self.scales()) {
            if !(scale.is_finite() && *scale > 0.0)
                || axis.physical_per_lattice_unit.to_bits() != scale.to_bits()
            {
                return Err(self.bad(
                    Section::Scales,
                    format!("scale of axis {} is invalid", axis.name),
                ));
            }
        }
        self.cells()
            .validate()
            .map_err(|detail| self.bad(Section::Corners, detail))?;
        if let Some(i) = self.outputs().iter().position(|x| !x.is_finite()) {
            return Err(self.bad(
                Section::Outputs,
                format!(
                    "sample {} has a non-finite output",
                    i / h.outputs.max(1) as usize
                ),
            ));
        }
        if let Some(i) = self
            .radii()
            .iter()
            .position(|r| !(*r >= 0.0 && *r <= h.max_radius))
        {
            return Err(self.bad(
                Section::Radii,
                format!("radius of direction {i} is outside [0, D]"),
            ));
        }
        Ok(())
    }

    fn slice<T: Pod>(&self, section: Section) -> &[T] {
        let (start, end) = self.ranges[section as usize - 1];
        // Validated at open: in bounds, 64-byte aligned (the mapping is page aligned), a whole
        // number of elements.
        bytemuck::cast_slice(&self.map[start..end])
    }

    /// The file this database was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }
    /// The metadata record.
    pub fn metadata(&self) -> &Metadata {
        &self.metadata
    }
    /// Error dimension K.
    pub fn dims(&self) -> usize {
        self.header.dims as usize
    }
    /// Output dimension M.
    pub fn output_dims(&self) -> usize {
        self.header.outputs as usize
    }
    /// Number of lattice directions N.
    pub fn direction_count(&self) -> usize {
        self.header.directions as usize
    }
    /// Radial steps per direction.
    pub fn radial_steps(&self) -> usize {
        self.header.radial_steps as usize
    }
    /// Number of samples, the origin included.
    pub fn sample_count(&self) -> usize {
        1 + self.direction_count() * self.radial_steps()
    }
    /// Radial step epsilon, scaled units.
    pub fn epsilon(&self) -> f64 {
        self.header.epsilon
    }
    /// Maximal radius D, scaled units.
    pub fn max_radius(&self) -> f64 {
        self.header.max_radius
    }
    /// Generation number.
    pub fn generation(&self) -> u64 {
        self.header.generation
    }
    /// The triangulation, zero-copy.
    pub fn cells(&self) -> CellsRef<'_> {
        CellsRef {
            dims: self.dims(),
            directions: self.slice(Section::Directions),
            corners: self.slice(Section::Corners),
            inverse: self.slice(Section::Inverse),
            neighbours: self.slice(Section::Neighbours),
            start: self.slice(Section::Start),
            guide_resolution: self.header.guide_resolution,
            guide: self.slice(Section::Guide),
        }
    }
    /// Physical units per lattice unit, per error coordinate.
    pub fn scales(&self) -> &[f64] {
        self.slice(Section::Scales)
    }
    /// Status flags per sample.
    pub fn flags(&self) -> &[u32] {
        self.slice(Section::Flags)
    }
    /// Output errors per sample, `M` per sample.
    pub fn outputs(&self) -> &[f64] {
        self.slice(Section::Outputs)
    }
    /// Success radius per direction, scaled units.
    pub fn radii(&self) -> &[f64] {
        self.slice(Section::Radii)
    }
}

/// Checks the header and section table against the file and each other, and every section's
/// bounds, alignment, element count and checksum. Returns the byte range of each section.
///
/// Every byte of the file is covered by a checksum: the header's covers the header, the table
/// and the padding after it; each section's covers its payload and the padding after it; the
/// sections are contiguous and the last one ends the file. One flipped bit anywhere is refused.
fn parse(path: &Path, bytes: &[u8]) -> Result<(Header, [(usize, usize); 11]), DbError> {
    let path_buf = || path.to_path_buf();
    let len = bytes.len() as u64;
    if bytes.len() < HEADER_BYTES {
        return Err(DbError::TooShort {
            path: path_buf(),
            len,
        });
    }
    let header: Header = bytemuck::pod_read_unaligned(&bytes[..HEADER_BYTES]);
    if header.magic != MAGIC {
        return Err(DbError::BadMagic {
            path: path_buf(),
            found: header.magic,
        });
    }
    if header.version != FORMAT_VERSION {
        return Err(DbError::UnsupportedVersion {
            path: path_buf(),
            found: header.version,
        });
    }
    let bad_header = |detail: String| DbError::BadHeader {
        path: path_buf(),
        detail,
    };
    let table_end = HEADER_BYTES + ENTRY_BYTES * SECTIONS.len();
    if header.section_count as usize != SECTIONS.len() || header.header_bytes as usize != table_end
    {
        return Err(bad_header(format!(
            "{} sections in {} header bytes (expected {} in {table_end})",
            header.section_count,
            header.header_bytes,
            SECTIONS.len()
        )));
    }
    let first_section = table_end + padding(table_end);
    if bytes.len() < first_section {
        return Err(DbError::Truncated {
            path: path_buf(),
            section: "section table",
            offset: HEADER_BYTES as u64,
            end: first_section as u64,
            len,
        });
    }
    let table = &bytes[HEADER_BYTES..first_section];
    if header_checksum(&header, table) != header.checksum {
        return Err(bad_header("header checksum mismatch".into()));
    }
    let (k, m, n, c) = (
        header.dims as u64,
        header.outputs as u64,
        header.directions as u64,
        header.cells as u64,
    );
    if !(MIN_DIMS as u64..=MAX_DIMS as u64).contains(&k) || m > 64 || n <= k || c == 0 {
        return Err(bad_header(format!(
            "implausible sizes: K={k}, M={m}, N={n}, cells={c}"
        )));
    }
    if !(header.epsilon.is_finite()
        && header.epsilon > 0.0
        && header.max_radius.is_finite()
        && header.max_radius > 0.0)
    {
        return Err(bad_header(
            "epsilon and D must be finite and positive".into(),
        ));
    }
    if header.guide_resolution == 0 || header.guide_resolution > 64 {
        return Err(bad_header(format!(
            "guide resolution {}",
            header.guide_resolution
        )));
    }
    let samples = 1 + n * header.radial_steps as u64;
    let guide = crate::cells::guide_len(k as usize, header.guide_resolution) as u64;
    let expected: [Option<u64>; 11] = [
        Some(n * k * 8),
        Some(c * k * 4),
        Some(c * k * k * 8),
        Some(c * k * 4),
        Some(n * 4),
        Some(guide * 4),
        Some(k * 8),
        Some(samples * 4),
        Some(samples * m * 8),
        Some(n * 8),
        None,
    ];
    let mut ranges = [(0usize, 0usize); 11];
    let mut next = first_section as u64;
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
        if let Some(want) = expected[i] {
            if entry.length != want {
                return Err(bad_header(format!(
                    "section {} has {} bytes, the header implies {want}",
                    section.name(),
                    entry.length
                )));
            }
        }
        let end = entry
            .offset
            .checked_add(entry.length)
            .filter(|e| *e <= u64::MAX / 2);
        let end = end.ok_or_else(|| bad_header("section length overflows".into()))?;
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
        if crc32fast::hash(&bytes[entry.offset as usize..padded_end as usize]) != entry.checksum {
            return Err(DbError::Checksum {
                path: path_buf(),
                section: section.name(),
                offset: entry.offset,
            });
        }
        ranges[i] = (entry.offset as usize, end as usize);
        next = padded_end;
    }
    if next != len {
        return Err(bad_header(format!(
            "{} bytes after the last section",
            len - next
        )));
    }
    Ok((header, ranges))
}
