//! The resumable build's checkpoint: an append-only JSON-lines file next to the output.
//!
//! Line 1 is a [`CheckpointHeader`] identifying the build (subtask and parameters, lattice,
//! schedule, a checksum of the triangulated directions, the creation time); every further line
//! is one finished sample, `{"i": index, "f": flags, "y": [e_y...]}`, written with a single
//! `write` call as soon as the sample is done, so a crash or Ctrl-C loses at most the samples in
//! flight. JSON keeps the file inspectable, and serde_json (with its `float_roundtrip` feature,
//! enabled in Cargo.toml) prints and parses every f64 so that it comes back with the same bits
//! so a resumed build is byte-identical to an uninterrupted one.
//!
//! A kill can tear only the last line: on resume a torn last line is cut off; damage anywhere
//! else is reported (with its line number) instead of being guessed around.

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde::{Deserialize, Serialize};

use crate::lattice::Family;

/// The file format tag of line 1.
pub const CHECKPOINT_FORMAT: &str = "latticedb-checkpoint";
/// The version of the checkpoint format.
pub const CHECKPOINT_VERSION: u32 = 1;
/// The checkpoint is fsynced at most this often (a kill loses nothing the kernel has; a power
/// cut loses at most this much work).
const SYNC_INTERVAL: Duration = Duration::from_secs(1);

/// What identifies a build: a checkpoint is only resumed by the same build.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CheckpointHeader {
    /// Always [`CHECKPOINT_FORMAT`].
    pub format: String,
    /// Always [`CHECKPOINT_VERSION`].
    pub version: u32,
    /// Subtask name.
    pub subtask: String,
    /// Subtask parameters.
    pub subtask_parameters: serde_json::Value,
    /// Lattice family and parameters.
    pub lattice: Family,
    /// CRC-32 of the triangulated (jittered) direction coordinates.
    pub directions_crc: u32,
    /// Error dimension K.
    pub dims: usize,
    /// Output dimension M.
    pub output_dims: usize,
    /// Radial step.
    pub epsilon: f64,
    /// Maximal radius D.
    pub max_radius: f64,
    /// Total samples of the build.
    pub samples: u64,
    /// When the build first started (kept across resumptions).
    pub created_unix_s: u64,
}

/// One finished sample.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Record {
    i: u64,
    f: u32,
    y: Vec<f64>,
}

/// Why a checkpoint cannot be used.
#[derive(Debug, thiserror::Error)]
pub enum CheckpointError {
    /// Reading or writing failed.
    #[error("checkpoint {}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        error: std::io::Error,
    },
    /// The file belongs to another build.
    #[error("checkpoint {path} belongs to a different build ({field} differs); delete it to start over, or choose another output file")]
    Mismatch {
        /// The file.
        path: PathBuf,
        /// The first differing field.
        field: &'static str,
    },
    /// The file is damaged before its last line.
    #[error("checkpoint {path} is damaged at line {line}: {detail}; delete it to start over")]
    Corrupt {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        detail: String,
    },
}

/// An open checkpoint, appending finished samples.
#[derive(Debug)]
pub struct Checkpoint {
    path: PathBuf,
    file: File,
    last_sync: Instant,
}

/// Samples already finished, by index: `(flags, e_y)`.
pub type Finished = Vec<Option<(u32, Vec<f64>)>>;

impl CheckpointHeader {
    /// The header of a build of `subtask` on `set`'s `cells` with `schedule`, created now.
    pub fn of(
        subtask: &dyn crate::subtask::Subtask,
        set: &crate::lattice::DirectionSet,
        cells: &crate::cells::Cells,
        schedule: crate::radial::RadialSchedule,
    ) -> CheckpointHeader {
        let layout =
            crate::radial::SampleLayout::new(cells.as_ref().direction_count(), schedule.steps());
        CheckpointHeader {
            format: CHECKPOINT_FORMAT.to_string(),
            version: CHECKPOINT_VERSION,
            subtask: subtask.name().to_string(),
            subtask_parameters: subtask.parameters(),
            lattice: set.family(),
            directions_crc: crc32fast::hash(bytemuck::cast_slice(cells.directions())),
            dims: set.dims(),
            output_dims: subtask.output_dims(),
            epsilon: schedule.epsilon,
            max_radius: schedule.max_radius,
            samples: layout.samples() as u64,
            created_unix_s: crate::db::metadata::creation_time(),
        }
    }
}

impl Checkpoint {
    /// The checkpoint path used for an output file: `out.ldb` -> `out.ldb.ckpt`.
    pub fn path_for(out: &Path) -> PathBuf {
        let mut name = out.as_os_str().to_owned();
        name.push(".ckpt");
        PathBuf::from(name)
    }

