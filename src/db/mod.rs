//! The `.ldb` file: a lattice outcome database that is written once, atomically, and then read
//! into a private, read-only snapshot and used in place by every reader.
//!
//! The bytes are described in [`format`](mod@format) (format version 5); the metadata record in
//! [`metadata`]; files of versions 1 to 4 are read only by [`upgrade`] (`latticedb upgrade FILE`).
//!
//! Reading ([`Database::open`]) never trusts the file:
//! - only a regular file is opened (a FIFO, device, socket or directory is refused at once with
//!   what it is, and the open itself cannot block);
//! - the header and section table are checked first, and the length they imply must be the
//!   file's real length, before anything else is read;
//! - the whole file is then copied into anonymous memory of this process and made read-only:
//!   writing the file in place (`cp new.ldb served.ldb` does that), truncating or deleting it
//!   afterwards cannot change or take away what a reader uses (no SIGBUS, no torn answers). A
//!   change *while* the copy is taken is caught by the checksums or the length check. The cost
//!   is one copy: the file's size in memory, rounded up to 2 MiB for a file of 2 MiB or more
//!   so that it can sit on huge pages (see `Snapshot`; 6D/1004: see `benches/locate.rs`), and
//!   the time to read it;
//! - every section's checksum, then the content's invariants (the cells' structure and geometry,
//!   the rays' boundaries, the radial grid against D and epsilon, the metadata against the
//!   header) are checked before a [`Database`] exists; its accessors never fail.
//!
//! Writers never modify a file in place: [`write_atomic`] writes a temporary file beside the
//! target, syncs it and renames it over.

pub mod format;
pub mod metadata;
pub mod refinement;
pub mod upgrade;

use std::fs::{self, File};
use std::io::{Read, Write};
use std::path::{Path, PathBuf};

use bytemuck::Pod;
use memmap2::{Mmap, MmapMut};

use crate::cells::{Cells, CellsRef};
use crate::radial::{Boundary, RadialSchedule, Rays, RaysRef, SampleLayout};
use crate::subtask::StatusFlags;

pub use format::{encode, Section, FORMAT_VERSION, MAGIC, SECTION_ALIGN};
pub use metadata::Metadata;
pub use refinement::{Refinement, RefinementRound};

use format::Plan;

