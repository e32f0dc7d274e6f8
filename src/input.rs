//! Input files: everything a user hands the program to read (plans, outcome and tell lines,
//! criteria, error lists, empirical samples, databases of older formats, ground-truth caches)
//! is opened and read here, so that every surface refuses the same things with the same
//! message:
//!
//! - only a regular file is opened, without blocking (a FIFO would wait for a writer, a device
//!   such as /dev/zero never ends, a socket or a directory is no file): refused with what it is;
//! - its size is checked against a cap before anything is allocated, and counted while it is
//!   read (a file that grows while it is read is cut off at the cap, not followed forever);
//! - a line-oriented input is read a line at a time with a cap on each line, so memory follows
//!   the longest allowed line, not whatever the file holds; standard input (a pipe is fine)
//!   gets the same caps.
//!
//! Callers check the counts a file claims (a header's sample count, say) against what the
//! file's size and the program's limits allow before they allocate for them.

use std::fs::{self, File};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// The most bytes a text input may have: a gibibyte (a plan of the largest lattice with its
/// outcomes is some hundreds of megabytes).
pub const MAX_FILE_BYTES: u64 = 1 << 30;

/// The longest line a line-oriented input may have: 16 MiB, far beyond any plan, outcome,
/// request or error line (a few hundred bytes to a few kilobytes).
pub const MAX_LINE_BYTES: usize = 16 << 20;

/// Why an input could not be read.
#[derive(Debug, thiserror::Error)]
pub enum InputError {
    /// The file could not be opened or read.
    #[error("{}: {error}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        error: std::io::Error,
    },
    /// The path exists but is not a regular file.
    #[error(
        "{}: not a regular file but {kind} (inputs are read from regular files, which cannot \
         block or never end)",
        path.display()
    )]
    NotAFile {
        /// The path.
        path: PathBuf,
        /// What it is ("a directory", "a FIFO (named pipe)", ...).
        kind: &'static str,
    },
    /// Larger than the input may be.
    #[error("{}: {len} bytes or more, larger than the {limit} bytes this input may have", path.display())]
    TooLarge {
        /// The file.
        path: PathBuf,
        /// Its size (or what was read before stopping).
        len: u64,
        /// The cap.
        limit: u64,
    },
    /// A line longer than [`MAX_LINE_BYTES`].
    #[error("{} line {line}: longer than {limit} bytes (is it the right file?)", path.display())]
    LineTooLong {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// The cap.
        limit: usize,
    },
    /// A line that is not UTF-8.
    #[error("{} line {line}: not UTF-8 text", path.display())]
    NotText {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
    },
}

