//! The prediction daemon: memory-maps databases and answers requests over iceoryx2 shared
//! memory (wire types in the `latticedb-ipc-types` crate).
//!
//! Per database `name` (the file stem) it offers the request-response services
//! `latticedb/<name>/info`, `.../predict`, `.../batch`, `.../probability` and
//! `.../probability-empirical`, plus two event services the clients ring after sending
//! (`.../doorbell` for the cheap kinds, `.../doorbell-probability`), so that in the default wait
//! mode the daemon sleeps until there is work.
//!
//! Parts: [`answers`] turns a request into its response (pure, unit-tested), `ports` moves them
//! through iceoryx2, `refine` refines the served files in the background; this module starts
//! and stops the threads and watches the files.
//!
//! Threads: one answers info and predict requests of every database and takes batch requests,
//! computed on the batch pool ([`pools`], [`batches`]); another answers success-probability
//! requests, each computed on the probability pool. So a cheap request never waits behind an
//! expensive one. The main thread watches the files and swaps in a replaced database
//! (atomic rename by a writer) between requests: each request takes the current database once,
//! so none is dropped and each is answered by exactly one generation.
//!
//! Every request is validated; a malformed one gets an error status and the daemon goes on. A
//! served generation is a private snapshot of its file (see [`crate::db`]): writing the file in
//! place, truncating or deleting it changes no answer; only a valid replacement is swapped in,
//! and an unusable one is logged once per change of the file.

use std::os::fd::AsRawFd;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use latticedb_ipc_types::daemon_defaults as wire_defaults;
use tracing::{info, warn};

pub mod answers;
mod batches;
mod cleanup;
mod handoff;
mod loaded;
mod pools;
mod ports;
mod realtime;
mod refine;
mod snapshots;
mod watch;

pub use answers::Loaded;
use ports::Role;
pub use realtime::set_fifo;

use crate::db::Database;

/// How the daemon waits for requests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum WaitMode {
    /// Busy polling of info, predict and batch requests: the lowest latency, one core kept
    /// busy. (Probability requests are always event-woken: they take milliseconds.)
    Spin,
    /// Sleep until a client rings the doorbell: near-zero idle CPU (the default).
    Events,
}

/// Limits that keep one client from exhausting the daemon; high enough for a robot cell.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Limits {
    /// Clients per service.
    pub max_clients: usize,
    /// Requests a client may have in flight per service. Kept small: iceoryx2 0.10 walks a list
    /// sized by clients x active requests whenever a client disconnects (measured: 64 x 16 cost
    /// about a second of daemon CPU per disconnecting client, 64 x 4 about 10 ms).
    pub max_active_requests: usize,
    /// Errors in one batch request.
    pub max_batch: usize,
    /// Points or directions in one probability request.
    pub max_samples: usize,
    /// Nodes (processes) per service.
    pub max_nodes: usize,
}

/// The defaults are the wire contract's (`latticedb_ipc_types::daemon_defaults`).
impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_clients: wire_defaults::MAX_CLIENTS,
            max_active_requests: wire_defaults::MAX_ACTIVE_REQUESTS,
            max_batch: wire_defaults::MAX_BATCH,
            max_samples: wire_defaults::MAX_SAMPLES,
            max_nodes: wire_defaults::MAX_NODES,
        }
    }
}

/// Everything `serve` needs.
#[derive(Debug, Clone)]
pub struct DaemonConfig {
    /// The database files.
    pub files: Vec<PathBuf>,
    /// Wait mode.
    pub wait: WaitMode,
    /// Limits.
    pub limits: Limits,
    /// How often the files are checked for replacement.
    pub watch_interval: Duration,
    /// Refine the served databases in the background (`serve --refine`), if set.
    pub refine: Option<RefineConfig>,
    /// A real-time priority (`SCHED_FIFO`, 1 to 99) for the thread that answers predictions
    /// (`serve --realtime-priority`), events mode only: it then preempts every other thread of
    /// the host the moment a doorbell rings, so neither the daemon's own pools nor other
    /// programs delay a prediction (docs/security.md). `None`: the normal policy.
    pub realtime_priority: Option<u8>,
}

