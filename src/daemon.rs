//! The prediction daemon: memory-maps databases and answers requests over iceoryx2 shared
//! memory (wire types in the `latticedb-ipc-types` crate).
//!
//! Per database `name` (the file stem) it offers the request-response services
//! `latticedb/<name>/info`, `.../predict`, `.../batch`, `.../probability` and
//! `.../probability-empirical` (samples in a slice, read in place), plus two event
//! services the clients ring after sending (`.../doorbell` for the cheap kinds,
//! `.../doorbell-probability`), so that in the default wait mode the daemon sleeps until there
//! is work.
//!
//! Threads: one answers info, predict and batch requests of every database; another answers
//! success-probability requests, each computed on the rayon pool. So a cheap request never waits
//! behind an expensive one. The main thread watches the files and swaps in a replaced database
//! (atomic rename by a writer) between requests: each request takes the current database once,
//! so none is dropped and each is answered by exactly one generation.
//!
//! Every request is validated; a malformed one gets an error status and the daemon goes on.

use std::os::unix::fs::MetadataExt;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use latticedb_ipc_types as wire;
use rayon::prelude::*;
use tracing::{info, warn};

use crate::criterion::{Criterion, CriterionCache};
use crate::db::Database;
use crate::integrate;
use crate::predict::{PredictError, Predictor};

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

impl Default for Limits {
    fn default() -> Self {
        Limits {
            max_clients: 64,
            max_active_requests: 4,
            max_batch: 65_536,
            max_samples: 1 << 24,
            max_nodes: 128,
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
}

/// Background refinement in the daemon's process: the served files are refined round by round
/// (round-robin) on low-priority threads, each round written atomically and swapped in by the
/// watcher like any replaced file.
#[derive(Debug, Clone, PartialEq)]
pub struct RefineConfig {
    /// Simulation threads (niced to the lowest priority, so serving keeps its cores).
    pub threads: usize,
    /// Budget, tolerance and growth, per file.
    pub params: crate::sampler::RefineParams,
}

/// Why the daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// No database to serve.
    #[error("no database to serve")]
    NoDatabases,
    /// Two files with the same service name.
    #[error("two databases would both be served as {0:?} (names are file stems)")]
    DuplicateName(String),
    /// A database could not be opened.
    #[error(transparent)]
    Db(#[from] crate::db::DbError),
    /// iceoryx2 failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
}

fn ipc_err<E: std::fmt::Debug>(context: &str) -> impl FnOnce(E) -> DaemonError + '_ {
    move |e| DaemonError::Ipc(format!("{context}: {e:?}"))
}

/// A database as currently served, with its criterion cache.
struct Loaded {
    db: Database,
    criteria: CriterionCache,
}

/// One served file.
struct Served {
    name: String,
    path: PathBuf,
    current: RwLock<Arc<Loaded>>,
}

impl Served {
    fn get(&self) -> Arc<Loaded> {
        Arc::clone(&self.current.read().unwrap_or_else(|e| e.into_inner()))
    }
}

/// The service name of a database file: its stem.
pub fn database_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

/// What identifies a file version on disk (a rename gives a new inode).
fn stamp(path: &Path) -> Option<(u64, u64, i64, i64)> {
    let m = std::fs::metadata(path).ok()?;
    Some((m.ino(), m.len(), m.mtime(), m.mtime_nsec()))
}

/// Runs the daemon until SIGINT or SIGTERM (or `stop` is set), then returns after the serving
/// threads have finished their current requests.
pub fn serve(config: &DaemonConfig, stop: Arc<AtomicBool>) -> Result<(), DaemonError> {
    if config.files.is_empty() {
        return Err(DaemonError::NoDatabases);
    }
    let mut served = Vec::new();
    // Each file's version is taken before it is opened, not after serving starts: a file
    // replaced between the two (a client can be answered, and a writer can rename a new
    // generation over the file, before the watcher's first look) is then seen as replaced at
    // the first check, never missed. At worst the same version is opened twice.
    let mut stamps = Vec::new();
    for path in &config.files {
        let name = database_name(path);
        if served.iter().any(|s: &Arc<Served>| s.name == name) {
            return Err(DaemonError::DuplicateName(name));
        }
        stamps.push(stamp(path));
        let db = Database::open(path)?;
        info!(name, path = %path.display(), generation = db.generation(), dims = db.dims(), "serving");
        served.push(Arc::new(Served {
            name,
            path: path.clone(),
            current: RwLock::new(Arc::new(Loaded {
                db,
                criteria: CriterionCache::new(64),
            })),
        }));
    }
    set_log_level_from_env_or(LogLevel::Error);
    // Resources of a daemon killed with SIGKILL are stale: remove them before creating ours.
    // Our own handlers (not iceoryx2's): SIGINT and SIGTERM set `stop`, whatever the nodes do.
    for signal in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(signal, Arc::clone(&stop))
            .map_err(|e| DaemonError::Ipc(format!("installing a signal handler: {e}")))?;
    }
    let main_node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(ipc_err("creating the node"))?;
    let cleaned = main_node.try_cleanup_dead_nodes();
    info!("stale iceoryx2 resources: {cleaned:?}");