/// What went wrong with a database file. Every variant names the file.
#[derive(Debug, thiserror::Error)]
pub enum DbError {
    /// The file could not be opened, read, written or renamed.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        error: std::io::Error,
    },
    /// The path exists but is not a regular file.
    #[error("{}: not a database file but {kind}", path.display())]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is ("a directory", "a FIFO", ...).
        kind: &'static str,
    },
    /// Shorter than a header.
    #[error("{}: truncated: {len} bytes, shorter than the header", path.display())]
    TooShort {
        /// The file.
        path: PathBuf,
        /// Its length.
        len: u64,
    },
    /// Not a latticedb file.
    #[error("{}: not a latticedb database (bad magic bytes {found:02x?})", path.display())]
    BadMagic {
        /// The file.
        path: PathBuf,
        /// The first eight bytes.
        found: [u8; 8],
    },
    /// Written by another format version.
    #[error("{}: {}", path.display(), version_advice(*found))]
    UnsupportedVersion {
        /// The file.
        path: PathBuf,
        /// The version in the file.
        found: u32,
    },
    /// Header fields that contradict each other or the file.
    #[error("{}: corrupt header: {detail}", path.display())]
    BadHeader {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// A section lies (partly) outside the file: the file was cut short.
    #[error(
        "{}: truncated: section {section} needs bytes {offset}..{end} but the file has {len}", path.display()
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
    #[error("{}: section {section} at offset {offset} is corrupted (checksum mismatch)", path.display())]
    Checksum {
        /// The file.
        path: PathBuf,
        /// The section.
        section: &'static str,
        /// Where it starts.
        offset: u64,
    },
    /// The file changed while it was being read (written in place, truncated or extended).
    #[error("{}: the file changed while it was being read; writers must replace it atomically (write a new file, then rename it over)", path.display())]
    Changed {
        /// The file.
        path: PathBuf,
    },
    /// Content that passed the checksum but breaks an invariant (a bug in the writer, or a
    /// crafted file).
    #[error("{}: section {section} is invalid: {detail}", path.display())]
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

fn version_advice(found: u32) -> String {
    if (1..FORMAT_VERSION).contains(&found) {
        format!(
            "written in format version {found} (this build reads version {FORMAT_VERSION}); convert it \
             with `latticedb upgrade FILE` (rewrites it in place, atomically) or rebuild it"
        )
    } else {
        format!(
            "format version {found} is not supported (this build reads version \
             {FORMAT_VERSION}); upgrade latticedb"
        )
    }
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
    /// Output errors per sample (`(1 + N * steps) * M`), as stored: f32, see [`store_output`].
    pub outputs: Vec<f32>,
    /// Every ray's success boundaries.
    pub rays: Rays,
}

impl Contents {
    /// An owned copy of a mapped database: the starting point of a new generation.
    pub fn from_database(db: &Database) -> Contents {
        let rays = db.rays();
        Contents {
            metadata: db.metadata().clone(),
            cells: Cells::from_ref(&db.cells(), db.metadata().hull_jitter),
            radial_steps: db.radial_steps() as u32,
            flags: db.flags().to_vec(),
            outputs: db.outputs().to_vec(),
            rays: Rays {
                offsets: rays.offsets.to_vec(),
                boundaries: rays.boundaries.to_vec(),
            },
        }
    }

    /// The radial schedule.
    pub fn schedule(&self) -> RadialSchedule {
        RadialSchedule {
            epsilon: self.metadata.epsilon,
            max_radius: self.metadata.max_radius,
        }
    }

    /// The sample layout.
    pub fn layout(&self) -> SampleLayout {
        SampleLayout::new(
            self.cells.as_ref().direction_count(),
            self.radial_steps as usize,
        )
    }

    /// Simulations behind these contents: the refinement history's count, or (never refined)
    /// the simulated samples.
    pub fn simulations(&self) -> u64 {
        simulations(&self.flags, self.metadata.refinement.as_ref())
    }

    /// Unit scales (physical per lattice unit), one per error coordinate.
    pub fn scales(&self) -> Vec<f64> {
        self.metadata
            .error_axes
            .iter()
            .map(|a| a.physical_per_lattice_unit)
            .collect()
    }
}

/// An output error as the file stores it: rounded to the nearest f32, or `None` where it is not
/// finite or beyond f32's range (about 3.4e38), which no physical output error is.
///
/// Why f32: the outputs are the largest section after the cells (M f32 per sample against 8 M
/// bytes before format 5, a fifth of a refined 6D file) and f32's 24-bit significand is finer
/// than any simulation behind them: Rapier itself simulates in f32, and a relative rounding of
/// 6e-8 is a tenth of a nanometre on an output error of a millimetre. Interpolation still sums
/// in f64. Every writer converts here (or through [`store_outputs`]), so what a build holds in
/// memory is what it writes.
#[inline]
pub fn store_output(y: f64) -> Option<f32> {
    let stored = y as f32;
    stored.is_finite().then_some(stored)
}

/// The index of the first of `y` that [`store_output`] refuses, if any.
pub fn first_unstorable(y: &[f64]) -> Option<usize> {
    y.iter().position(|&v| store_output(v).is_none())
}

/// `y` as stored ([`store_output`]) into `out`, which the caller gives the same length; or,
/// where some value cannot be stored, the index of the first, with `out` untouched.
pub fn store_outputs(y: &[f64], out: &mut [f32]) -> Result<(), usize> {
    debug_assert_eq!(y.len(), out.len(), "one stored value per output");
    match first_unstorable(y) {
        Some(i) => Err(i),
        None => {
            for (stored, &v) in out.iter_mut().zip(y) {
                *stored = v as f32;
            }
            Ok(())
        }
    }
}

/// Simulations behind a database: its refinement history's total, or the simulated samples.
fn simulations(flags: &[u32], refinement: Option<&Refinement>) -> u64 {
    match refinement {
        Some(r) => r.total_simulations(),
        None => flags
            .iter()
            .filter(|&&f| f & StatusFlags::UNSIMULATED.0 == 0)
            .count() as u64,
    }
}

/// The size of a transparent huge page on x86_64 and most aarch64 kernels.
const HUGE_PAGE: usize = 2 << 20;

/// A snapshot's memory: private anonymous pages holding a file's `len` bytes from `start`,
/// which lies on a huge-page boundary when the file is at least a huge page long.
///
/// Why the boundary: a 6D database spans thousands of 4 KiB pages, more than the TLB holds,
/// and every walk step lands on a random one; under a VM each TLB miss is a two-level page
/// walk. The kernel backs with huge pages only the aligned 2 MiB blocks that lie wholly inside
/// a mapping, and an anonymous mapping starts wherever the kernel puts it: a 6.65 MB snapshot
/// mapped as is got two huge pages and 2.4 MB of small ones (`/proc/PID/smaps`, 2026-12-18).
/// So a large file's mapping is made one huge page longer than its length rounded up to huge
/// pages, and the file starts at the first boundary inside it. The pages before that boundary
/// are never touched (no memory), and those after the file's end fill its last huge page.
/// Only advice: where the kernel says no (THP disabled, other systems) nothing changes.
struct Snapshot {
    map: MmapMut,
    start: usize,
    len: usize,
}

impl Snapshot {
    fn new(len: usize) -> std::io::Result<Snapshot> {
        let padded = len
            .checked_next_multiple_of(HUGE_PAGE)
            .and_then(|rounded| Some((rounded, rounded.checked_add(HUGE_PAGE)?)));
        let (rounded, mapped) = match padded {
            Some(sizes) if len >= HUGE_PAGE && cfg!(target_os = "linux") => sizes,
            // Small, or so large that the padding overflows (the kernel refuses it anyway).
            _ => {
                return Ok(Snapshot {
                    map: MmapMut::map_anon(len)?,
                    start: 0,
                    len,
                })
            }
        };
        let map = MmapMut::map_anon(mapped)?;
        let start = (HUGE_PAGE - map.as_ptr() as usize % HUGE_PAGE) % HUGE_PAGE;
        #[cfg(target_os = "linux")]
        let _ = map.advise_range(memmap2::Advice::HugePage, start, rounded);
        #[cfg(not(target_os = "linux"))]
        let _ = rounded;
        Ok(Snapshot { map, start, len })
    }

    /// The file's bytes, to fill.
    fn bytes_mut(&mut self) -> &mut [u8] {
        &mut self.map[self.start..self.start + self.len]
    }

    /// Made read-only, for a [`Database`] to hold.
    fn freeze(self) -> std::io::Result<Frozen> {
        Ok(Frozen {
            map: self.map.make_read_only()?,
            start: self.start,
            len: self.len,
        })
    }
}

/// A [`Snapshot`] made read-only.
#[derive(Debug)]
struct Frozen {
    map: Mmap,
    start: usize,
    len: usize,
}

impl std::ops::Deref for Frozen {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.map[self.start..self.start + self.len]
    }
}

