//! Helpers shared by the integration tests: the binary runner, a guard that owns a daemon
//! process (and kills it however the test ends), normal samples, and fixtures.
//!
//! Each test file includes this module (`mod common;`) and uses what it needs.

#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use latticedb::build::build;
use latticedb::db::{Contents, Database};
use latticedb::lattice::DirectionSet;
use latticedb::radial::RadialSchedule;
use latticedb::subtask::Subtask;
use latticedb_client::Client;
use rand::Rng;
use rand_distr::StandardNormal;

/// The `latticedb` binary cargo built for these tests.
pub fn bin() -> &'static str {
    env!("CARGO_BIN_EXE_latticedb")
}

/// A `latticedb` command with `args`.
pub fn command<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Command {
    let mut c = Command::new(bin());
    c.args(args);
    c
}

/// Runs `latticedb` with `args` to completion.
pub fn run<S: AsRef<std::ffi::OsStr>>(args: &[S]) -> Output {
    command(args).output().unwrap()
}

/// `output` of a command that must have succeeded (its stderr in the panic otherwise).
pub fn ok(output: Output) -> Output {
    assert!(
        output.status.success(),
        "{}",
        String::from_utf8_lossy(&output.stderr)
    );
    output
}

/// The stderr of a command that must have failed.
pub fn failed(output: Output) -> String {
    assert!(
        !output.status.success(),
        "succeeded: {}",
        String::from_utf8_lossy(&output.stdout)
    );
    String::from_utf8_lossy(&output.stderr).into_owned()
}

/// A path's string.
pub fn s(path: &Path) -> &str {
    path.to_str().unwrap()
}

/// A shipped database of `data/`.
pub fn shipped(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data")
        .join(name)
}

/// A unique name for a test's database (service names are global on the machine).
pub fn unique(test: &str) -> String {
    format!("t{}-{test}", std::process::id())
}

/// A daemon serving its own copy of a database, killed when dropped.
pub struct Daemon {
    /// The process.
    pub child: Child,
    /// The served name (the copy's file stem).
    pub name: String,
    /// The served copy.
    pub path: PathBuf,
    _dir: tempfile::TempDir,
}

impl Daemon {
    /// Serves a copy of the shipped database `source` under a name unique to `test`, with
    /// `extra` arguments to `serve`.
    pub fn start(source: &str, test: &str, extra: &[&str]) -> Daemon {
        let dir = tempfile::tempdir().unwrap();
        let name = unique(test);
        let path = dir.path().join(format!("{name}.ldb"));
        std::fs::copy(shipped(source), &path).unwrap();
        Daemon::serving(dir, path, extra)
    }

    /// Serves the database at `path` (in `dir`, kept alive with the guard).
    pub fn serving(dir: tempfile::TempDir, path: PathBuf, extra: &[&str]) -> Daemon {
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        let child = Daemon::spawn(&path, extra);
        Daemon {
            child,
            name,
            path,
            _dir: dir,
        }
    }

    /// A `serve` process for `path`.
    pub fn spawn(path: &Path, extra: &[&str]) -> Child {
        Command::new(bin())
            .arg("serve")
            .arg(path)
            .args(extra)
            .env("RUST_LOG", "warn")
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap()
    }

    /// A client, waiting up to 20 s for the daemon to serve.
    pub fn connect(&self) -> Client {
        Client::connect_with_timeout(&self.name, Duration::from_secs(20)).unwrap()
    }

    /// Kills the daemon with SIGKILL (no cleanup of its resources) and waits for it.
    pub fn kill_hard(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }

    /// Starts the daemon again on the same file.
    pub fn restart(&mut self, extra: &[&str]) {
        self.child = Daemon::spawn(&self.path, extra);
    }

    /// Stops the daemon with SIGTERM and checks it exits cleanly.
    pub fn terminate(mut self) {
        let pid = self.child.id().to_string();
        Command::new("kill").args(["-TERM", &pid]).status().unwrap();
        let started = Instant::now();
        loop {
            if let Some(status) = self.child.try_wait().unwrap() {
                assert!(status.success(), "daemon exited with {status} on SIGTERM");
                return;
            }
            assert!(
                started.elapsed() < Duration::from_secs(20),
                "daemon ignores SIGTERM"
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Daemon {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A standard normal sample (rand_distr).
pub fn normal(rng: &mut impl Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// A uniformly random unit direction in `dims` dimensions (a normalised normal vector).
pub fn random_direction(rng: &mut impl Rng, dims: usize) -> Vec<f64> {
    let mut u: Vec<f64> = (0..dims).map(|_| normal(rng)).collect();
    latticedb::lattice::normalise(&mut u);
    u
}

/// The physical unit scales of built contents.
pub fn scales(contents: &Contents) -> Vec<f64> {
    contents
        .metadata
        .error_axes
        .iter()
        .map(|a| a.physical_per_lattice_unit)
        .collect()
}

/// Builds `task` on `set` with step `epsilon` up to `max_radius`.
pub fn built(task: &dyn Subtask, set: &DirectionSet, epsilon: f64, max_radius: f64) -> Contents {
    build(
        task,
        set,
        RadialSchedule {
            epsilon,
            max_radius,
        },
    )
    .unwrap()
}

/// Writes `contents` to `dir/name` and opens it.
pub fn written(dir: &Path, name: &str, contents: &Contents) -> (PathBuf, Database) {
    let path = dir.join(name);
    latticedb::db::write_atomic(&path, contents).unwrap();
    let db = Database::open(&path).unwrap();
    (path, db)
}
