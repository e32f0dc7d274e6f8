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

mod database;
mod encode;
mod files;
pub mod format;
pub mod metadata;
pub mod refinement;
mod snapshot;
mod table;
pub mod upgrade;

use std::path::{Path, PathBuf};

use crate::cells::Cells;
use crate::radial::{RadialSchedule, Rays, SampleLayout};
use crate::subtask::StatusFlags;

pub use database::Database;

/// Checks that `prefix`, the start of a file of `len` bytes, is a header and section table that
/// describe exactly `len` bytes (magic, version, checksum, sections tiling the file): what a
/// reader can check before it copies the rest. `label` names the file in errors.
pub fn check_prefix(label: &Path, prefix: &[u8], len: u64) -> Result<(), DbError> {
    table::read_table(label, prefix, len).map(|_| ())
}
pub use encode::encode;
pub use files::{check_writable, open_regular, stamp, write_atomic, write_bytes_atomic, FileStamp};
pub use format::{Section, FORMAT_VERSION, MAGIC, SECTION_ALIGN};
pub use metadata::Metadata;
pub use refinement::{Refinement, RefinementRound};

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
    /// An input that is too large or malformed as text (see [`crate::input`]).
    #[error(transparent)]
    Input(crate::input::InputError),
}

impl From<crate::input::InputError> for DbError {
    fn from(e: crate::input::InputError) -> DbError {
        use crate::input::InputError;
        match e {
            InputError::Io { path, error } => DbError::Io { path, error },
            InputError::NotAFile { path, kind } => DbError::NotAFile { path, kind },
            other => DbError::Input(other),
        }
    }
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
