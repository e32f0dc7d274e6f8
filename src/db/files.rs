//! Files on disk: opening only regular files, without blocking; replacing a file atomically;
//! what identifies a version of a file.

use std::fs::{self, File};
use std::io::Write;
use std::path::{Path, PathBuf};

use super::{encode, Contents, DbError};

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
                kind: crate::input::file_kind(&m.file_type()),
            })
        }
        _ => {}
    }
    let dir = parent_dir(path);
    match fs::metadata(&dir) {
        Ok(m) if m.is_dir() => Ok(()),
        Ok(m) => Err(DbError::NotAFile {
            path: dir,
            kind: crate::input::file_kind(&m.file_type()),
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

/// Opens `path` for reading if, and only if, it is a regular file, without blocking (see
/// [`crate::input::open_regular`]). Returns the file and its length.
pub fn open_regular(path: &Path) -> Result<(File, u64), DbError> {
    Ok(crate::input::open_regular(path)?)
}
