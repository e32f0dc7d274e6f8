//! What every measurement needs: the databases, core pinning, and the server processes the
//! bench starts (the daemon itself, the bare iceoryx2 floor, the Unix-socket alternative), each a
//! child running this same binary with a hidden subcommand.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use latticedb::db::Database;
use latticedb::radial::RadialSchedule;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::Wait;

/// The workspace root (the bench crate lives in `bench/`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("bench/ has a parent")
        .to_path_buf()
}

/// Where the bench keeps what it builds once (the 6D database) and writes its pictures.
pub fn cache_dir() -> PathBuf {
    std::env::var_os("CARGO_TARGET_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| workspace_root().join("target"))
        .join("bench")
}

/// The 6D database of realistic size: the paper's 6D pose space on a 1004-direction lattice.
/// Without `--db6` it is the analytic star subtask, built once into the cache: prediction cost
/// depends on the lattice and the stored outcomes' shape, not on what produced them, and the
/// analytic subtask builds in seconds where a Rapier build of the same lattice takes many
/// minutes.
pub fn database_6d(given: Option<&Path>) -> Result<PathBuf> {
    if let Some(path) = given {
        return Ok(path.to_path_buf());
    }
    let path = cache_dir().join("star-6d-1004.ldb");
    if Database::open(&path).is_ok() {
        return Ok(path);
    }
    std::fs::create_dir_all(cache_dir())?;
    eprintln!(
        "building {} once (6D star subtask, 1004 directions) ...",
        path.display()
    );
    let set = latticedb::lattice::lovisolo_with_count(6, 1004)?;
    let subtask = latticedb::subtask::builtin("star", 6)?;
    let schedule = RadialSchedule {
        epsilon: 0.1,
        max_radius: 2.0,
    };
    latticedb::build::build_file(subtask.as_ref(), &set, schedule, &path, false)?;
    Ok(path)
}

/// Opens the database at `path`, naming the file when it cannot.
pub fn open_database(path: &Path) -> Result<Database> {
    Database::open(path).with_context(|| format!("opening {}", path.display()))
}

/// The 2D database: the shipped 12-direction grasp unless `--db2` says otherwise.
pub fn database_2d(given: Option<&Path>) -> PathBuf {
    given
        .map(Path::to_path_buf)
        .unwrap_or_else(|| workspace_root().join("data").join("grasp-2d-12.ldb"))
}

/// `n` random input errors (physical units) inside the sampled region of `db`: uniform
/// directions, radii up to 0.9 D, so that every prediction does the full work.
pub fn random_errors(db: &Database, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let k = db.dims();
    let scales = db.scales();
    (0..n)
        .map(|_| {
            let mut v: Vec<f64> = (0..k).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let norm = v.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-9);
            let r = rng.gen_range(0.0..0.9) * db.max_radius();
            for (x, s) in v.iter_mut().zip(scales) {
                *x = *x / norm * r * s;
            }
            v
        })
        .collect()
}

/// Which cores the client and the servers run on.
#[derive(Debug, Clone, Copy)]
pub struct Pinning {
    /// The cores this process may use, counted before any pinning (a pinned thread sees one).
    pub cores: usize,
    /// Whether pinning is done (the machine has at least two cores we may use).
    pub enabled: bool,
    /// The client's core.
    pub client: usize,
    /// The servers' core.
    pub server: usize,
}

impl Pinning {
    /// Client on the first core, servers on the last, when there are two or more.
    pub fn detect(disabled: bool) -> Pinning {
        let cores = core_affinity::get_core_ids().unwrap_or_default();
        let enabled = !disabled && cores.len() >= 2;
        Pinning {
            cores: cores.len().max(1),
            enabled,
            client: cores.first().map(|c| c.id).unwrap_or(0),
            server: cores.last().map(|c| c.id).unwrap_or(0),
        }
    }

    /// Pins the calling thread (and the threads it spawns afterwards) to the client core.
    pub fn pin_client(&self) -> bool {
        self.enabled && pin(self.client)
    }

    /// The core a server is pinned to, when pinning is done.
    pub fn server_core(&self) -> Option<usize> {
        self.enabled.then_some(self.server)
    }
}

/// Pins the calling thread to `core`; threads spawned afterwards inherit it.
pub fn pin(core: usize) -> bool {
    core_affinity::set_for_current(core_affinity::CoreId { id: core })
}

/// A server child process, stopped with SIGSTOP while other transports are measured (so that
/// spinning servers do not compete for the cores) and killed when dropped.
pub struct Server {
    pub child: Child,
    pub what: String,
}

/// The start of a server child's command line: its hidden subcommand (`serve-daemon`,
/// `serve-floor`, `serve-uds`), its wait mode and, when it is pinned, its core.
pub fn server_args(subcommand: &str, wait: Wait, pin: Option<usize>) -> Vec<String> {
    let mut args = vec![subcommand.to_string(), "--wait".into(), wait.name().into()];
    if let Some(core) = pin {
        args.push("--pin".into());
        args.push(core.to_string());
    }
    args
}

/// How long a client waits for a server the bench has just started to come up (the Rust client
/// also waits as long for each answer).
pub const CONNECT_TIMEOUT: Duration = Duration::from_secs(30);

/// The Rust client connected to the daemon serving `name`, waiting for the daemon to come up.
pub fn connect(name: &str) -> Result<latticedb_client::Client> {
    Ok(latticedb_client::Client::connect_with_timeout(
        name,
        CONNECT_TIMEOUT,
    )?)
}

impl Server {
    /// Starts this binary with `args` (a hidden server subcommand).
    pub fn start(what: &str, args: &[String]) -> Result<Server> {
        let exe = std::env::current_exe().context("locating the bench binary")?;
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("starting the {what} server"))?;
        Ok(Server {
            child,
            what: what.to_string(),
        })
    }

    fn signal(&self, signal: i32) {
        // SAFETY: kill(2) on our own child's pid.
        unsafe {
            kill(self.child.id() as i32, signal);
        }
    }

    /// Suspends the server (SIGSTOP).
    pub fn pause(&self) {
        self.signal(SIGSTOP);
    }

    /// Resumes the server (SIGCONT).
    pub fn resume(&self) {
        self.signal(SIGCONT);
    }

    /// Fails if the server has exited.
    pub fn check_alive(&mut self) -> Result<()> {
        if let Some(status) = self.child.try_wait()? {
            bail!("the {} server exited: {status}", self.what);
        }
        Ok(())
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.resume();
        self.signal(SIGTERM);
        let deadline = Instant::now() + Duration::from_secs(5);
        while Instant::now() < deadline {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

use signal_hook::consts::signal::{SIGCONT, SIGSTOP, SIGTERM};

extern "C" {
    fn kill(pid: i32, sig: i32) -> i32;
}

/// A private temporary directory under a name unique to this run, removed with everything in it
/// when dropped (also when a measurement fails half-way).
pub struct TempDir(PathBuf);

impl TempDir {
    /// `$TMPDIR/{prefix}-{pid}-{nanoseconds}`, created.
    pub fn new(prefix: &str) -> std::io::Result<TempDir> {
        let nanos = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.subsec_nanos())
            .unwrap_or(0);
        let path = std::env::temp_dir().join(format!("{prefix}-{}-{nanos}", std::process::id()));
        std::fs::create_dir_all(&path)?;
        Ok(TempDir(path))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.0
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// A stop flag set by SIGINT or SIGTERM, for the server subcommands.
pub fn stop_flag() -> Result<std::sync::Arc<std::sync::atomic::AtomicBool>> {
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, std::sync::Arc::clone(&stop))?;
    }
    Ok(stop)
}