/// Background refinement in the daemon's process: the served files are refined round by round
/// (round-robin) on low-priority threads, each round written atomically and swapped in by the
/// watcher like any replaced file.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineConfig {
    /// Simulation threads (niced to the lowest priority, so serving keeps its cores).
    pub threads: usize,
    /// Budget, tolerance and growth, per file.
    pub params: crate::refine::RefineParams,
}

/// Why the daemon could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// No database to serve.
    #[error("no database to serve")]
    NoDatabases,
    /// Two files with the same service name.
    #[error("two databases would both be served as {0:?} (names are file stems)")]
    DuplicateName(String),
    /// Another daemon on this machine serves the name already.
    #[error(
        "{name:?} is served already, by the daemon of process {}; stop it first (its clients \
         would not know which daemon answers them)",
        pid.map_or("unknown".to_string(), |p| p.to_string())
    )]
    AlreadyServed {
        /// The name.
        name: String,
        /// The other daemon's process id, if it could be read.
        pid: Option<u32>,
    },
    /// A database could not be opened.
    #[error(transparent)]
    Db(#[from] crate::db::DbError),
    /// iceoryx2 failed.
    #[error("iceoryx2: {context}: {source}")]
    Ipc {
        /// What the daemon was doing.
        context: String,
        /// iceoryx2's error.
        source: IpcError,
    },
    /// The operating system refused a thread or a signal handler.
    #[error("{context}: {source}")]
    System {
        /// What the daemon was doing.
        context: &'static str,
        /// The cause.
        source: std::io::Error,
    },
    /// A real-time priority was asked for and cannot be had.
    #[error(
        "cannot give the prediction thread real-time priority {priority} (SCHED_FIFO): {detail}"
    )]
    Realtime {
        /// The priority asked for.
        priority: u8,
        /// Why, with a hint.
        detail: String,
    },
    /// A serving thread panicked.
    #[error("a serving thread panicked")]
    Panicked,
}