    let ready = Arc::new(std::sync::Barrier::new(3));
    let mut threads = Vec::new();
    for role in [Role::Cheap, Role::Probability] {
        let (served, stop, ready, config) = (
            served.clone(),
            Arc::clone(&stop),
            Arc::clone(&ready),
            config.clone(),
        );
        threads.push(
            std::thread::Builder::new()
                .name(format!("latticedb-{role:?}").to_lowercase())
                .spawn(move || {
                    let result = serve_role(role, &served, &config, &stop, &ready);
                    if let Err(e) = &result {
                        stop.store(true, Ordering::SeqCst);
                        // Do not leave the main thread waiting on the barrier.
                        warn!("{role:?} thread failed: {e}");
                    }
                    result
                })
                .map_err(|e| DaemonError::Ipc(format!("spawning a thread: {e}")))?,
        );
    }
    // A thread that failed before the barrier sets `stop`; poll instead of blocking forever.
    let barrier_wait = {
        let ready = Arc::clone(&ready);
        std::thread::spawn(move || ready.wait())
    };
    while !barrier_wait.is_finished() && !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(5));
    }
    if !stop.load(Ordering::SeqCst) {
        info!(databases = served.len(), "ready");
    }

    if let Some(refine) = &config.refine {
        let (files, stop, refine) = (config.files.clone(), Arc::clone(&stop), refine.clone());
        std::thread::Builder::new()
            .name("latticedb-refine".into())
            .spawn(move || refine_in_background(&files, &refine, &stop))
            .map_err(|e| DaemonError::Ipc(format!("spawning the refiner: {e}")))?;
    }

    let mut last_check = Instant::now();
    let mut last_cleanup = Instant::now();
    while !stop.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(20));
        if last_cleanup.elapsed() >= Duration::from_secs(1) {
            // Clients killed with SIGKILL leave their ports behind; reclaim them so that their
            // places (max clients) come back even if no new process starts.
            last_cleanup = Instant::now();
            let state = main_node.try_cleanup_dead_nodes();
            if state.cleanups > 0 || state.failed_cleanups > 0 {
                info!("reclaimed dead clients: {state:?}");
            }
        }
        if last_check.elapsed() < config.watch_interval {
            continue;
        }
        last_check = Instant::now();
        for (s, old) in served.iter().zip(stamps.iter_mut()) {
            let new = stamp(&s.path);
            if new.is_none() || new == *old {
                continue;
            }
            match Database::open(&s.path) {
                Ok(db) => {
                    info!(
                        name = s.name,
                        generation = db.generation(),
                        "database replaced; swapping"
                    );
                    *s.current.write().unwrap_or_else(|e| e.into_inner()) = Arc::new(Loaded {
                        db,
                        criteria: CriterionCache::new(64),
                    });
                    *old = new;
                }
                Err(e) => warn!(
                    name = s.name,
                    "replacement not usable, still serving the old one: {e}"
                ),
            }
        }
    }
    info!("termination requested; stopping");
    let mut result = Ok(());
    for t in threads {
        match t.join() {
            Ok(Err(e)) => result = Err(e),
            Ok(Ok(())) => {}
            Err(_) => result = Err(DaemonError::Ipc("a serving thread panicked".into())),
        }
    }
    info!("stopped");
    result
}

