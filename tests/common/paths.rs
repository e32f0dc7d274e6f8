//! The repository's files the tests read: shipped databases, fixtures, scripts.

use std::path::{Path, PathBuf};

/// `relative` in the repository (the root crate's directory).
pub fn repo(relative: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(relative)
}

/// A shipped database of `data/`.
pub fn shipped(name: &str) -> PathBuf {
    repo("data").join(name)
}

/// Every shipped database of `data/` (each `.ldb` file), sorted.
pub fn shipped_databases() -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(repo("data"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "ldb"))
        .collect();
    files.sort();
    files
}

/// A file of `tests/fixtures/` (older formats and what their code predicted).
pub fn fixture(name: &str) -> PathBuf {
    repo("tests/fixtures").join(name)
}

/// A copy of the fixture `name` in `dir` (an upgrade rewrites its file).
pub fn fixture_copy(dir: &Path, name: &str) -> PathBuf {
    let to = dir.join(name);
    std::fs::copy(fixture(name), &to).unwrap();
    to
}
