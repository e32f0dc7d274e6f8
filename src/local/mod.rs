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

use std::cell::{Cell, RefCell};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use latticedb_client::{Client, ClientError, Prediction};
use latticedb_ipc_types as wire;

use crate::daemon::answers::{self, Loaded};
use crate::predict::{PredictError, Predictor, Verdict};

/// The predictors of one generation, made once: the plain one and the one with the smooth
/// model attached (`None` where the model could not be fitted).
pub(crate) struct Predictors<'a> {
    plain: Predictor<'a>,
    smooth: Option<Predictor<'a>>,
}

self_cell::self_cell!(
    /// A generation as opened from the snapshot, with its predictors.
    pub(crate) struct Opened {
        owner: Loaded,
        #[covariant]
        dependent: Predictors,
    }
);

/// One installed generation and the daemon instance that published it.
pub(crate) struct Generation {
    opened: Opened,
    instance: u64,
}

impl Generation {
    pub(crate) fn new(loaded: Loaded, instance: u64) -> Generation {
        let opened = Opened::new(loaded, |l| Predictors {
            plain: Predictor::new(&l.db),
            smooth: l.predictor_for(Verdict::Smooth),
        });
        Generation { opened, instance }
    }

    fn loaded(&self) -> &Loaded {
        self.opened.borrow_owner()
    }

    fn predictor_for(&self, verdict: Verdict) -> Option<Predictor<'_>> {
        match verdict {
            Verdict::Smooth => self.opened.borrow_dependent().smooth,
            _ => Some(*self.plain()),
        }
    }

    /// The predictor without the smooth model.
    fn plain(&self) -> &Predictor<'_> {
        &self.opened.borrow_dependent().plain
    }
}

/// What the loader thread and the predicting thread share.
#[derive(Default)]
struct Shared {
    /// Bumped at each installed generation, so that a prediction sees a change with one load.
    version: AtomicU64,
    current: Mutex<Option<Arc<Generation>>>,
    /// Why the last snapshot received could not be used ([`LocalClient::refused`]).
    refused: Mutex<Option<String>>,
    stop: AtomicBool,
}

/// Why [`LocalClient::predict_into`] gave no answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LocalError {
    /// No generation has been installed yet (no daemon publishes one, or the first is still
    /// being opened): ask [`LocalClient::predict`], which goes through the daemon.
    #[error("no snapshot of the database has been received yet; predict through the daemon")]
    NoSnapshot,
    /// The prediction itself failed (a wrong dimension, a coordinate that is not finite).
    #[error(transparent)]
    Predict(#[from] PredictError),
}

/// Where a [`LocalClient`]'s answers come from at the moment.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LocalStatus {
    /// The client's own copy of this generation.
    Local {
        /// Its generation.
        generation: u64,
    },
    /// No generation yet (no daemon publishes one, the first is still being opened, or every
    /// one received was refused: [`LocalClient::refused`] says why): the daemon answers, if
    /// one serves the name.
    RoundTrip,
}

/// A client that predicts in its own process on the daemon's published snapshot (see the
/// module documentation). Like [`Client`], it belongs to the thread that made it.
pub struct LocalClient {
    name: String,
    timeout: Duration,
    shared: Arc<Shared>,
    /// The generation this thread predicts on, and the version it was installed at.
    cached: RefCell<Option<Arc<Generation>>>,
    cached_version: Cell<u64>,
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
            cached: RefCell::new(None),
            cached_version: Cell::new(0),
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

    /// Why the last snapshot received could not be used, if it could not (whether or not an
    /// earlier generation answers meanwhile): a checksum, a truncation, memory not mapped.
    pub fn refused(&self) -> Option<String> {
        lock(&self.shared.refused).clone()
    }

    /// Where answers come from now.
    pub fn status(&self) -> LocalStatus {
        self.with_generation(|g| match g {
            Some(g) => LocalStatus::Local {
                generation: g.loaded().db.generation(),
            },
            None => LocalStatus::RoundTrip,
        })
    }

    /// Runs `f` on the generation installed last (taken at this call if a newer one was
    /// installed), `None` before the first: one atomic load and no reference count on the way.
    #[inline(always)]
    fn with_generation<R>(&self, f: impl FnOnce(Option<&Generation>) -> R) -> R {
        let version = self.shared.version.load(Ordering::Acquire);
        if self.cached_version.get() != version {
            *self.cached.borrow_mut() = lock(&self.shared.current).clone();
            self.cached_version.set(version);
        }
        f(self.cached.borrow().as_deref())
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
        let request = Client::request(error, verdict)?;
        let response = self.with_generation(|g| {
            g.map(|g| {
                let mut response =
                    answers::predict_by(&g.loaded().db, &request, |v| g.predictor_for(v));
                response.header.instance = g.instance;
                response
            })
        });
        match response {
            Some(response) => Prediction::from_wire(&response),
            None => self.remote(|c| c.predict_with(error, verdict)),
        }
    }

    /// The in-process call on the generation installed last: [`Predictor::predict_into`] with
    /// the cautious verdict (`e_y`: M values), nothing converted, the fastest answer there is.
    /// [`LocalError::NoSnapshot`] before a first generation ([`Self::predict`] answers through
    /// the daemon then); [`Self::status`] says which generation answers.
    #[inline]
    pub fn predict_into(
        &self,
        error: &[f64],
        e_y: &mut [f64],
    ) -> Result<crate::predict::Prediction, LocalError> {
        self.with_generation(|g| match g {
            Some(g) => Ok(g.plain().predict_into(error, e_y)?),
            None => Err(LocalError::NoSnapshot),
        })
    }

    /// The in-process batch on the generation installed last: [`Predictor::predict_batch`]
    /// (cautious verdict, eight cell searches interleaved, this thread) into `e_y` (M values
    /// per error) and `out` (one answer per error), nothing converted.
    /// [`LocalError::NoSnapshot`] before a first generation.
    pub fn predict_batch_into(
        &self,
        errors: &[f64],
        e_y: &mut [f64],
        out: &mut [Result<crate::predict::Prediction, PredictError>],
    ) -> Result<(), LocalError> {
        self.with_generation(|g| match g {
            Some(g) => Ok(g.plain().predict_batch(errors, e_y, out)?),
            None => Err(LocalError::NoSnapshot),
        })
    }

    /// Predicts every error of `errors` (row-major, K coordinates each) with `verdict`, in
    /// this thread, eight cell searches interleaved: [`Client::predict_batch_with`], answered
    /// in this process.
    pub fn predict_batch_with(
        &self,
        errors: &[f64],
        verdict: u32,
    ) -> Result<Vec<Prediction>, ClientError> {
        let answered = self.with_generation(|g| {
            g.map(|g| {
                let k = g.loaded().db.dims();
                Client::check_rows(errors, k)?;
                let requests = errors
                    .chunks_exact(k)
                    .map(|e| Client::request(e, verdict))
                    .collect::<Result<Vec<_>, _>>()?;
                let generation = g.loaded().db.generation();
                let mut slots = vec![
                    wire::PredictResponse::error(wire::Status::Ok, generation);
                    requests.len()
                ];
                answers::predict_many(g.loaded(), &requests, &mut slots);
                slots
                    .iter_mut()
                    .map(|r| {
                        r.header.instance = g.instance;
                        Prediction::from_wire(r)
                    })
                    .collect()
            })
        });
        match answered {
            Some(answers) => answers,
            None => self.remote(|c| c.predict_batch_with(errors, verdict)),
        }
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

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}