/// The iceoryx2 errors the daemon can meet, kept as iceoryx2 reports them.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// Creating a node.
    #[error(transparent)]
    Node(#[from] iceoryx2::node::NodeCreationFailure),
    /// A service name.
    #[error(transparent)]
    Name(#[from] iceoryx2::service::service_name::ServiceNameError),
    /// Naming a node.
    #[error("node name: {0:?}")]
    NodeName(#[from] iceoryx2::prelude::SemanticStringError),
    /// Opening or creating a request-response service.
    #[error(transparent)]
    RequestResponse(
        #[from] iceoryx2::service::builder::request_response::RequestResponseOpenOrCreateError,
    ),
    /// Opening or creating an event service.
    #[error(transparent)]
    Event(#[from] iceoryx2::service::builder::event::EventOpenOrCreateError),
    /// Creating a server port.
    #[error(transparent)]
    Server(#[from] iceoryx2::service::port_factory::server::ServerCreateError),
    /// Creating a listener port.
    #[error(transparent)]
    Listener(#[from] iceoryx2::port::listener::ListenerCreateError),
    /// Receiving a request.
    #[error(transparent)]
    Receive(#[from] iceoryx2::port::ReceiveError),
    /// Creating a waitset.
    #[error(transparent)]
    WaitSet(#[from] iceoryx2::waitset::WaitSetCreateError),
    /// Attaching to a waitset.
    #[error(transparent)]
    Attach(#[from] iceoryx2::waitset::WaitSetAttachmentError),
    /// Waiting on a waitset.
    #[error(transparent)]
    Wait(#[from] iceoryx2::waitset::WaitSetRunError),
}

/// One served file.
pub(crate) struct Served {
    name: String,
    path: PathBuf,
    current: RwLock<Arc<Loaded>>,
    /// The name's claim, held while the daemon runs (see [`claim`]).
    _claim: std::fs::File,
    /// This daemon's instance, in every response header (drawn at start, never 0).
    pub(crate) instance: u64,
}

/// Claims `name` for this daemon, so that a second daemon of the same name refuses to start
/// (it would be shadowed: clients keep the first daemon's answers). The claim is an exclusive
/// `flock` on a file named after it in a directory of this user's, holding the owner's pid: the
/// kernel drops it when the daemon exits however it exits (SIGKILL too), so no claim is stale.
fn claim(name: &str) -> Result<std::fs::File, DaemonError> {
    use std::io::{Read, Seek, Write};
    use std::os::unix::fs::{DirBuilderExt, OpenOptionsExt};
    let system = |context: &'static str| move |source| DaemonError::System { context, source };
    // SAFETY: getuid(2) cannot fail.
    let uid = unsafe { libc::getuid() };
    let dir = std::env::temp_dir().join(format!("latticedb-{uid}"));
    let _ = std::fs::DirBuilder::new().mode(0o700).create(&dir);
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .mode(0o600)
        .open(dir.join(format!("{name}.served")))
        .map_err(system("claiming the served name"))?;
    // SAFETY: flock(2) on a descriptor this process owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let mut text = String::new();
        let _ = file.read_to_string(&mut text);
        return Err(DaemonError::AlreadyServed {
            name: name.to_string(),
            pid: text.trim().parse().ok(),
        });
    }
    file.set_len(0)
        .map_err(system("claiming the served name"))?;
    file.rewind().map_err(system("claiming the served name"))?;
    writeln!(file, "{}", std::process::id()).map_err(system("claiming the served name"))?;
    Ok(file)
}

impl Served {
    pub(crate) fn get(&self) -> Arc<Loaded> {
        Arc::clone(&self.current.read().unwrap_or_else(|e| e.into_inner()))
    }
}

/// The service name of a database file: its stem.
pub fn database_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// Runs the daemon until SIGINT or SIGTERM (or `stop` is set), then returns after the serving
/// threads have finished their current requests.
pub fn serve(config: &DaemonConfig, stop: Arc<AtomicBool>) -> Result<(), DaemonError> {
    if let Some(priority) = config.realtime_priority {
        realtime::check(priority, config.wait)?;
    }
    let (served, stamps) = open_served(&config.files)?;
    set_log_level_from_env_or(LogLevel::Error);
    // Our own handlers (not iceoryx2's): SIGINT and SIGTERM set `stop`, whatever the nodes do.
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop)).map_err(|source| {
            DaemonError::System {
                context: "installing a signal handler",
                source,
            }
        })?;
    }
    let main_node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| DaemonError::Ipc {
            context: "creating the node".into(),
            source: e.into(),
        })?;
    // Resources of processes killed before the daemon started (a daemon killed with SIGKILL
    // among them) are stale: remove them before creating ours. The watch loop goes on
    // reclaiming those of clients killed while it serves.
    let mut cleanup = cleanup::Cleanup::default();
    cleanup.run(&main_node);
    let pools = pools::Pools::new()?;
    let threads = start_serving(&served, config, &pools, &stop)?;
    if let Some(refine) = &config.refine {
        let (files, stop, refine) = (config.files.clone(), Arc::clone(&stop), refine.clone());
        std::thread::Builder::new()
            .name("latticedb-refine".into())
            .spawn(move || refine::refine_in_background(&files, &refine, &stop))
            .map_err(|source| DaemonError::System {
                context: "spawning the background refinement",
                source,
            })?;
    }
    let mut snapshots = snapshots::Snapshots::new(&main_node, &served, &config.limits);
    let mut watcher = watch::Watcher::new(&served, stamps);
    let mut last_check = Instant::now();
    let mut last_cleanup = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(20));
        if last_cleanup.elapsed() >= Duration::from_secs(1) {
            // Clients killed with SIGKILL leave their ports behind; reclaim them so that their
            // places (max clients) come back even if no new process starts.
            last_cleanup = Instant::now();
            cleanup.run(&main_node);
        }
        if last_check.elapsed() >= config.watch_interval {
            last_check = Instant::now();
            watcher.check();
        }
        snapshots.publish_changes();
    }
    info!("termination requested; stopping");
    let mut result = Ok(());
    for t in threads {
        match t.join() {
            Ok(Err(e)) => result = Err(e),
            Ok(Ok(())) => {}
            Err(_) => result = Err(DaemonError::Panicked),
        }
    }
    info!("stopped");
    result
}

/// Opens every file to serve, with each file's version as it was before it was opened: a file
/// replaced between the two (a client can be answered, and a writer can rename a new
/// generation over the file, before the watcher's first look) is then seen as replaced at the
/// first check, never missed. At worst the same version is opened twice.
fn open_served(files: &[PathBuf]) -> Result<(Vec<Arc<Served>>, Vec<Stamp>), DaemonError> {
    if files.is_empty() {
        return Err(DaemonError::NoDatabases);
    }
    let mut served = Vec::new();
    let mut stamps = Vec::new();
    // Any value but 0; another at each start, so that clients can tell a restart.
    let instance = rand::random::<u64>().max(1);
    for path in files {
        let name = database_name(path);
        if served.iter().any(|s: &Arc<Served>| s.name == name) {
            return Err(DaemonError::DuplicateName(name));
        }
        let claimed = claim(&name)?;
        stamps.push(crate::db::stamp(path));
        let db = Database::open(path)?;
        info!(name, path = %path.display(), generation = db.generation(), dims = db.dims(), "serving");
        served.push(Arc::new(Served {
            name,
            path: path.clone(),
            current: RwLock::new(Arc::new(Loaded::new(db))),
            _claim: claimed,
            instance,
        }));
    }
    Ok((served, stamps))
}

/// A file's version as it was opened (`None`: unreadable).
type Stamp = Option<crate::db::FileStamp>;

/// A serving thread's handle.
type ServingThread = std::thread::JoinHandle<Result<(), DaemonError>>;

/// Starts the serving threads (one per [`Role`]) and returns once they all serve, saying so
/// ("ready"), or once one of them has failed (it sets `stop`).
fn start_serving(
    served: &[Arc<Served>],
    config: &DaemonConfig,
    pools: &Arc<pools::Pools>,
    stop: &Arc<AtomicBool>,
) -> Result<Vec<ServingThread>, DaemonError> {
    let roles = [Role::Cheap, Role::Probability];
    let startup = Arc::new(ports::Startup {
        created: ports::Gate::new(roles.len()),
        ready: ports::Gate::new(roles.len() + 1),
    });
    let mut threads = Vec::new();
    for role in roles {
        let (served, stop, startup, config, pools) = (
            served.to_vec(),
            Arc::clone(stop),
            Arc::clone(&startup),
            config.clone(),
            Arc::clone(pools),
        );
        threads.push(
            std::thread::Builder::new()
                .name(format!("latticedb-{role:?}").to_lowercase())
                .spawn(move || {
                    let result = realtime::apply(role, &config).and_then(|()| {
                        ports::serve_role(role, &served, &config, &pools, &stop, &startup)
                    });
                    if let Err(e) = &result {
                        // Do not leave the other threads waiting at start-up.
                        stop.store(true, Ordering::SeqCst);
                        warn!("{role:?} thread failed: {e}");
                    }
                    result
                })
                .map_err(|source| DaemonError::System {
                    context: "spawning a serving thread",
                    source,
                })?,
        );
    }
    if startup.ready.pass(stop) {
        info!(databases = served.len(), "ready");
    }
    Ok(threads)
}
