//! Rust client of the latticedb prediction daemon: one call per question, answered over iceoryx2
//! shared memory by `latticedb serve` on the same machine.
//!
//! ```no_run
//! let client = latticedb_client::Client::connect("grasp-2d-12")?;
//! let p = client.predict(&[0.01, 0.005])?; // metres, as the database's axes say
//! println!("success {} margin {}", p.success, p.margin_lattice_units);
//! # Ok::<(), latticedb_client::ClientError>(())
//! ```
//!
//! Inputs are in the database's physical units (see [`Info`]). `predict` does not allocate. A
//! client is for one thread (iceoryx2's ports are not shared across threads); open one per
//! thread.

#![warn(missing_docs)]

use std::time::{Duration, Instant};

use iceoryx2::port::client::Client as IpcClient;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use latticedb_ipc_types as wire;

pub use wire::Status;

/// Why a call failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No daemon serves this database (within the connect timeout).
    #[error(
        "no latticedb daemon serves {name:?} (waited {waited:?}); start one with `latticedb serve`"
    )]
    NotServed {
        /// Database name.
        name: String,
        /// How long we waited.
        waited: Duration,
    },
    /// The daemon did not answer in time.
    #[error("the daemon did not answer within {0:?}")]
    Timeout(Duration),
    /// The daemon answered with an error status.
    #[error("the daemon refused the request: {}", .0.describe())]
    Refused(Status),
    /// The input does not fit the wire format.
    #[error("{0}")]
    BadInput(String),
    /// iceoryx2 failed.
    #[error("iceoryx2: {0}")]
    Ipc(String),
}

/// How long a waiting call busy-polls before it starts yielding its core.
pub const SPIN_FOR: Duration = Duration::from_micros(10);

/// How long a waiting call yields its core before it starts sleeping.
pub const YIELD_FOR: Duration = Duration::from_millis(2);

fn ipc<E: std::fmt::Debug>(e: E) -> ClientError {
    ClientError::Ipc(format!("{e:?}"))
}

/// A database's description.
#[derive(Debug, Clone, PartialEq)]
pub struct Info {
    /// Subtask name.
    pub subtask: String,
    /// Error dimension K.
    pub dims: usize,
    /// Output dimension M.
    pub output_dims: usize,
    /// Lattice directions.
    pub directions: usize,
    /// Stored samples.
    pub samples: u64,
    /// Simulations behind the database (grows while the daemon refines it).
    pub simulations: u64,
    /// Physical amount per lattice unit of each error coordinate.
    pub scales: Vec<f64>,
    /// Radial step, lattice units.
    pub epsilon_lattice_units: f64,
    /// Maximal sampled radius D, lattice units.
    pub max_radius_lattice_units: f64,
    /// The [`wire::verdict`] code of the verdict [`Prediction::success`] carries.
    pub default_verdict: u32,
    /// The [`wire::verdict`] code probabilities are integrated with by default.
    pub default_probability_verdict: u32,
    /// Generation of the database that answered.
    pub generation: u64,
}

/// One prediction (fixed size: no allocation).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Inside the sampled ball (false: "unknown", beyond D).
    pub known: bool,
    /// The default verdict (see [`Info::default_verdict`]): the cautious verdict, the boundary
    /// radius interpolated over the cell's corners read at `r sqrt(sum w)`.
    pub success: bool,
    /// The unbiased boundary verdict (corners read at the error's own radius).
    pub success_boundary: bool,
    /// The paper's conservative verdict.
    pub success_conservative: bool,
    /// The optimistic verdict (some corner succeeds at the error's radius).
    pub success_optimistic: bool,
    /// Success indicator interpolated at the corner radius, in [0, 1] (NaN beyond the sampled
    /// ball).
    pub success_interpolated: f64,
    /// Scaled radius of the input, lattice units.
    pub radius_lattice_units: f64,
    /// Where the default verdict changes along the input's direction, lattice units.
    pub boundary_radius_lattice_units: f64,
    /// Signed distance to it, lattice units (positive where the verdict is success).
    pub margin_lattice_units: f64,
    /// Where the unbiased boundary verdict changes along the input's direction, lattice units.
    pub unbiased_boundary_radius_lattice_units: f64,
    /// The conservative boundary radius along the input's direction, lattice units.
    pub conservative_boundary_radius_lattice_units: f64,
    /// Whether `e_y` is extrapolated from the rays' outermost samples (the error lies between
    /// the hull's facets scaled to D and the ball of radius D).
    pub e_y_extrapolated: bool,
    /// The cell.
    pub cell: u32,
    /// Output error (first `output_dims` entries), physical units.
    pub e_y: [f64; wire::MAX_OUTPUTS],
    /// Number of output coordinates.
    pub output_dims: usize,
    /// Generation of the database that answered.
    pub generation: u64,
}