/// Writes `contents` to `path` atomically: a temporary file in the same directory, fsync, rename
/// over the target, fsync of the directory. Readers of the old file keep their snapshot; a crash
/// leaves either the old or the new file, never a mix.
pub fn write_atomic(path: &Path, contents: &Contents) -> Result<(), DbError> {
    let bytes = encode(contents)?;
    write_bytes_atomic(path, &bytes)
}

/// What identifies a version of a file on disk: inode, length and modification time (a
/// rename gives a new inode). Never opens the file, so a FIFO renamed over a served file cannot
/// block whoever watches it. `None` if it cannot be read.
pub fn stamp(path: &Path) -> Option<FileStamp> {
    use std::os::unix::fs::MetadataExt;
    let m = std::fs::metadata(path).ok()?;
    Some(FileStamp {
        inode: m.ino(),
        len: m.len(),
        modified_s: m.mtime(),
        modified_ns: m.mtime_nsec(),
    })
}

/// See [`stamp`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FileStamp {
    inode: u64,
    len: u64,
    modified_s: i64,
    modified_ns: i64,
}

/// Checks that `path` can be written as a file: not a directory or other non-file, and its
/// directory exists. For commands that would otherwise find out only after a long computation.
pub fn check_writable(path: &Path) -> Result<(), DbError> {
    match fs::symlink_metadata(path) {
        Ok(m) if !m.is_file() => {
            return Err(DbError::NotAFile {
                path: path.to_path_buf(),
                kind: file_kind(&m.file_type()),
            })
        }
        _ => {}
    }
    let dir = parent_dir(path);
    match fs::metadata(&dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(m) => Err(DbError::NotAFile {
            path: dir,
            kind: file_kind(&m.file_type()),
        }),
        Err(error) => Err(DbError::Io { path: dir, error }),
    }
}

