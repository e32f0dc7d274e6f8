//! Local mode: predictions computed in the client's own process on the snapshot a daemon
//! publishes of each generation of its database ([`crate::daemon`] publishes it on the
//! database's `snapshot` service), at in-process speed and below any IPC floor, while the
//! daemon keeps validation, hot swap and refinement.
//!
//! A [`LocalClient`] subscribes on a thread of its own ([`loader`]), which copies each
//! generation it receives into private memory, opens it with every check of
//! [`Database::from_bytes`] (a snapshot is shared memory other processes can map: it is never
//! trusted more than a file) and fits the smooth model as the daemon does, then installs it;
//! predictions never wait for that: they answer on the generation installed last, and take the
//! new one at their next call. The answers are the daemon's own ([`answers`] on the same
//! bytes), so they are bit for bit those of a round trip. Until a first generation is
//! installed, and for what has no local answer, the client asks the daemon
//! ([`latticedb_client::Client`]).

mod loader;

use std::cell::RefCell;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use latticedb_client::{Client, ClientError, Prediction};
use latticedb_ipc_types as wire;

use crate::daemon::answers::{self, Loaded};

/// One installed generation: the database as opened from the snapshot, and the daemon
/// instance that published it.
pub(crate) struct Generation {
    loaded: Loaded,
    instance: u64,
}

/// What the loader thread and the predicting thread share.
#[derive(Default)]
struct Shared {
    /// Bumped at each installed generation, so that a prediction sees a change with one load.
    version: AtomicU64,
    current: Mutex<Option<Arc<Generation>>>,
    /// Why the last snapshot received could not be used (shown by [`LocalClient::status`]).
    refused: Mutex<Option<String>>,
    stop: AtomicBool,
}

/// Where a [`LocalClient`]'s answers come from at the moment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LocalStatus {
    /// The client's own copy of this generation.
    Local {
        /// Its generation.
        generation: u64,
    },
    /// No generation yet (no daemon publishes one, or the first is still being opened): the
    /// daemon answers, if one serves the name.
    RoundTrip {
        /// Why the last snapshot received was refused, if one was.
        refused: Option<String>,
    },
}

/// A client that predicts in its own process on the daemon's published snapshot (see the
/// module documentation). Like [`Client`], it belongs to the thread that made it.
pub struct LocalClient {
    name: String,
    timeout: Duration,
    shared: Arc<Shared>,
    /// The generation this thread predicts on, and the version it was installed at.
    cached: RefCell<(u64, Option<Arc<Generation>>)>,
    remote: RefCell<Option<Client>>,
    loader: Option<std::thread::JoinHandle<()>>,
}

impl LocalClient {
    /// A local client of the database served as `name`; returns at once. Whether a daemon
    /// serves it yet or not, the client subscribes to its snapshots (a daemon started later is
    /// found, one restarted is followed) and keeps predicting on the last generation it
    /// installed if the daemon stops. `timeout` bounds every round trip it makes.
    pub fn connect(name: &str, timeout: Duration) -> Result<LocalClient, ClientError> {
        let shared = Arc::new(Shared::default());
        let loader = {
            let (name, shared) = (name.to_string(), Arc::clone(&shared));
            std::thread::Builder::new()
                .name("latticedb-local".into())
                .spawn(move || loader::run(&name, &shared))
                .map_err(|e| ClientError::BadInput(format!("starting the local loader: {e}")))?
        };
        Ok(LocalClient {
            name: name.to_string(),
            timeout,
            shared,
            cached: RefCell::new((0, None)),
            remote: RefCell::new(None),
            loader: Some(loader),
        })
    }

