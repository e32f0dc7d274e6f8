//! The [`Client`]: a connection to one served database, and its cheap calls (`info`,
//! `predict`). Batches are in `batch.rs`, probabilities in `probability.rs`, and how a request
//! survives a daemon restart in `connection.rs`.

use std::cell::RefCell;
use std::time::Duration;

use iceoryx2::prelude::*;
use latticedb_ipc_types as wire;

use crate::connection::Connection;
use crate::error::ipc;
use crate::wait::{BatchPace, WaitChoice};
use crate::{ClientError, Info, Prediction, RESEND_AFTER, YIELD_FOR};

/// A connection to one served database.
pub struct Client {
    /// The database's name (the served file's stem).
    pub(crate) name: String,
    /// How long a call waits for its answer (probability requests 10 s at least).
    pub(crate) timeout: Duration,
    /// The current connection, replaced by a fresh one when its daemon is gone.
    pub(crate) connection: RefCell<Connection>,
    /// The description the daemon gave when connecting.
    pub(crate) info: Info,
    /// The batch request being written (74 KB: kept, not rebuilt on the stack per call).
    pub(crate) batch_buffer: RefCell<Box<wire::BatchRequest>>,
    /// The daemon's pace on batches as this client has seen it.
    pub(crate) pace: BatchPace,
    /// Whether this client's batches are answered sooner when it sleeps or when it yields.
    pub(crate) waits: WaitChoice,
}

impl std::fmt::Debug for Client {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Client").field("name", &self.name).finish()
    }
}

impl Client {
    /// Connects to database `name` (the served file's stem), waiting up to 5 s for a daemon.
    pub fn connect(name: &str) -> Result<Client, ClientError> {
        Client::connect_with_timeout(name, Duration::from_secs(5))
    }

    /// Connects, waiting up to `timeout` for a daemon to serve `name`; calls time out after
    /// `timeout` too (10 s at least for probability requests). A daemon full at its client limit
    /// is reported at once ([`ClientError::Full`]).
    pub fn connect_with_timeout(name: &str, timeout: Duration) -> Result<Client, ClientError> {
        // iceoryx2 reports a missing config file as a warning; keep a robot's stderr clean
        // unless IOX2_LOG_LEVEL asks for more.
        set_log_level_from_env_or(LogLevel::Error);
        let (connection, info) = Client::open_within(name, timeout)?;
        Ok(Client {
            name: name.to_string(),
            timeout,
            connection: RefCell::new(connection),
            info,
            batch_buffer: RefCell::new(Box::new(wire::BatchRequest {
                layout_version: wire::LAYOUT_VERSION,
                count: 0,
                requests: [empty_request(); wire::BATCH_CAPACITY],
            })),
            pace: BatchPace::default(),
            waits: WaitChoice::default(),
        })
    }

    /// The database's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The description the daemon gave when connecting (`info()` asks again).
    pub fn described(&self) -> &Info {
        &self.info
    }

    /// The database's description.
    pub fn info(&self) -> Result<Info, ClientError> {
        self.call(
            RESEND_AFTER,
            self.timeout,
            YIELD_FOR,
            |c| {
                let pending = c
                    .info
                    .send_copy(wire::InfoRequest {
                        layout_version: wire::LAYOUT_VERSION,
                        reserved: 0,
                    })
                    .map_err(ipc("sending info"))?;
                c.doorbell.notify().map_err(ipc("ringing the doorbell"))?;
                Ok(pending)
            },
            |p| {
                Ok(p.receive()
                    .map_err(ipc("receiving info"))?
                    .map(|r| *r.payload()))
            },
        )
        .and_then(|r| Info::from_wire(&r))
    }

    /// Checks that `values` are one or more whole rows of `k` coordinates (errors or samples
    /// of a `k`-dimensional database).
    pub fn check_rows(values: &[f64], k: usize) -> Result<(), ClientError> {
        let k = k.max(1);
        if values.is_empty() || values.len() % k != 0 {
            return Err(ClientError::BadInput(format!(
                "{} values are not a whole number of {k}-coordinate errors",
                values.len()
            )));
        }
        Ok(())
    }

    /// The wire request for one error answered by `verdict`; more coordinates than a request
    /// holds are bad input.
    pub fn request(error: &[f64], verdict: u32) -> Result<wire::PredictRequest, ClientError> {
        if error.len() > wire::MAX_DIMS {
            return Err(ClientError::BadInput(format!(
                "{} error coordinates; at most {} fit a request",
                error.len(),
                wire::MAX_DIMS
            )));
        }
        let mut request = empty_request();
        request.dims = error.len() as u32;
        request.verdict = verdict;
        request.error[..error.len()].copy_from_slice(error);
        Ok(request)
    }

    /// Predicts the outcome of one input error (physical units), `success` by the cautious
    /// verdict (the default). No allocation.
    pub fn predict(&self, error: &[f64]) -> Result<Prediction, ClientError> {
        self.predict_with(error, wire::verdict::CAUTIOUS)
    }

    /// [`Self::predict`] with `success` by `verdict` (a [`wire::verdict`] code,
    /// [`wire::verdict::SMOOTH`] among them).
    pub fn predict_with(&self, error: &[f64], verdict: u32) -> Result<Prediction, ClientError> {
        let request = Client::request(error, verdict)?;
        let r = self.call(
            RESEND_AFTER,
            self.timeout,
            YIELD_FOR,
            |c| {
                let port = c.predict_port()?;
                let pending = port.send_copy(request).map_err(ipc("sending predict"))?;
                c.doorbell.notify().map_err(ipc("ringing the doorbell"))?;
                Ok(pending)
            },
            |p| {
                Ok(p.receive()
                    .map_err(ipc("receiving predict"))?
                    .map(|r| *r.payload()))
            },
        )?;
        Prediction::from_wire(&r)
    }
}

/// A predict request of no coordinates: what every request starts from, and what fills the
/// batch buffer's unused slots.
fn empty_request() -> wire::PredictRequest {
    wire::PredictRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: 0,
        verdict: wire::verdict::CAUTIOUS,
        reserved: 0,
        error: [0.0; wire::MAX_DIMS],
    }
}