fn parent_dir(path: &Path) -> PathBuf {
    match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    }
}

/// The atomic replace of [`write_atomic`] for any bytes (checkpoints use it too).
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), DbError> {
    check_writable(path)?;
    let io = |error| DbError::Io {
        path: path.to_path_buf(),
        error,
    };
    let dir = parent_dir(path);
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

/// What a non-regular file is, for messages.
pub fn file_kind(t: &std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt;
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO (named pipe)"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_symlink() {
        "a symbolic link"
    } else if t.is_file() {
        "a regular file"
    } else {
        "not a regular file"
    }
}

/// Opens `path` for reading if, and only if, it is a regular file, without blocking: the type
/// is checked before the open (opening a FIFO for reading would wait for a writer) and again
/// on the open descriptor (a FIFO renamed over the path in between is opened non-blocking and
/// refused). Returns the file and its length.
pub fn open_regular(path: &Path) -> Result<(File, u64), DbError> {
    use std::os::unix::fs::OpenOptionsExt;
    let io = |error| DbError::Io {
        path: path.to_path_buf(),
        error,
    };
    let not_a_file = |m: &fs::Metadata| DbError::NotAFile {
        path: path.to_path_buf(),
        kind: file_kind(&m.file_type()),
    };
    let before = fs::metadata(path).map_err(io)?;
    if !before.is_file() {
        return Err(not_a_file(&before));
    }
    let file = fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(io)?;
    let meta = file.metadata().map_err(io)?;
    if !meta.is_file() {
        return Err(not_a_file(&meta));
    }
    Ok((file, meta.len()))
}

/// A validated database, held in a private read-only snapshot of its file. All accessors are
/// zero-copy views into it.
#[derive(Debug)]
pub struct Database {
    path: PathBuf,
    map: Frozen,
    plan: Plan,
    metadata: Metadata,
    /// [`crate::radial::min_success_radius`] of the recorded rays, computed once at open so
    /// that a prediction at the exact origin, which any client can ask for, is O(1).
    min_success_radius: f64,
}