/// What a non-regular file is, for messages.
pub fn file_kind(t: &fs::FileType) -> &'static str {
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
pub fn open_regular(path: &Path) -> Result<(File, u64), InputError> {
    use std::os::unix::fs::OpenOptionsExt;
    let io = |error| InputError::Io {
        path: path.to_path_buf(),
        error,
    };
    let not_a_file = |m: &fs::Metadata| InputError::NotAFile {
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

/// [`open_regular`], refused beyond `limit` bytes.
pub fn open_at_most(path: &Path, limit: u64) -> Result<(File, u64), InputError> {
    let (file, len) = open_regular(path)?;
    if len > limit {
        return Err(InputError::TooLarge {
            path: path.to_path_buf(),
            len,
            limit,
        });
    }
    Ok((file, len))
}

/// The whole of a regular file of at most `limit` bytes (a file that grows past the cap while
/// it is read is refused too).
pub fn read_bytes(path: &Path, limit: u64) -> Result<Vec<u8>, InputError> {
    let (file, len) = open_at_most(path, limit)?;
    let mut bytes = Vec::with_capacity(len as usize);
    file.take(limit.saturating_add(1))
        .read_to_end(&mut bytes)
        .map_err(|error| InputError::Io {
            path: path.to_path_buf(),
            error,
        })?;
    if bytes.len() as u64 > limit {
        return Err(InputError::TooLarge {
            path: path.to_path_buf(),
            len: bytes.len() as u64,
            limit,
        });
    }
    Ok(bytes)
}

/// The whole of a regular text file of at most [`MAX_FILE_BYTES`].
pub fn read_text(path: &Path) -> Result<String, InputError> {
    read_text_at_most(path, MAX_FILE_BYTES)
}

/// The whole of a regular text file of at most `limit` bytes (a document that is small by its
/// nature, such as a success criterion, gets a cap of its own).
pub fn read_text_at_most(path: &Path, limit: u64) -> Result<String, InputError> {
    let bytes = read_bytes(path, limit)?;
    String::from_utf8(bytes).map_err(|e| {
        let before = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        InputError::NotText {
            path: path.to_path_buf(),
            line: 1 + before.iter().filter(|&&b| b == b'\n').count(),
        }
    })
}

/// The lines of a regular file of at most [`MAX_FILE_BYTES`], each at most
/// [`MAX_LINE_BYTES`].
pub fn lines(path: &Path) -> Result<Lines<BufReader<File>>, InputError> {
    let (file, _) = open_at_most(path, MAX_FILE_BYTES)?;
    Ok(Lines::new(BufReader::new(file), path))
}

/// Lines of `reader` (a file, standard input, a child's output) named `label` in errors, with
/// the caps of [`lines`]: at most [`MAX_LINE_BYTES`] per line and [`MAX_FILE_BYTES`] in all.
/// Each item is the 1-based line number and the line without its end (`\n` or `\r\n`).
pub struct Lines<R> {
    reader: R,
    path: PathBuf,
    number: usize,
    total: u64,
    line_limit: usize,
    total_limit: u64,
    done: bool,
}

impl<R: BufRead> Lines<R> {
    /// The lines of `reader`, named `label` in errors.
    pub fn new(reader: R, label: impl AsRef<Path>) -> Lines<R> {
        Lines {
            reader,
            path: label.as_ref().to_path_buf(),
            number: 0,
            total: 0,
            line_limit: MAX_LINE_BYTES,
            total_limit: MAX_FILE_BYTES,
            done: false,
        }
    }

    /// The same with other caps (a line of at most `line` bytes, `total` bytes in all).
    pub fn with_limits(mut self, line: usize, total: u64) -> Lines<R> {
        self.line_limit = line;
        self.total_limit = total;
        self
    }

    /// The next line as bytes without its `\n`, or `None` at the end; never holds more than
    /// the line cap.
    fn next_bytes(&mut self) -> Result<Option<Vec<u8>>, InputError> {
        let mut line = Vec::new();
        loop {
            let available = match self.reader.fill_buf() {
                Ok(b) => b,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
                Err(error) => {
                    return Err(InputError::Io {
                        path: self.path.clone(),
                        error,
                    })
                }
            };
            if available.is_empty() {
                return Ok((!line.is_empty()).then_some(line));
            }
            let (take, end) = match available.iter().position(|&b| b == b'\n') {
                Some(i) => (i + 1, true),
                None => (available.len(), false),
            };
            let content = take - usize::from(end);
            if line.len() + content > self.line_limit {
                return Err(InputError::LineTooLong {
                    path: self.path.clone(),
                    line: self.number + 1,
                    limit: self.line_limit,
                });
            }
            line.extend_from_slice(&available[..content]);
            self.reader.consume(take);
            self.total += take as u64;
            if self.total > self.total_limit {
                return Err(InputError::TooLarge {
                    path: self.path.clone(),
                    len: self.total,
                    limit: self.total_limit,
                });
            }
            if end {
                return Ok(Some(line));
            }
        }
    }
}

impl<R: BufRead> Iterator for Lines<R> {
    type Item = Result<(usize, String), InputError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        let result = self.next_bytes();
        let mut bytes = match result {
            Ok(Some(bytes)) => bytes,
            Ok(None) => {
                self.done = true;
                return None;
            }
            Err(e) => {
                self.done = true;
                return Some(Err(e));
            }
        };
        self.number += 1;
        if bytes.last() == Some(&b'\r') {
            bytes.pop();
        }
        Some(match String::from_utf8(bytes) {
            Ok(text) => Ok((self.number, text)),
            Err(_) => {
                self.done = true;
                Err(InputError::NotText {
                    path: self.path.clone(),
                    line: self.number,
                })
            }
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all(text: &[u8], line: usize, total: u64) -> Vec<Result<(usize, String), String>> {
        Lines::new(text, "t")
            .with_limits(line, total)
            .map(|r| r.map_err(|e| e.to_string()))
            .collect()
    }

    #[test]
    fn lines_are_split_numbered_and_capped() {
        assert_eq!(
            all(b"a\r\nbc\n\nd", 8, 100),
            vec![
                Ok((1, "a".into())),
                Ok((2, "bc".into())),
                Ok((3, String::new())),
                Ok((4, "d".into()))
            ]
        );
        // A line of exactly the cap is fine, one byte more is not, and reading stops there.
        assert_eq!(all(b"abcd\nx", 4, 100).len(), 2);
        let long = all(b"abcde\nx", 4, 100);
        assert_eq!(long.len(), 1);
        assert!(long[0]
            .as_ref()
            .unwrap_err()
            .contains("line 1: longer than 4"));
        // A line without an end that outgrows the cap (say /dev/zero as standard input).
        let endless = vec![0u8; 1000];
        let r = all(&endless, 16, 1 << 20);
        assert!(
            r[0].as_ref().unwrap_err().contains("longer than 16"),
            "{r:?}"
        );
        let r = all(b"ab\ncd\nef\n", 8, 5);
        assert!(r
            .last()
            .unwrap()
            .as_ref()
            .unwrap_err()
            .contains("larger than the 5"));
        let r = all(b"ok\n\xff\n", 8, 100);
        assert!(r[1].as_ref().unwrap_err().contains("line 2: not UTF-8"));
    }

    #[test]
    fn special_files_are_refused_by_kind() {
        let e = open_regular(Path::new("/dev/zero"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("a character device"), "{e}");
        let e = read_text(Path::new("/")).unwrap_err().to_string();
        assert!(e.contains("a directory"), "{e}");
        let dir = std::env::temp_dir().join(format!("latticedb-input-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let fifo = dir.join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: mkfifo on a path we own.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = lines(&fifo).err().unwrap().to_string();
        assert!(e.contains("a FIFO"), "{e}");
        let big = dir.join("big");
        std::fs::write(&big, vec![b'x'; 100]).unwrap();
        let e = read_bytes(&big, 99).unwrap_err().to_string();
        assert!(e.contains("larger than the 99 bytes"), "{e}");
        assert_eq!(read_bytes(&big, 100).unwrap().len(), 100);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