    /// Opens the checkpoint at `path` and returns the samples it holds, or creates it with
    /// `header` if it does not exist. An existing checkpoint must have been written by the same
    /// build (everything in the header but the creation time must match); its creation time is
    /// returned in the header so that the resumed build records when the build first started.
    pub fn open(
        path: &Path,
        header: &CheckpointHeader,
    ) -> Result<(Checkpoint, CheckpointHeader, Finished), CheckpointError> {
        let io = |error| CheckpointError::Io {
            path: path.to_path_buf(),
            error,
        };
        let samples = header.samples as usize;
        if !path.exists() {
            let mut file = File::create(path).map_err(io)?;
            let mut line = serde_json::to_vec(header).expect("header serialises");
            line.push(b'\n');
            file.write_all(&line).map_err(io)?;
            file.sync_all().map_err(io)?;
            let checkpoint = Checkpoint {
                path: path.to_path_buf(),
                file,
                last_sync: Instant::now(),
            };
            return Ok((checkpoint, header.clone(), vec![None; samples]));
        }
        // A checkpoint is our own file beside the output: regular, and at most about the
        // size of the samples' records (bounded like any input).
        let text = crate::input::read_bytes(path, crate::input::MAX_FILE_BYTES).map_err(|e| {
            CheckpointError::Corrupt {
                path: path.to_path_buf(),
                line: 0,
                detail: e.to_string(),
            }
        })?;
        let (stored, finished, good_len) = read_records(path, header, &text)?;
        let file = OpenOptions::new().write(true).open(path).map_err(io)?;
        // Cut a torn last line so that new records start on a fresh line.
        file.set_len(good_len as u64).map_err(io)?;
        let mut file = file;
        use std::io::Seek;
        file.seek(std::io::SeekFrom::End(0)).map_err(io)?;
        let checkpoint = Checkpoint {
            path: path.to_path_buf(),
            file,
            last_sync: Instant::now(),
        };
        Ok((checkpoint, stored, finished))
    }

    /// Appends one finished sample (one `write` call, so a kill cannot interleave two records).
    pub fn record(
        &mut self,
        index: usize,
        flags: u32,
        output: &[f64],
    ) -> Result<(), CheckpointError> {
        let mut line = serde_json::to_vec(&Record {
            i: index as u64,
            f: flags,
            y: output.to_vec(),
        })
        .expect("record serialises");
        line.push(b'\n');
        let io = |error| CheckpointError::Io {
            path: self.path.clone(),
            error,
        };
        self.file.write_all(&line).map_err(io)?;
        if self.last_sync.elapsed() >= SYNC_INTERVAL {
            self.file.sync_data().map_err(io)?;
            self.last_sync = Instant::now();
        }
        Ok(())
    }

    /// Flushes everything to disk.
    pub fn sync(&mut self) -> Result<(), CheckpointError> {
        self.file.sync_data().map_err(|error| CheckpointError::Io {
            path: self.path.clone(),
            error,
        })
    }

    /// Deletes the checkpoint: call once the database it fed is safely written.
    pub fn remove(self) -> Result<(), CheckpointError> {
        std::fs::remove_file(&self.path).map_err(|error| CheckpointError::Io {
            path: self.path.clone(),
            error,
        })
    }
}

fn check_same(
    path: &Path,
    want: &CheckpointHeader,
    got: &CheckpointHeader,
) -> Result<(), CheckpointError> {
    let field = if got.format != CHECKPOINT_FORMAT || got.version != CHECKPOINT_VERSION {
        Some("format version")
    } else if got.subtask != want.subtask {
        Some("subtask")
    } else if got.subtask_parameters != want.subtask_parameters {
        Some("subtask parameters")
    } else if got.lattice != want.lattice {
        Some("lattice")
    } else if got.directions_crc != want.directions_crc || got.dims != want.dims {
        Some("directions")
    } else if got.output_dims != want.output_dims {
        Some("output dimension")
    } else if got.epsilon.to_bits() != want.epsilon.to_bits() {
        Some("epsilon")
    } else if got.max_radius.to_bits() != want.max_radius.to_bits() {
        Some("max radius")
    } else if got.samples != want.samples {
        Some("sample count")
    } else {
        None
    };
    match field {
        None => Ok(()),
        Some(field) => Err(CheckpointError::Mismatch {
            path: path.to_path_buf(),
            field,
        }),
    }
}

/// The header and the finished samples of a checkpoint's `text`, and the length of its
/// complete lines (a torn last line, which a kill mid-write leaves, is dropped).
fn read_records(
    path: &Path,
    header: &CheckpointHeader,
    text: &[u8],
) -> Result<(CheckpointHeader, Finished, usize), CheckpointError> {
    let samples = header.samples as usize;
    let corrupt = |line: usize, detail: String| CheckpointError::Corrupt {
        path: path.to_path_buf(),
        line,
        detail,
    };
    let mut lines = text.split_inclusive(|&b| b == b'\n');
    let first = lines.next().unwrap_or_default();
    let stored: CheckpointHeader = serde_json::from_slice(first)
        .map_err(|e| corrupt(1, format!("not a checkpoint header ({e})")))?;
    check_same(path, header, &stored)?;
    let mut finished: Finished = vec![None; samples];
    let mut good_len = first.len();
    let lines: Vec<&[u8]> = lines.collect();
    for (n, line) in lines.iter().enumerate() {
        let number = n + 2;
        let last = n + 1 == lines.len();
        let parsed = if line.ends_with(b"\n") {
            serde_json::from_slice::<Record>(line).map_err(|e| e.to_string())
        } else {
            Err("incomplete line".to_string())
        };
        let record = match parsed {
            Ok(r) => r,
            // A kill mid-write tears the last line only: drop it.
            Err(_) if last => break,
            Err(e) => return Err(corrupt(number, e)),
        };
        let index = record.i as usize;
        if index >= samples {
            return Err(corrupt(number, format!("sample {index} out of range")));
        }
        if record.y.len() != header.output_dims || record.y.iter().any(|v| !v.is_finite()) {
            return Err(corrupt(number, format!("bad output {:?}", record.y)));
        }
        match &finished[index] {
            Some(prev) if *prev != (record.f, record.y.clone()) => {
                return Err(corrupt(
                    number,
                    format!("sample {index} recorded twice, differently"),
                ));
            }
            _ => finished[index] = Some((record.f, record.y)),
        }
        good_len += line.len();
    }
    Ok((stored, finished, good_len))
}