impl Prediction {
    fn from_wire(r: &wire::PredictResponse) -> Result<Prediction, ClientError> {
        let status = Status::from_code(r.header.status);
        if status != Status::Ok {
            return Err(ClientError::Refused(status));
        }
        Ok(Prediction {
            known: r.known != 0,
            success: r.success != 0,
            success_boundary: r.success_boundary != 0,
            success_conservative: r.success_conservative != 0,
            success_optimistic: r.success_optimistic != 0,
            success_interpolated: r.success_interpolated,
            radius_lattice_units: r.radius_lattice_units,
            boundary_radius_lattice_units: r.boundary_radius_lattice_units,
            margin_lattice_units: r.margin_lattice_units,
            unbiased_boundary_radius_lattice_units: r.unbiased_boundary_radius_lattice_units,
            conservative_boundary_radius_lattice_units: r
                .conservative_boundary_radius_lattice_units,
            e_y_extrapolated: r.e_y_extrapolated != 0,
            cell: r.cell,
            e_y: r.e_y,
            output_dims: r.output_dims as usize,
            generation: r.header.generation,
        })
    }

    /// The output error.
    pub fn e_y(&self) -> &[f64] {
        &self.e_y[..self.output_dims.min(wire::MAX_OUTPUTS)]
    }
}

/// A success probability.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Probability {
    /// Estimated probability (mass beyond D excluded).
    pub probability: f64,
    /// Its standard error (of the estimator).
    pub standard_error: f64,
    /// The probability under the conservative verdict: the low end of the bracket the
    /// database's representation allows.
    pub probability_conservative: f64,
    /// The probability under the optimistic verdict: the high end of the bracket.
    pub probability_optimistic: f64,
    /// Probability mass beyond D.
    pub mass_beyond: f64,
    /// Points or directions evaluated.
    pub samples: u64,
    /// Independent scramblings behind the standard error.
    pub replicates: u32,
    /// The [`wire::estimator`] code used.
    pub estimator: u32,
    /// Generation of the database that answered.
    pub generation: u64,
}

/// A connection to one served database.
pub struct Client {
    name: String,
    timeout: Duration,
    info: IpcClient<ipc::Service, wire::InfoRequest, (), wire::InfoResponse, ()>,
    predict: IpcClient<ipc::Service, wire::PredictRequest, (), wire::PredictResponse, ()>,
    batch: IpcClient<ipc::Service, [wire::PredictRequest], (), [wire::PredictResponse], ()>,
    probability:
        IpcClient<ipc::Service, wire::ProbabilityRequest, (), wire::ProbabilityResponse, ()>,
    empirical:
        IpcClient<ipc::Service, [f64], wire::EmpiricalRequest, wire::ProbabilityResponse, ()>,
    doorbell: Notifier<ipc::Service>,
    doorbell_probability: Notifier<ipc::Service>,
    dims: usize,
    // Keep the node last: ports must drop before it.
    _node: Node<ipc::Service>,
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
    /// `timeout` too (10 s at least for probability requests).
    pub fn connect_with_timeout(name: &str, timeout: Duration) -> Result<Client, ClientError> {
        // iceoryx2 reports a missing config file as a warning; keep a robot's stderr clean
        // unless IOX2_LOG_LEVEL asks for more.
        set_log_level_from_env_or(LogLevel::Error);
        let started = Instant::now();
        // A daemon that is starting (or cleaning up after a killed predecessor) creates and
        // removes services while we open them: retry the whole connection until the timeout.
        // Ports opened on a killed daemon's stale services never get an answer, so each attempt
        // probes with `info`, waiting twice as long as the attempt before (a slow but live
        // daemon is still reached).
        let mut probe = Duration::from_millis(250);
        loop {
            let left = timeout.saturating_sub(started.elapsed());
            match Client::try_connect(name, timeout, probe.min(left.max(Duration::from_millis(1))))
            {
                Ok(client) => return Ok(client),
                Err(ClientError::BadInput(e)) => return Err(ClientError::BadInput(e)),
                Err(_) if started.elapsed() < timeout => {
                    probe *= 2;
                    std::thread::sleep(Duration::from_millis(10));
                }
                Err(ClientError::Ipc(_) | ClientError::Timeout(_)) => {
                    return Err(ClientError::NotServed {
                        name: name.to_string(),
                        waited: started.elapsed(),
                    })
                }
                Err(e) => return Err(e),
            }
        }
    }