impl Database {
    /// Reads and validates the file at `path` (see the module documentation).
    pub fn open(path: impl AsRef<Path>) -> Result<Database, DbError> {
        let path = path.as_ref().to_path_buf();
        let (mut file, len) = open_regular(&path)?;
        let io = |error| DbError::Io {
            path: path.clone(),
            error,
        };
        let changed = || DbError::Changed { path: path.clone() };
        let mut prefix = vec![0u8; (len as usize).min(format::first_section())];
        file.read_exact(&mut prefix).map_err(|e| match e.kind() {
            std::io::ErrorKind::UnexpectedEof => changed(),
            _ => io(e),
        })?;
        let plan = format::plan(&path, &prefix, len)?;
        // The private copy: anonymous memory, filled from the file, then read-only.
        let mut snapshot = Snapshot::new(len as usize).map_err(io)?;
        let bytes = snapshot.bytes_mut();
        bytes[..prefix.len()].copy_from_slice(&prefix);
        file.read_exact(&mut bytes[prefix.len()..])
            .map_err(|e| match e.kind() {
                std::io::ErrorKind::UnexpectedEof => changed(),
                _ => io(e),
            })?;
        let mut more = [0u8; 1];
        if file.read(&mut more).map_err(io)? != 0 {
            return Err(changed());
        }
        let map = snapshot.freeze().map_err(io)?;
        format::check_sections(&path, &plan, &map)?;
        if format::plan(&path, &map[..prefix.len()], len)?.header != plan.header {
            return Err(changed());
        }
        Database::from_snapshot(path, map, plan)
    }

    /// Reads a database from `bytes` (a file's whole content) with every check of
    /// [`Database::open`]; `label` names it in errors. For tools, tests and fuzzing.
    pub fn from_bytes(label: impl AsRef<Path>, bytes: &[u8]) -> Result<Database, DbError> {
        let path = label.as_ref().to_path_buf();
        let io = |error| DbError::Io {
            path: path.clone(),
            error,
        };
        let prefix = &bytes[..bytes.len().min(format::first_section())];
        let plan = format::plan(&path, prefix, bytes.len() as u64)?;
        let mut snapshot = Snapshot::new(bytes.len()).map_err(io)?;
        snapshot.bytes_mut().copy_from_slice(bytes);
        let map = snapshot.freeze().map_err(io)?;
        format::check_sections(&path, &plan, &map)?;
        Database::from_snapshot(path, map, plan)
    }

    fn from_snapshot(path: PathBuf, map: Frozen, plan: Plan) -> Result<Database, DbError> {
        let (start, end) = plan.range(Section::Metadata);
        let metadata: Metadata =
            serde_json::from_slice(&map[start..end]).map_err(|e| DbError::BadContent {
                path: path.clone(),
                section: Section::Metadata.name(),
                detail: e.to_string(),
            })?;
        let mut db = Database {
            path,
            map,
            plan,
            metadata,
            min_success_radius: f64::INFINITY,
        };
        db.validate_content()?;
        db.min_success_radius =
            crate::radial::min_success_radius(db.origin_success(), &db.rays(), db.max_radius());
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
        let h = &self.plan.header;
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
            .map_err(|detail| self.bad(Section::Cells, detail))?;
        if let Some(i) = self.outputs().iter().position(|x| !x.is_finite()) {
            return Err(self.bad(
                Section::Outputs,
                format!(
                    "sample {} has a non-finite output",
                    i / h.outputs.max(1) as usize
                ),
            ));
        }
        self.rays()
            .validate(self.direction_count(), &self.schedule())
            .map_err(|detail| self.bad(Section::Boundaries, detail))?;
        Ok(())
    }

    fn slice<T: Pod>(&self, section: Section) -> &[T] {
        let (start, end) = self.plan.range(section);
        // Checked at open: in bounds, 64-byte aligned (the mapping is page aligned), a whole
        // number of elements.
        bytemuck::cast_slice(&self.map[start..end])
    }