extern "C" {
    /// POSIX `nice(2)`; on Linux it sets the calling thread's priority only.
    fn nice(inc: i32) -> i32;
}

/// Lowers the calling thread to the lowest scheduling priority.
fn lowest_priority() {
    // SAFETY: nice(2) has no memory effects; a failure leaves the priority as it was.
    unsafe {
        nice(19);
    }
}

/// The refiner thread: one round per file in turn until every file is converged or out of
/// budget, or the daemon stops. A process that exits mid-round loses only that round.
fn refine_in_background(files: &[PathBuf], config: &RefineConfig, stop: &AtomicBool) {
    lowest_priority();
    let pool = match rayon::ThreadPoolBuilder::new()
        .num_threads(config.threads.max(1))
        .thread_name(|i| format!("latticedb-refine-{i}"))
        .start_handler(|_| lowest_priority())
        .build()
    {
        Ok(p) => p,
        Err(e) => {
            warn!("refinement not started: {e}");
            return;
        }
    };
    let mut active: Vec<(PathBuf, Box<dyn crate::subtask::Subtask>)> = Vec::new();
    for path in files {
        let subtask = Database::open(path)
            .map_err(|e| e.to_string())
            .and_then(|db| {
                let meta = db.metadata();
                crate::subtask::builtin_for(&meta.subtask, &meta.subtask_parameters)
                    .map_err(|e| e.to_string())
            });
        match subtask {
            Ok(t) => active.push((path.clone(), t)),
            Err(e) => warn!(path = %path.display(), "not refined: {e}"),
        }
    }
    let params = crate::sampler::RefineParams {
        max_rounds: 1,
        ..config.params.clone()
    };
    while !active.is_empty() && !stop.load(Ordering::SeqCst) {
        let mut still = Vec::new();
        for (path, subtask) in active {
            if stop.load(Ordering::SeqCst) {
                return;
            }
            let result = pool.install(|| {
                crate::sampler::refine_file(
                    &path,
                    subtask.as_ref(),
                    &params,
                    &mut |_, _| {},
                    &|| {},
                )
            });
            match result {
                Ok(summary) => match summary.rounds.last() {
                    Some(round) => {
                        info!(
                            path = %path.display(),
                            round = round.round,
                            simulations = round.simulations,
                            added = round.directions_added,
                            directions = summary.directions,
                            total = summary.total_refinement_simulations,
                            "refinement round written"
                        );
                        still.push((path, subtask));
                    }
                    None => {
                        info!(path = %path.display(), stopped = summary.stopped, "refinement finished")
                    }
                },
                Err(e) => warn!(path = %path.display(), "refinement stopped: {e}"),
            }
        }
        active = still;
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Cheap,
    Probability,
}

/// Opens (or creates) a request-response service with the daemon's limits.
macro_rules! rr_service {
    ($node:expr, $name:expr, $limits:expr, $req:ty, $resp:ty) => {
        rr_service!($node, $name, $limits, $req, $resp, ())
    };
    ($node:expr, $name:expr, $limits:expr, $req:ty, $resp:ty, $header:ty) => {{
        let name: &str = &$name;
        let service_name: ServiceName = name.try_into().map_err(ipc_err("service name"))?;
        $node
            .service_builder(&service_name)
            .request_response::<$req, $resp>()
            .request_user_header::<$header>()
            .max_clients($limits.max_clients)
            .max_servers(2)
            .max_nodes($limits.max_nodes)
            .max_active_requests_per_client($limits.max_active_requests)
            .open_or_create()
            .map_err(ipc_err(name))?
    }};
}

fn doorbell(
    node: &Node<ipc::Service>,
    name: &str,
    limits: &Limits,
) -> Result<iceoryx2::port::listener::Listener<ipc::Service>, DaemonError> {
    let service_name: ServiceName = name.try_into().map_err(ipc_err("service name"))?;
    let service = node
        .service_builder(&service_name)
        .event()
        .max_notifiers(limits.max_clients * 2)
        .max_listeners(4)
        .max_nodes(limits.max_nodes)
        .open_or_create()
        .map_err(ipc_err(name))?;
    service.listener_builder().create().map_err(ipc_err(name))
}

fn serve_role(
    role: Role,
    served: &[Arc<Served>],
    config: &DaemonConfig,
    stop: &AtomicBool,
    ready: &std::sync::Barrier,
) -> Result<(), DaemonError> {
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(ipc_err("creating the node"))?;
    let limits = &config.limits;
    let mut listeners = Vec::new();
    let mut handlers: Vec<Box<dyn FnMut() -> Result<usize, DaemonError>>> = Vec::new();
    for s in served {
        let base = |kind: &str| wire::service_name(&s.name, kind);
        match role {
            Role::Cheap => {
                listeners.push(doorbell(&node, &base("doorbell"), limits)?);
                let info = rr_service!(
                    node,
                    base("info"),
                    limits,
                    wire::InfoRequest,
                    wire::InfoResponse
                )
                .server_builder()
                .create()
                .map_err(ipc_err("info server"))?;
                let predict = rr_service!(
                    node,
                    base("predict"),
                    limits,
                    wire::PredictRequest,
                    wire::PredictResponse
                )
                .server_builder()
                .create()
                .map_err(ipc_err("predict server"))?;
                let batch = rr_service!(
                    node,
                    base("batch"),
                    limits,
                    [wire::PredictRequest],
                    [wire::PredictResponse]
                )
                .server_builder()
                .initial_max_slice_len(64)
                .allocation_strategy(AllocationStrategy::PowerOfTwo)
                .create()
                .map_err(ipc_err("batch server"))?;
                let s = Arc::clone(s);
                let max_batch = limits.max_batch;
                handlers.push(Box::new(move || {
                    let mut handled = 0;
                    while let Some(request) = info.receive().map_err(ipc_err("info receive"))? {
                        let loaded = s.get();
                        let response = info_response(&loaded.db, request.payload());
                        if let Err(e) = request.send_copy(response) {
                            warn!("info response not delivered: {e:?}");
                        }
                        handled += 1;
                    }
                    while let Some(request) =
                        predict.receive().map_err(ipc_err("predict receive"))?
                    {
                        let loaded = s.get();
                        match request.loan_uninit() {
                            Ok(mut response) => {
                                predict_into(&loaded.db, request.payload(), response.payload_mut());
                                // SAFETY: predict_into initialised every field.
                                let response = unsafe { response.assume_init() };
                                if let Err(e) = response.send() {
                                    warn!("predict response not delivered: {e:?}");
                                }
                            }
                            Err(e) => warn!("no memory for a predict response: {e:?}"),
                        }
                        handled += 1;
                    }
                    while let Some(request) = batch.receive().map_err(ipc_err("batch receive"))? {
                        let loaded = s.get();
                        let items = request.payload();
                        let generation = loaded.db.generation();
                        let len = items.len();
                        let result = if len == 0 || len > max_batch {
                            request.loan_slice_uninit(1).map(|r| {
                                r.write_from_fn(|_| {
                                    wire::PredictResponse::error(
                                        wire::Status::OverLimit,
                                        generation,
                                    )
                                })
                            })
                        } else {
                            request.loan_slice_uninit(len).map(|mut r| {
                                predict_batch_into(&loaded.db, items, r.payload_mut());
                                // SAFETY: predict_batch_into initialised every element.
                                unsafe { r.assume_init() }
                            })
                        };
                        match result {
                            Ok(response) => {
                                if let Err(e) = response.send() {
                                    warn!("batch response not delivered: {e:?}");
                                }
                            }
                            Err(e) => warn!("no memory for a batch response of {len}: {e:?}"),
                        }
                        handled += 1;
                    }
                    Ok(handled)
                }));
            }
            Role::Probability => {
                listeners.push(doorbell(&node, &base("doorbell-probability"), limits)?);
                let server = rr_service!(
                    node,
                    base("probability"),
                    limits,
                    wire::ProbabilityRequest,
                    wire::ProbabilityResponse
                )
                .server_builder()
                .create()
                .map_err(ipc_err("probability server"))?;
                let empirical = rr_service!(
                    node,
                    base("probability-empirical"),
                    limits,
                    [f64],
                    wire::ProbabilityResponse,
                    wire::EmpiricalRequest
                )
                .server_builder()
                .create()
                .map_err(ipc_err("empirical probability server"))?;
                let s = Arc::clone(s);
                let max_samples = limits.max_samples;
                handlers.push(Box::new(move || {
                    let mut handled = 0;
                    while let Some(request) =
                        server.receive().map_err(ipc_err("probability receive"))?
                    {
                        let loaded = s.get();
                        let response = probability(&loaded, request.payload(), max_samples);
                        if let Err(e) = request.send_copy(response) {
                            warn!("probability response not delivered: {e:?}");
                        }
                        handled += 1;
                    }
                    while let Some(request) = empirical
                        .receive()
                        .map_err(ipc_err("empirical probability receive"))?
                    {
                        let loaded = s.get();
                        // The samples are read in place from the client's shared memory.
                        let response = probability_empirical(
                            &loaded,
                            request.user_header(),
                            request.payload(),
                            max_samples,
                        );
                        if let Err(e) = request.send_copy(response) {
                            warn!("empirical probability response not delivered: {e:?}");
                        }
                        handled += 1;
                    }
                    Ok(handled)
                }));
            }
        }
    }
    let waitset = WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(ipc_err("creating the waitset"))?;
    let _guards = listeners
        .iter()
        .map(|l| waitset.attach_notification(l))
        .collect::<Result<Vec<_>, _>>()
        .map_err(ipc_err("attaching doorbells"))?;
    ready.wait();
    // Only the cheap thread spins: a probability request takes milliseconds, so a wake-up's
    // microseconds do not matter there, while a second spinning thread would take the core
    // the predict thread (or the client) needs on a small machine.
    let wait = match role {
        Role::Cheap => config.wait,
        Role::Probability => WaitMode::Events,
    };
    let mut idle_rounds = 0u32;
    while !stop.load(Ordering::Relaxed) {
        let mut handled = 0;
        for h in handlers.iter_mut() {
            handled += h()?;
        }
        match wait {
            WaitMode::Spin => {
                if handled == 0 {
                    std::hint::spin_loop();
                    idle_rounds = idle_rounds.wrapping_add(1);
                    if idle_rounds % 1024 == 0 {
                        // Let the other threads of a 2-core machine run now and then.
                        std::thread::yield_now();
                    }
                }
            }
            WaitMode::Events => {
                if handled == 0 {
                    // Wake on any doorbell, or after a while to check `stop`; drain the
                    // listeners so the next wait blocks again.
                    waitset
                        .wait_and_process_once_with_timeout(
                            |_| CallbackProgression::Continue,
                            Duration::from_millis(50),
                        )
                        .map_err(ipc_err("waiting"))?;
                    for l in &listeners {
                        let _ = l.try_wait(|_| {});
                    }
                }
            }
        }
    }
    Ok(())
}

/// Batches at least this long are predicted on the rayon pool (in chunks of this size): below
/// it, handing work to other threads costs more than it saves.
const PARALLEL_BATCH: usize = 256;

/// Predicts every request of a batch into the loaned response slice, in place.
fn predict_batch_into(
    db: &Database,
    requests: &[wire::PredictRequest],
    out: &mut [std::mem::MaybeUninit<wire::PredictResponse>],
) {
    if requests.len() < PARALLEL_BATCH {
        for (request, slot) in requests.iter().zip(out.iter_mut()) {
            predict_into(db, request, slot);
        }
        return;
    }
    out.par_chunks_mut(PARALLEL_BATCH)
        .zip(requests.par_chunks(PARALLEL_BATCH))
        .for_each(|(slots, requests)| {
            for (request, slot) in requests.iter().zip(slots.iter_mut()) {
                predict_into(db, request, slot);
            }
        });
}

fn info_response(db: &Database, request: &wire::InfoRequest) -> wire::InfoResponse {
    let mut response = crate::wire::info_response(db);
    if request.layout_version != wire::LAYOUT_VERSION {
        response.header.status = wire::Status::BadLayout as u32;
    }
    response
}

/// Fills `out` with the prediction for `request` (every field written; no allocation).
fn predict_into(
    db: &Database,
    request: &wire::PredictRequest,
    out: &mut std::mem::MaybeUninit<wire::PredictResponse>,
) {
    let generation = db.generation();
    let error = |status| wire::PredictResponse::error(status, generation);
    if request.layout_version != wire::LAYOUT_VERSION {
        out.write(error(wire::Status::BadLayout));
        return;
    }
    let k = db.dims();
    let m = db.output_dims();
    if request.dims as usize != k || m > wire::MAX_OUTPUTS {
        out.write(error(wire::Status::BadDimension));
        return;
    }
    let predictor = Predictor::new(db);
    let mut e_y = [0.0; wire::MAX_OUTPUTS];
    let response = match predictor.predict_into(&request.error[..k], &mut e_y[..m]) {
        Ok(p) => crate::wire::predict_response(&p, &e_y[..m], generation),
        Err(PredictError::NonFinite { .. }) => error(wire::Status::NonFinite),
        Err(PredictError::WrongDims { .. } | PredictError::WrongOutputDims { .. }) => {
            error(wire::Status::BadDimension)
        }
        Err(e) => {
            warn!("predict failed: {e}");
            error(wire::Status::Internal)
        }
    };
    out.write(response);
}

fn probability(
    loaded: &Loaded,
    request: &wire::ProbabilityRequest,
    max_samples: usize,
) -> wire::ProbabilityResponse {
    let db = &loaded.db;
    let result = crate::wire::probability_query(request, db.dims(), db.output_dims(), max_samples)
        .and_then(|query| {
            with_predictor(loaded, query.criterion.as_ref(), |predictor| {
                integrate::integrate(predictor, &query.density, &query.params)
            })
        });
    crate::wire::probability_response(result, db.generation())
}

/// Runs `f` with a predictor for the criterion (the recorded one, or a cached table).
fn with_predictor<R>(
    loaded: &Loaded,
    criterion: Option<&Criterion>,
    f: impl FnOnce(&Predictor<'_>) -> R,
) -> Result<R, wire::Status> {
    let db = &loaded.db;
    let base = Predictor::new(db);
    match criterion {
        None => Ok(f(&base)),
        Some(c) => {
            let table = loaded
                .criteria
                .get(c, db)
                .map_err(|_| wire::Status::UnknownCriterion)?;
            let predictor = base
                .with_criterion(&table)
                .map_err(|_| wire::Status::Internal)?;
            Ok(f(&predictor))
        }
    }
}

/// Answers a `probability-empirical` request: the samples are read where the client wrote them.
fn probability_empirical(
    loaded: &Loaded,
    header: &wire::EmpiricalRequest,
    samples: &[f64],
    max_samples: usize,
) -> wire::ProbabilityResponse {
    let db = &loaded.db;
    let generation = db.generation();
    let fail = |status| wire::ProbabilityResponse::error(status, generation);
    if header.layout_version != wire::LAYOUT_VERSION {
        return fail(wire::Status::BadLayout);
    }
    let k = db.dims();
    if header.dims as usize != k || samples.len() % k != 0 {
        return fail(wire::Status::BadDimension);
    }
    if samples.is_empty() || samples.len() / k > max_samples {
        return fail(wire::Status::OverLimit);
    }
    if samples.iter().any(|v| !v.is_finite()) {
        return fail(wire::Status::NonFinite);
    }
    let Some(verdict) = crate::wire::verdict_from_code(header.verdict) else {
        return fail(wire::Status::BadRequest);
    };
    let result = crate::wire::criterion_from_wire(&header.criterion, db.output_dims()).and_then(
        |criterion| {
            with_predictor(loaded, criterion.as_ref(), |predictor| {
                integrate::integrate_empirical(predictor, k, samples, verdict)
            })
        },
    );
    crate::wire::probability_response(result, generation)
}