    fn try_connect(name: &str, timeout: Duration, probe: Duration) -> Result<Client, ClientError> {
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(ipc)?;
        let service_name = |kind: &str| -> Result<ServiceName, ClientError> {
            wire::service_name(name, kind)
                .as_str()
                .try_into()
                .map_err(|e| ClientError::BadInput(format!("database name {name:?}: {e:?}")))
        };
        // Opens the request-response service `kind` and returns its client builder (slice
        // services add their allocation options before `create`).
        macro_rules! client_of {
            ($kind:literal, $req:ty, $resp:ty) => {
                client_of!($kind, $req, $resp, ())
            };
            ($kind:literal, $req:ty, $resp:ty, $header:ty) => {
                node.service_builder(&service_name($kind)?)
                    .request_response::<$req, $resp>()
                    .request_user_header::<$header>()
                    .open()
                    .map_err(ipc)?
                    .client_builder()
            };
        }
        let predict = client_of!("predict", wire::PredictRequest, wire::PredictResponse)
            .create()
            .map_err(ipc)?;
        let info = client_of!("info", wire::InfoRequest, wire::InfoResponse)
            .create()
            .map_err(ipc)?;
        let batch = client_of!("batch", [wire::PredictRequest], [wire::PredictResponse])
            .initial_max_slice_len(64)
            .allocation_strategy(AllocationStrategy::PowerOfTwo)
            .create()
            .map_err(ipc)?;
        let probability = client_of!(
            "probability",
            wire::ProbabilityRequest,
            wire::ProbabilityResponse
        )
        .create()
        .map_err(ipc)?;
        let empirical = client_of!(
            "probability-empirical",
            [f64],
            wire::ProbabilityResponse,
            wire::EmpiricalRequest
        )
        .initial_max_slice_len(1024)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .create()
        .map_err(ipc)?;
        let notifier = |kind: &str| -> Result<Notifier<ipc::Service>, ClientError> {
            node.service_builder(&service_name(kind)?)
                .event()
                .open()
                .map_err(ipc)?
                .notifier_builder()
                .create()
                .map_err(ipc)
        };
        let doorbell = notifier("doorbell")?;
        let doorbell_probability = notifier("doorbell-probability")?;
        let mut client = Client {
            name: name.to_string(),
            timeout,
            info,
            predict,
            batch,
            probability,
            empirical,
            doorbell,
            doorbell_probability,
            dims: 0,
            _node: node,
        };
        // Answered only by a live daemon: stale services of a killed one time out here.
        client.dims = client.info_within(probe)?.dims;
        Ok(client)
    }

    /// The database's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Waits for the first response of `pending`: spins for up to [`SPIN_FOR`] (a predict is
    /// answered within that on an idle machine), then yields the core to other threads (the
    /// daemon itself may be waiting for it when many clients share few cores) up to
    /// [`YIELD_FOR`], then sleeps in short steps.
    fn wait<T, F>(&self, timeout: Duration, poll: F) -> Result<T, ClientError>
    where
        F: FnMut() -> Result<Option<T>, ClientError>,
    {
        Client::wait_with(timeout, YIELD_FOR, poll)
    }