    /// Waits up to `limit` for a first generation to be installed; true once there is one.
    pub fn wait_for_snapshot(&self, limit: Duration) -> bool {
        let started = Instant::now();
        while self.shared.version.load(Ordering::Acquire) == 0 {
            if started.elapsed() >= limit {
                return false;
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        true
    }

    /// Where answers come from now.
    pub fn status(&self) -> LocalStatus {
        match self.generation() {
            Some(g) => LocalStatus::Local {
                generation: g.loaded.db.generation(),
            },
            None => LocalStatus::RoundTrip {
                refused: lock(&self.shared.refused).clone(),
            },
        }
    }

    /// The generation installed last (taken at this call if a newer one was installed).
    fn generation(&self) -> Option<Arc<Generation>> {
        let version = self.shared.version.load(Ordering::Acquire);
        let mut cached = self.cached.borrow_mut();
        if cached.0 != version {
            *cached = (version, lock(&self.shared.current).clone());
        }
        cached.1.clone()
    }

    /// The round-trip client, connected at its first use.
    fn remote<R>(
        &self,
        f: impl FnOnce(&Client) -> Result<R, ClientError>,
    ) -> Result<R, ClientError> {
        let mut remote = self.remote.borrow_mut();
        if remote.is_none() {
            *remote = Some(Client::connect_with_timeout(&self.name, self.timeout)?);
        }
        f(remote.as_ref().expect("connected above"))
    }

    /// Predicts the outcome of one input error (physical units), `success` by the cautious
    /// verdict: [`Client::predict`], answered in this process.
    pub fn predict(&self, error: &[f64]) -> Result<Prediction, ClientError> {
        self.predict_with(error, wire::verdict::CAUTIOUS)
    }

    /// [`Self::predict`] with `success` by `verdict` (a [`wire::verdict`] code).
    pub fn predict_with(&self, error: &[f64], verdict: u32) -> Result<Prediction, ClientError> {
        let Some(g) = self.generation() else {
            return self.remote(|c| c.predict_with(error, verdict));
        };
        let request = request(error, verdict)?;
        let mut response = answers::predict(&g.loaded, &request);
        response.header.instance = g.instance;
        Prediction::from_wire(&response)
    }

    /// Predicts every error of `errors` (row-major, K coordinates each) with `verdict`, in
    /// this thread, eight cell searches interleaved: [`Client::predict_batch_with`], answered
    /// in this process.
    pub fn predict_batch_with(
        &self,
        errors: &[f64],
        verdict: u32,
    ) -> Result<Vec<Prediction>, ClientError> {
        let Some(g) = self.generation() else {
            return self.remote(|c| c.predict_batch_with(errors, verdict));
        };
        let k = g.loaded.db.dims();
        if errors.len() % k != 0 {
            return Err(ClientError::BadInput(format!(
                "{} values are not a whole number of {k}-coordinate errors",
                errors.len()
            )));
        }
        let requests = errors
            .chunks_exact(k)
            .map(|e| request(e, verdict))
            .collect::<Result<Vec<_>, _>>()?;
        let generation = g.loaded.db.generation();
        let mut slots =
            vec![wire::PredictResponse::error(wire::Status::Ok, generation); requests.len()];
        answers::predict_many(&g.loaded, &requests, &mut slots);
        slots
            .iter_mut()
            .map(|r| {
                r.header.instance = g.instance;
                Prediction::from_wire(r)
            })
            .collect()
    }
}

impl Drop for LocalClient {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        if let Some(loader) = self.loader.take() {
            let _ = loader.join();
        }
    }
}

/// The wire request of one error (checked as the round trip checks it).
fn request(error: &[f64], verdict: u32) -> Result<wire::PredictRequest, ClientError> {
    if error.len() > wire::MAX_DIMS {
        return Err(ClientError::BadInput(format!(
            "{} error coordinates; at most {} fit a request",
            error.len(),
            wire::MAX_DIMS
        )));
    }
    let mut request = wire::PredictRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: error.len() as u32,
        verdict,
        reserved: 0,
        error: [0.0; wire::MAX_DIMS],
    };
    request.error[..error.len()].copy_from_slice(error);
    Ok(request)
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}