    /// Payload bytes of each section, in file order (the header, the section table and the
    /// padding to each section's alignment make up the rest of [`Self::file_bytes`]): where a
    /// file's size goes.
    pub fn section_bytes(&self) -> Vec<(Section, u64)> {
        format::SECTIONS
            .iter()
            .map(|&section| {
                let (start, end) = self.plan.range(section);
                (section, (end - start) as u64)
            })
            .collect()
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
        self.plan.header.dims as usize
    }
    /// Output dimension M.
    pub fn output_dims(&self) -> usize {
        self.plan.header.outputs as usize
    }
    /// Number of lattice directions N.
    pub fn direction_count(&self) -> usize {
        self.plan.header.directions as usize
    }
    /// Radial steps per direction.
    pub fn radial_steps(&self) -> usize {
        self.plan.header.radial_steps as usize
    }
    /// Number of samples, the origin included.
    pub fn sample_count(&self) -> usize {
        self.layout().samples()
    }
    /// The sample layout.
    pub fn layout(&self) -> SampleLayout {
        SampleLayout::new(self.direction_count(), self.radial_steps())
    }
    /// The radial schedule.
    pub fn schedule(&self) -> RadialSchedule {
        RadialSchedule {
            epsilon: self.epsilon(),
            max_radius: self.max_radius(),
        }
    }
    /// Radial step epsilon, scaled units.
    pub fn epsilon(&self) -> f64 {
        self.plan.header.epsilon
    }
    /// Maximal radius D, scaled units.
    pub fn max_radius(&self) -> f64 {
        self.plan.header.max_radius
    }
    /// Generation number.
    pub fn generation(&self) -> u64 {
        self.plan.header.generation
    }
    /// Bytes of the file (and of the snapshot this database holds).
    pub fn file_bytes(&self) -> usize {
        self.map.len()
    }
    /// Simulations behind the database: the build's plus every refinement round's.
    pub fn simulations(&self) -> u64 {
        simulations(self.flags(), self.metadata.refinement.as_ref())
    }
    /// The triangulation, zero-copy.
    pub fn cells(&self) -> CellsRef<'_> {
        CellsRef {
            dims: self.dims(),
            directions: self.slice(Section::Directions),
            records: self.slice(Section::Cells),
            start: self.slice(Section::Start),
            guide_resolution: self.plan.header.guide_resolution,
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
    /// Output errors per sample, `M` per sample, as stored (see [`store_output`]).
    pub fn outputs(&self) -> &[f32] {
        self.slice(Section::Outputs)
    }
    /// Whether the simulation at the origin (no input error) succeeded.
    pub fn origin_success(&self) -> bool {
        crate::radial::origin_success(self.flags())
    }
    /// Per ray, the paper's success radius `d_k` (see [`crate::radial::success_radius`]).
    pub fn success_radii(&self) -> Vec<f64> {
        crate::radial::success_radii(self.origin_success(), &self.rays(), self.max_radius())
    }
    /// The smallest success radius of any ray (0 if the origin failed, D if no ray has a
    /// boundary), in lattice units: the conservative boundary at the exact origin. Computed
    /// once at open.
    pub fn min_success_radius(&self) -> f64 {
        self.min_success_radius
    }
    /// Every ray's success boundaries, zero-copy.
    pub fn rays(&self) -> RaysRef<'_> {
        RaysRef {
            offsets: self.slice(Section::RayOffsets),
            boundaries: self.slice::<Boundary>(Section::Boundaries),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_large_snapshot_starts_on_a_huge_page_boundary_and_holds_exactly_the_file() {
        let len = 3 * HUGE_PAGE + 12_345;
        let mut snapshot = Snapshot::new(len).unwrap();
        let bytes = snapshot.bytes_mut();
        assert_eq!(bytes.len(), len);
        if cfg!(target_os = "linux") {
            assert_eq!(bytes.as_ptr() as usize % HUGE_PAGE, 0);
        }
        for (i, b) in bytes.iter_mut().enumerate() {
            *b = i as u8;
        }
        let frozen = snapshot.freeze().unwrap();
        assert_eq!(frozen.len(), len);
        assert!(frozen.iter().enumerate().all(|(i, &b)| b == i as u8));
        // A small file is mapped as it is: the padding would cost more than its TLB entries.
        let small = Snapshot::new(4096).unwrap();
        assert_eq!((small.start, small.len, small.map.len()), (0, 4096, 4096));
        // A length whose padding would overflow is an error from the kernel, not a panic.
        assert!(Snapshot::new(usize::MAX - 10).is_err());
    }
}