    /// [`Self::wait`] yielding only until `yield_for`: a long computation (a big batch) is
    /// better waited for asleep, leaving both cores to the daemon's workers.
    fn wait_with<T, F>(
        timeout: Duration,
        yield_for: Duration,
        mut poll: F,
    ) -> Result<T, ClientError>
    where
        F: FnMut() -> Result<Option<T>, ClientError>,
    {
        let started = Instant::now();
        let mut polls = 0u32;
        loop {
            if let Some(v) = poll()? {
                return Ok(v);
            }
            polls = polls.wrapping_add(1);
            if polls % 16 != 0 {
                std::hint::spin_loop();
                continue;
            }
            let waited = started.elapsed();
            if waited > timeout {
                return Err(ClientError::Timeout(timeout));
            }
            if waited < SPIN_FOR {
                std::hint::spin_loop();
            } else if waited < yield_for {
                std::thread::yield_now();
            } else {
                std::thread::sleep(Duration::from_micros(20));
            }
        }
    }

    /// The database's description.
    pub fn info(&self) -> Result<Info, ClientError> {
        self.info_within(self.timeout)
    }

    fn info_within(&self, timeout: Duration) -> Result<Info, ClientError> {
        let pending = self
            .info
            .send_copy(wire::InfoRequest {
                layout_version: wire::LAYOUT_VERSION,
                reserved: 0,
            })
            .map_err(ipc)?;
        self.doorbell.notify().map_err(ipc)?;
        let r = self.wait(timeout, || {
            Ok(pending.receive().map_err(ipc)?.map(|r| *r.payload()))
        })?;
        let status = Status::from_code(r.header.status);
        if status != Status::Ok {
            return Err(ClientError::Refused(status));
        }
        let dims = (r.dims as usize).min(wire::MAX_DIMS);
        let end = r
            .subtask
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(r.subtask.len());
        Ok(Info {
            subtask: String::from_utf8_lossy(&r.subtask[..end]).into_owned(),
            dims,
            output_dims: r.output_dims as usize,
            directions: r.directions as usize,
            samples: r.samples,
            simulations: r.simulations,
            scales: r.scales[..dims].to_vec(),
            epsilon_lattice_units: r.epsilon_lattice_units,
            max_radius_lattice_units: r.max_radius_lattice_units,
            default_verdict: r.default_verdict,
            default_probability_verdict: r.default_probability_verdict,
            generation: r.header.generation,
        })
    }

    fn request(error: &[f64]) -> Result<wire::PredictRequest, ClientError> {
        if error.len() > wire::MAX_DIMS {
            return Err(ClientError::BadInput(format!(
                "{} error coordinates; at most {} fit a request",
                error.len(),
                wire::MAX_DIMS
            )));
        }
        let mut e = [0.0; wire::MAX_DIMS];
        e[..error.len()].copy_from_slice(error);
        Ok(wire::PredictRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: error.len() as u32,
            error: e,
        })
    }

    /// Predicts the outcome of one input error (physical units). No allocation.
    pub fn predict(&self, error: &[f64]) -> Result<Prediction, ClientError> {
        let request = Client::request(error)?;
        let pending = self.predict.send_copy(request).map_err(ipc)?;
        self.doorbell.notify().map_err(ipc)?;
        let r = self.wait(self.timeout, || {
            Ok(pending.receive().map_err(ipc)?.map(|r| *r.payload()))
        })?;
        Prediction::from_wire(&r)
    }

    /// Predicts many input errors in one round trip; `errors` holds K values per error.
    pub fn predict_batch(&self, errors: &[f64]) -> Result<Vec<Prediction>, ClientError> {
        let k = self.dims.max(1);
        if errors.is_empty() || errors.len() % k != 0 {
            return Err(ClientError::BadInput(format!(
                "{} values are not a whole number of {k}-coordinate errors",
                errors.len()
            )));
        }
        let n = errors.len() / k;
        let mut requests = Vec::with_capacity(n);
        for e in errors.chunks_exact(k) {
            requests.push(Client::request(e)?);
        }
        let loan = self.batch.loan_slice_uninit(n).map_err(ipc)?;
        let loan = loan.write_from_fn(|i| requests[i]);
        let pending = loan.send().map_err(ipc)?;
        self.doorbell.notify().map_err(ipc)?;
        // Beyond a few dozen errors the daemon computes on all cores for a while: sleep.
        let yield_for = if n > 64 { SPIN_FOR } else { YIELD_FOR };
        Client::wait_with(self.timeout, yield_for, || {
            let Some(response) = pending.receive().map_err(ipc)? else {
                return Ok(None);
            };
            let items = response.payload();
            if items.len() == 1 && n != 1 {
                return Err(ClientError::Refused(Status::from_code(
                    items[0].header.status,
                )));
            }
            items
                .iter()
                .map(Prediction::from_wire)
                .collect::<Result<Vec<_>, _>>()
                .map(Some)
        })
    }

    /// Success probability for a raw wire request (see [`gaussian`] for the common case).
    pub fn success_probability(
        &self,
        request: &wire::ProbabilityRequest,
    ) -> Result<Probability, ClientError> {
        let pending = self.probability.send_copy(*request).map_err(ipc)?;
        self.await_probability(|| Ok(pending.receive().map_err(ipc)?.map(|r| *r.payload())))
    }

    /// Success probability of an empirical error set: `samples` holds K values per error
    /// (physical units), e.g. measured pose errors of a real camera. The samples are written once
    /// into shared memory and read there by the daemon. `verdict` is a [`wire::verdict`] code.
    pub fn success_probability_empirical(
        &self,
        samples: &[f64],
        verdict: u32,
        criterion: &wire::Criterion,
    ) -> Result<Probability, ClientError> {
        let k = self.dims.max(1);
        if samples.is_empty() || samples.len() % k != 0 {
            return Err(ClientError::BadInput(format!(
                "{} values are not a whole number of {k}-coordinate errors",
                samples.len()
            )));
        }
        let mut loan = self
            .empirical
            .loan_slice_uninit(samples.len())
            .map_err(ipc)?;
        *loan.user_header_mut() = wire::EmpiricalRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: k as u32,
            verdict,
            reserved: 0,
            criterion: *criterion,
        };
        let pending = loan.write_from_slice(samples).send().map_err(ipc)?;
        self.await_probability(|| Ok(pending.receive().map_err(ipc)?.map(|r| *r.payload())))
    }

    /// Rings the probability doorbell and waits (10 s at least) for the response `poll` yields.
    fn await_probability<F>(&self, poll: F) -> Result<Probability, ClientError>
    where
        F: FnMut() -> Result<Option<wire::ProbabilityResponse>, ClientError>,
    {
        self.doorbell_probability.notify().map_err(ipc)?;
        let r = self.wait(self.timeout.max(Duration::from_secs(10)), poll)?;
        Client::probability_from_wire(&r)
    }

    fn probability_from_wire(r: &wire::ProbabilityResponse) -> Result<Probability, ClientError> {
        let status = Status::from_code(r.header.status);
        if status != Status::Ok {
            return Err(ClientError::Refused(status));
        }
        Ok(Probability {
            probability: r.probability,
            standard_error: r.standard_error,
            probability_conservative: r.probability_conservative,
            probability_optimistic: r.probability_optimistic,
            mass_beyond: r.mass_beyond,
            samples: r.samples,
            replicates: r.replicates,
            estimator: r.estimator,
            generation: r.header.generation,
        })
    }
}

/// A probability request for a Gaussian error density (mean, full covariance K x K row-major,
/// physical units) under the recorded success criterion, by quasi-Monte Carlo.
pub fn gaussian(
    mean: &[f64],
    covariance: &[f64],
    samples: u64,
) -> Result<wire::ProbabilityRequest, ClientError> {
    let k = mean.len();
    if k > wire::MAX_DIMS || covariance.len() != k * k {
        return Err(ClientError::BadInput(format!(
            "a {k}-dimensional mean needs a {k}x{k} covariance (got {} values)",
            covariance.len()
        )));
    }
    let mut request = wire::ProbabilityRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: k as u32,
        density: wire::density::GAUSSIAN,
        estimator: wire::estimator::QUASI_MONTE_CARLO,
        verdict: wire::verdict::BOUNDARY,
        seed: 0,
        samples,
        mean: [0.0; wire::MAX_DIMS],
        covariance: [0.0; wire::MAX_DIMS * wire::MAX_DIMS],
        lower: [0.0; wire::MAX_DIMS],
        upper: [0.0; wire::MAX_DIMS],
        criterion: wire::Criterion::RECORDED,
    };
    request.mean[..k].copy_from_slice(mean);
    request.covariance[..k * k].copy_from_slice(covariance);
    Ok(request)
}
