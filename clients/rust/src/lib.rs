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
//!
//! Connecting opens only the `info` service: it is the admission ticket (a daemon full at its
//! client limit refuses it at once, [`ClientError::Full`]), and every other service is opened
//! the first time it is used. A request that goes unanswered for a while by a daemon that is no
//! longer running (killed and restarted) is sent once more on a fresh connection, so a
//! long-running client rides through a daemon restart; one unanswered by a daemon that still
//! runs (an overloaded host) is waited for on the same connection, so the client keeps its
//! place.

#![warn(missing_docs)]

use std::cell::{Cell, OnceCell, RefCell};
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::port::client::Client as IpcClient;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponseService;
use latticedb_ipc_types as wire;

pub use wire::Status;

/// The iceoryx2 errors a client can meet, kept as iceoryx2 reports them.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// Creating a node.
    #[error(transparent)]
    Node(#[from] iceoryx2::node::NodeCreationFailure),
    /// Opening a request-response service.
    #[error(transparent)]
    Open(#[from] RequestResponseOpenError),
    /// Opening an event service.
    #[error(transparent)]
    OpenEvent(#[from] iceoryx2::service::builder::event::EventOpenError),
    /// Creating a client port.
    #[error(transparent)]
    Client(#[from] ClientCreateError),
    /// Creating a notifier port.
    #[error(transparent)]
    Notifier(#[from] iceoryx2::port::notifier::NotifierCreateError),
    /// Loaning request memory.
    #[error(transparent)]
    Loan(#[from] iceoryx2::port::LoanError),
    /// Sending a request.
    #[error(transparent)]
    Send(#[from] iceoryx2::port::client::RequestSendError),
    /// Receiving a response.
    #[error(transparent)]
    Receive(#[from] iceoryx2::port::ReceiveError),
    /// Ringing a doorbell.
    #[error(transparent)]
    Notify(#[from] iceoryx2::port::notifier::NotifierNotifyError),
}

/// A name as messages show it: the first 64 characters, then an ellipsis (a name of any length
/// can be asked for; an error message stays readable).
pub fn shown(name: &str) -> String {
    const SHOWN: usize = 64;
    match name.char_indices().nth(SHOWN) {
        None => format!("{name:?}"),
        Some((end, _)) => format!(
            "{:?}... ({} characters)",
            &name[..end],
            name.chars().count()
        ),
    }
}

/// Why a call failed.
#[derive(Debug, thiserror::Error)]
pub enum ClientError {
    /// No daemon serves this database (within the connect timeout).
    #[error(
        "no latticedb daemon serves {} (waited {waited:?}; {why}); start one with `latticedb serve`", shown(name)
    )]
    NotServed {
        /// Database name.
        name: String,
        /// How long we waited.
        waited: Duration,
        /// What the last attempt found.
        why: String,
    },
    /// The daemon serves the database but has no room for another client.
    #[error(
        "the latticedb daemon serving {} is full at {limit} clients; try again later",
        shown(name)
    )]
    Full {
        /// Database name.
        name: String,
        /// The daemon's client limit.
        limit: usize,
    },
    /// The daemon serves the database without a service this client needs (another version
    /// of latticedb, or another program on the name).
    #[error(
        "the daemon serving {} has no usable {service} service ({why})",
        shown(name)
    )]
    MissingService {
        /// Database name.
        name: String,
        /// The service (`predict`, `batch`, ...).
        service: &'static str,
        /// What iceoryx2 said.
        why: String,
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
    #[error("iceoryx2: {context}: {source}")]
    Ipc {
        /// What the client was doing.
        context: &'static str,
        /// iceoryx2's error.
        source: IpcError,
    },
}

/// How long a waiting call busy-polls before it starts yielding its core.
pub const SPIN_FOR: Duration = Duration::from_micros(10);

/// How long a waiting call yields its core before it starts sleeping.
pub const YIELD_FOR: Duration = Duration::from_millis(2);

/// Batch requests one [`Client::predict_batch`] keeps in flight at once (the daemon admits
/// `max_active_requests_per_client`, 4 by default, per service).
pub const BATCHES_IN_FLIGHT: usize = 2;

/// The pause between two polls of a waiting call once it sleeps.
const POLL_PAUSE: Duration = Duration::from_micros(20);

/// The longest pause between two polls: a call that has waited `w` pauses `w / 16` (so it
/// notices its answer within about 6 % of the time it took), between [`POLL_PAUSE`] and this.
const MAX_POLL_PAUSE: Duration = Duration::from_millis(1);

/// The shortest first sleep worth taking while a batch is computed: a sleep overruns by the
/// kernel's timer slack (50 us by default), so a shorter one would not keep to its time.
const MIN_BATCH_SLEEP: Duration = Duration::from_micros(50);

/// The longest first sleep while a batch is computed. A request holds at most 512 errors
/// ([`wire::BATCH_CAPACITY`]), 0.15-0.25 ms of the daemon's compute in 6D on a 2-core VM
/// (bench/README.md); one answer that came late (a daemon busy with other clients, or stalled)
/// would otherwise make the next request sleep half of that however fast the daemon is again,
/// and the pace only halves per answer from there.
const MAX_BATCH_SLEEP: Duration = Duration::from_millis(1);

/// The fewest errors in a batch request that [`BatchPace`] learns from and sleeps for. Below
/// it the daemon's fixed cost per request (its wake-up, tens of microseconds) outweighs the
/// cost per error, so a pace learned there would overstate the time of a larger batch: one
/// learned from 16 errors made a client sleep twice as long as a batch of 64 took.
const PACED_BATCH: usize = 256;

/// How long a cheap request (info, predict, batch) may go unanswered before the client asks
/// whether its daemon still runs: if it does (an overloaded host), the client keeps its place
/// and waits on; if not, it tries a fresh connection and sends the request again (once). Far
/// beyond any answer of a live daemon (tens of microseconds to milliseconds), short enough to
/// ride through a restart.
pub const RESEND_AFTER: Duration = Duration::from_millis(1500);

/// Longest pause between two connection attempts.
const MAX_BACKOFF: Duration = Duration::from_millis(200);

fn ipc<E: Into<IpcError>>(context: &'static str) -> impl FnOnce(E) -> ClientError {
    move |e| ClientError::Ipc {
        context,
        source: e.into(),
    }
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

impl Info {
    fn from_wire(r: &wire::InfoResponse) -> Result<Info, ClientError> {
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
            output_dims: (r.output_dims as usize).min(wire::MAX_OUTPUTS),
            generation: r.header.generation,
        })
    }

    /// The output error.
    pub fn e_y(&self) -> &[f64] {
        &self.e_y[..self.output_dims]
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

impl Probability {
    fn from_wire(r: &wire::ProbabilityResponse) -> Result<Probability, ClientError> {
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

type Port<Req, Resp> = IpcClient<ipc::Service, Req, (), Resp, ()>;
type InfoService =
    RequestResponseService<ipc::Service, wire::InfoRequest, (), wire::InfoResponse, ()>;

/// The ports of one connection to the daemon: `info` and its doorbell from the start, the
/// others when first used.
struct Connection {
    info: Port<wire::InfoRequest, wire::InfoResponse>,
    /// The info service itself: its servers say which daemon this connection talks to.
    info_service: InfoService,
    /// The nodes of the info service's servers when the connection's first probe was answered
    /// (or went unanswered): the daemon its requests go to.
    daemon_nodes: Vec<iceoryx2::identifiers::UniqueNodeId>,
    doorbell: Notifier<ipc::Service>,
    predict: OnceCell<Port<wire::PredictRequest, wire::PredictResponse>>,
    batch: OnceCell<Port<wire::BatchRequest, [wire::PredictResponse]>>,
    probability: OnceCell<Port<wire::ProbabilityRequest, wire::ProbabilityResponse>>,
    empirical: OnceCell<Port<wire::EmpiricalRequest, wire::ProbabilityResponse>>,
    doorbell_probability: OnceCell<Notifier<ipc::Service>>,
    name: String,
    // Keep the node last: ports must drop before it.
    node: Node<ipc::Service>,
}

/// What a connection attempt found.
enum Attempt {
    /// Nothing final: no daemon (yet), stale services of a killed one, one still starting.
    Retry(String),
    /// Final: full, wrong types, bad name.
    Fail(ClientError),
}

/// A method returning the request-response port of a service, opened on first use.
macro_rules! lazy_port {
    ($method:ident, $field:ident, $kind:literal, $req:ty, $resp:ty) => {
        fn $method(&self) -> Result<&Port<$req, $resp>, ClientError> {
            if let Some(port) = self.$field.get() {
                return Ok(port);
            }
            let missing = |why: String| ClientError::MissingService {
                name: self.name.clone(),
                service: $kind,
                why,
            };
            let service = self
                .node
                .service_builder(&Connection::service_name(&self.name, $kind)?)
                .request_response::<$req, $resp>()
                .open()
                .map_err(|e| match e {
                    RequestResponseOpenError::ExceedsMaxNumberOfNodes => ClientError::Full {
                        name: self.name.clone(),
                        limit: 0,
                    },
                    e => missing(format!("{e:?}")),
                })?;
            let limit = service.static_config().max_clients();
            let port = service.client_builder().create().map_err(|e| match e {
                ClientCreateError::ExceedsMaxSupportedClients => ClientError::Full {
                    name: self.name.clone(),
                    limit,
                },
                e => missing(format!("{e:?}")),
            })?;
            Ok(self.$field.get_or_init(|| port))
        }
    };
}

impl Connection {
    fn service_name(name: &str, kind: &str) -> Result<ServiceName, ClientError> {
        wire::service_name(name, kind)
            .as_str()
            .try_into()
            .map_err(|e| ClientError::BadInput(format!("database name {}: {e:?}", shown(name))))
    }

    /// Opens a connection and probes it with `info` (answered only by a live daemon). A probe
    /// that goes unanswered while the daemon's process is alive (an overloaded host) is sent
    /// again on the same connection until `deadline`, so an admitted client keeps its place;
    /// one unanswered by a dead daemon's stale services is a retry.
    fn open(
        name: &str,
        mut probe: Duration,
        deadline: Instant,
    ) -> Result<(Connection, Info), Attempt> {
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| Attempt::Fail(ipc("creating a node")(e)))?;
        let service = node
            .service_builder(&Connection::service_name(name, "info").map_err(Attempt::Fail)?)
            .request_response::<wire::InfoRequest, wire::InfoResponse>()
            .open();
        let service = match service {
            Ok(s) => s,
            Err(RequestResponseOpenError::ExceedsMaxNumberOfNodes) => {
                return Err(Attempt::Fail(ClientError::Full {
                    name: name.into(),
                    limit: 0,
                }))
            }
            Err(
                e @ (RequestResponseOpenError::IncompatibleRequestOrResponseType
                | RequestResponseOpenError::IncompatibleMessagingPattern),
            ) => {
                return Err(Attempt::Fail(ClientError::MissingService {
                    name: name.into(),
                    service: "info",
                    why: format!(
                        "{e:?}; another wire layout than this client's (version {})",
                        wire::LAYOUT_VERSION
                    ),
                }))
            }
            Err(e) => return Err(Attempt::Retry(format!("{e:?}"))),
        };
        let limit = service.static_config().max_clients();
        let info = match service.client_builder().create() {
            Ok(c) => c,
            Err(ClientCreateError::ExceedsMaxSupportedClients) => {
                return Err(Attempt::Fail(ClientError::Full {
                    name: name.into(),
                    limit,
                }))
            }
            Err(e) => return Err(Attempt::Retry(format!("{e:?}"))),
        };
        let doorbell = node
            .service_builder(&Connection::service_name(name, "doorbell").map_err(Attempt::Fail)?)
            .event()
            .open()
            .map_err(|e| Attempt::Retry(format!("doorbell: {e:?}")))?
            .notifier_builder()
            .create()
            .map_err(|e| Attempt::Retry(format!("doorbell: {e:?}")))?;
        let mut connection = Connection {
            info,
            info_service: service,
            daemon_nodes: Vec::new(),
            doorbell,
            predict: OnceCell::new(),
            batch: OnceCell::new(),
            probability: OnceCell::new(),
            empirical: OnceCell::new(),
            doorbell_probability: OnceCell::new(),
            name: name.to_string(),
            node,
        };
        loop {
            match connection.info_within(probe) {
                Ok(info) => {
                    // The daemon that answered is among the servers there now.
                    connection.daemon_nodes = server_nodes(&connection.info_service);
                    return Ok((connection, info));
                }
                Err(ClientError::Timeout(_)) => {
                    connection.daemon_nodes = server_nodes(&connection.info_service);
                    if !connection.daemon_alive() {
                        return Err(Attempt::Retry(
                            "services found, but no daemon answered (stale ones of a killed daemon, or one still starting)".into(),
                        ));
                    }
                    let left = deadline.saturating_duration_since(Instant::now());
                    if left.is_zero() {
                        return Err(Attempt::Retry(
                            "its daemon is running but answered nothing (an overloaded host?)"
                                .into(),
                        ));
                    }
                    probe = (probe * 2).min(Duration::from_secs(1)).min(left);
                }
                Err(e @ ClientError::Refused(_)) => return Err(Attempt::Fail(e)),
                Err(e) => return Err(Attempt::Retry(e.to_string())),
            }
        }
    }

    /// Whether the daemon this connection talks to still runs: one of the servers recorded when
    /// it was opened belongs to a node whose process is alive. A daemon killed and restarted
    /// is another node, so a request sent to the old one is known lost.
    fn daemon_alive(&self) -> bool {
        if self.daemon_nodes.is_empty() {
            return false;
        }
        let mut alive = false;
        let _ = Node::<ipc::Service>::list(self.node.config(), |state| {
            if let NodeState::Alive(view) = &state {
                if self.daemon_nodes.contains(view.id()) {
                    alive = true;
                    return CallbackProgression::Stop;
                }
            }
            CallbackProgression::Continue
        });
        alive
    }

    fn info_within(&self, timeout: Duration) -> Result<Info, ClientError> {
        let pending = self
            .info
            .send_copy(wire::InfoRequest {
                layout_version: wire::LAYOUT_VERSION,
                reserved: 0,
            })
            .map_err(ipc("sending info"))?;
        self.doorbell
            .notify()
            .map_err(ipc("ringing the doorbell"))?;
        let r = wait(timeout, YIELD_FOR, || {
            Ok(pending
                .receive()
                .map_err(ipc("receiving info"))?
                .map(|r| *r.payload()))
        })?;
        Info::from_wire(&r)
    }

    lazy_port!(
        predict_port,
        predict,
        "predict",
        wire::PredictRequest,
        wire::PredictResponse
    );
    lazy_port!(
        batch_port,
        batch,
        "batch",
        wire::BatchRequest,
        [wire::PredictResponse]
    );
    lazy_port!(
        probability_port,
        probability,
        "probability",
        wire::ProbabilityRequest,
        wire::ProbabilityResponse
    );
    lazy_port!(
        empirical_port,
        empirical,
        "probability-empirical",
        wire::EmpiricalRequest,
        wire::ProbabilityResponse
    );

    fn doorbell_probability(&self) -> Result<&Notifier<ipc::Service>, ClientError> {
        if let Some(n) = self.doorbell_probability.get() {
            return Ok(n);
        }
        let missing = |why: String| ClientError::MissingService {
            name: self.name.clone(),
            service: "doorbell-probability",
            why,
        };
        let notifier = self
            .node
            .service_builder(&Connection::service_name(
                &self.name,
                "doorbell-probability",
            )?)
            .event()
            .open()
            .map_err(|e| missing(format!("{e:?}")))?
            .notifier_builder()
            .create()
            .map_err(|e| missing(format!("{e:?}")))?;
        Ok(self.doorbell_probability.get_or_init(|| notifier))
    }
}

/// The nodes of the info service's servers.
fn server_nodes(service: &InfoService) -> Vec<iceoryx2::identifiers::UniqueNodeId> {
    let mut nodes = Vec::new();
    service.dynamic_config().list_servers(|server| {
        nodes.push(server.node_id);
        CallbackProgression::Continue
    });
    nodes
}

/// Waits for `poll` to yield: spins for up to [`SPIN_FOR`] (a predict is answered within that
/// on an idle machine), then yields the core to other threads (the daemon itself may be waiting
/// for it when many clients share few cores) up to `yield_for`, then sleeps in steps that grow
/// with the wait ([`poll_pause`]). `Timeout` after `timeout`.
fn wait<T, F>(timeout: Duration, yield_for: Duration, mut poll: F) -> Result<T, ClientError>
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
            std::thread::sleep(poll_pause(waited));
        }
    }
}

/// The pause after a poll of a call that has waited `waited` and sleeps: a sixteenth of that,
/// between [`POLL_PAUSE`] and [`MAX_POLL_PAUSE`].
///
/// Why it grows: every wake-up of a waiting client preempts one of the daemon's workers on a
/// host with as many cores as its pool, and a probability request computes for tens to
/// hundreds of milliseconds. Measured on 2 cores (2026-12-18, 6D/1004, 10^6 QMC points of a
/// Gaussian through the daemon, medians of 5 calls, alternated): 354-520 ms with a pause of
/// 20 us throughout, 301-456 ms with this one (faster in six of seven pairs); 8 192
/// directions: 101-120 against 89-99 ms (bench/README.md).
fn poll_pause(waited: Duration) -> Duration {
    (waited / 16).clamp(POLL_PAUSE, MAX_POLL_PAUSE)
}

/// A batch request in flight.
type PendingBatch = iceoryx2::pending_response::PendingResponse<
    ipc::Service,
    wire::BatchRequest,
    (),
    [wire::PredictResponse],
    (),
>;

/// The answers to a batch request of `n` errors, if they have come.
fn receive_batch(p: &PendingBatch, n: usize) -> Result<Option<Vec<Prediction>>, ClientError> {
    let Some(response) = p.receive().map_err(ipc("receiving a batch"))? else {
        return Ok(None);
    };
    let items = response.payload();
    if items.len() != n {
        let status = items.first().map_or(8, |r| r.header.status);
        return Err(ClientError::Refused(Status::from_code(status)));
    }
    items
        .iter()
        .map(Prediction::from_wire)
        .collect::<Result<Vec<_>, _>>()
        .map(Some)
}

/// How a client waits for the answer to a batch request of more than 64 errors (smaller ones
/// are waited for as a single predict is: [`BatchWait::Yield`]).
///
/// Neither way is the faster on every host, so a client measures both ([`WaitChoice`]). On a
/// 2-core AMD EPYC VM (2026-12-17/18, bench/README.md) a client yielding its core made the
/// daemon's own compute of 512 6D errors 237-282 us against 158-178 us for one that slept,
/// because each return to the client preempted one of the daemon's two workers. On a 2-core
/// Intel Xeon VM (2026-12-18) sleeping was the slow way: a sleep of 20 us lasted 55-200 us
/// there, and a loop of batches of 256 through the daemon made 0.50-0.58 M predictions/s
/// sleeping against 1.24-1.44 M/s yielding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum BatchWait {
    /// First sleep for half the time the daemon's recent answers suggest ([`BatchPace`],
    /// requests of at least [`PACED_BATCH`] errors), then poll, sleeping between polls.
    Sleep,
    /// Poll, yielding the core between polls for up to [`YIELD_FOR`], as a predict does.
    Yield,
}

impl BatchWait {
    /// How long a wait of this kind busy-polls and yields before it sleeps between polls.
    fn yield_for(self) -> Duration {
        match self {
            BatchWait::Sleep => SPIN_FOR,
            BatchWait::Yield => YIELD_FOR,
        }
    }
}

/// The fewest errors in a batch request whose wait [`WaitChoice`] chooses; smaller ones are
/// waited for as a predict is ([`BatchWait::Yield`]).
const CHOSEN_WAIT_BATCH: usize = 65;

/// Every this many requests of at least [`CHOSEN_WAIT_BATCH`] errors, a client waits the way it
/// currently finds slower ([`WaitChoice`]), so that it notices when that one becomes faster (a
/// host that got busier or quieter, another database). At most one request in this many waits
/// the slow way. Measured on the Intel VM (2026-12-18, loops of batches of 1024): trying it
/// every 64 requests cost a fifth of the speed of always yielding (a sleep there slowed the
/// requests after it too); every 256, the difference was within the noise.
const TRY_OTHER_WAIT_EVERY: u32 = 256;

/// A client's first requests of at least [`CHOSEN_WAIT_BATCH`] errors wait one way and the
/// other in turn, so that neither way is judged by one request (a connection's first is slow).
const TRY_BOTH_WAITS_FIRST: u32 = 8;

/// Which [`BatchWait`] answers this client's batch requests sooner, as it has measured: the
/// time per error from the moment a request could start (it was sent, and the one before it
/// was answered) to its answer, averaged over recent requests of at least
/// [`CHOSEN_WAIT_BATCH`] errors for each way. Both ways are tried in turn first
/// ([`TRY_BOTH_WAITS_FIRST`]), then the faster one is used, and the other every
/// [`TRY_OTHER_WAIT_EVERY`] requests. Per error, so that requests of different sizes count
/// alike; a client mixing sizes compares ways on a mix, which is what it sends.
#[derive(Debug, Default)]
struct WaitChoice {
    /// Nanoseconds per error when sleeping and when yielding; 0 until that way was tried. Each
    /// answer moves it half the way down to a faster time, or an eighth of the way up to a
    /// slower one counted at most double, so it follows the way's faster answers: one slow
    /// request (the host busy for a moment) must not flip the choice for the
    /// [`TRY_OTHER_WAIT_EVERY`] requests until the other way is tried again.
    ns_per_error: [Cell<f64>; 2],
    /// Requests of at least [`CHOSEN_WAIT_BATCH`] errors answered.
    requests: Cell<u32>,
}

impl WaitChoice {
    fn index(wait: BatchWait) -> usize {
        match wait {
            BatchWait::Sleep => 0,
            BatchWait::Yield => 1,
        }
    }

    fn seen(&self, wait: BatchWait) -> f64 {
        self.ns_per_error[Self::index(wait)].get()
    }

    /// The faster way as measured so far: sleeping until both were tried.
    fn faster(&self) -> BatchWait {
        let (sleep, yielding) = (self.seen(BatchWait::Sleep), self.seen(BatchWait::Yield));
        if sleep > 0.0 && yielding > 0.0 && yielding < sleep {
            BatchWait::Yield
        } else {
            BatchWait::Sleep
        }
    }

    /// How to wait for a request of `n` errors without trying the slower way (a request sent
    /// again after a reconnect, which would teach nothing).
    fn faster_for(&self, n: usize) -> BatchWait {
        if n < CHOSEN_WAIT_BATCH {
            BatchWait::Yield
        } else {
            self.faster()
        }
    }

    /// How to wait for a request of `n` errors.
    fn choose(&self, n: usize) -> BatchWait {
        if n < CHOSEN_WAIT_BATCH {
            return BatchWait::Yield;
        }
        let requests = self.requests.get();
        if requests < TRY_BOTH_WAITS_FIRST {
            return if requests % 2 == 0 {
                BatchWait::Sleep
            } else {
                BatchWait::Yield
            };
        }
        let faster = self.faster();
        if requests % TRY_OTHER_WAIT_EVERY == TRY_OTHER_WAIT_EVERY - 1 {
            match faster {
                BatchWait::Sleep => BatchWait::Yield,
                BatchWait::Yield => BatchWait::Sleep,
            }
        } else {
            faster
        }
    }

    /// A request of `n` errors waited for `wait`'s way was answered `took` after it could
    /// start (requests of at least [`CHOSEN_WAIT_BATCH`] errors only).
    fn answered(&self, wait: BatchWait, n: usize, took: Duration) {
        if n < CHOSEN_WAIT_BATCH {
            return;
        }
        let seen = took.as_nanos() as f64 / n as f64;
        let average = &self.ns_per_error[Self::index(wait)];
        let before = average.get();
        // A request that took no time at all (a coarse clock) still marks the way as tried.
        let seen = seen.max(f64::MIN_POSITIVE);
        average.set(if before == 0.0 {
            seen
        } else if seen < before {
            before - (before - seen) / 2.0
        } else {
            before + (seen.min(2.0 * before) - before) / 8.0
        });
        self.requests.set(self.requests.get().wrapping_add(1));
    }
}

/// A connection to one served database.
pub struct Client {
    name: String,
    timeout: Duration,
    connection: RefCell<Connection>,
    info: Info,
    /// The batch request being written (74 KB: kept, not rebuilt on the stack per call).
    batch_buffer: RefCell<Box<wire::BatchRequest>>,
    /// The daemon's pace on batches as this client has seen it.
    pace: BatchPace,
    /// Whether this client's batches are answered sooner when it sleeps or when it yields.
    waits: WaitChoice,
}

/// How fast the daemon answers batches, as one client sees it: the shortest recent time per
/// error from the moment a batch could start (it was sent, and the one before it was
/// answered) to its answer.
///
/// Why: a client that waits for a batch of hundreds of errors by polling wakes every few tens
/// of microseconds, and on a host with as many cores as the daemon's pool each wake-up
/// preempts one of the daemon's workers. Measured on 2 cores (2026-12-18, 6D/1004, the
/// daemon timing its own compute of each request of 512 errors): 206-235 us with a client
/// polling every 20 us, 145-149 us with one that first slept a fixed 150 us, 129-171 us in
/// six of seven runs with this pace (bench/README.md). So `predict_batch` first sleeps half
/// the time it expects, then polls (requests of at least [`PACED_BATCH`] errors). Half, and
/// the shortest recent time: a client that overslept sees a slower daemon than there is, and
/// a pace that followed it would make it oversleep more.
#[derive(Debug, Default)]
struct BatchPace {
    /// Nanoseconds per error; 0 until a batch was answered.
    ns_per_error: Cell<f64>,
}

impl BatchPace {
    /// How long to sleep before polling for the answer to a batch of `n` errors that could
    /// start `waited` ago: half the expected time less `waited`, at most [`MAX_BATCH_SLEEP`],
    /// if that is worth a sleep and the batch has at least [`PACED_BATCH`] errors.
    fn first_sleep(&self, n: usize, waited: Duration) -> Option<Duration> {
        if n < PACED_BATCH {
            return None;
        }
        let expected = Duration::from_nanos((self.ns_per_error.get() * n as f64) as u64);
        let sleep = (expected / 2).checked_sub(waited)?.min(MAX_BATCH_SLEEP);
        (sleep >= MIN_BATCH_SLEEP).then_some(sleep)
    }

    /// A batch of `n` errors was answered `took` after it could start: the pace follows a
    /// faster answer at once and a slower one an eighth of the way (batches of at least
    /// [`PACED_BATCH`] only).
    fn answered(&self, n: usize, took: Duration) {
        if n < PACED_BATCH {
            return;
        }
        let seen = took.as_nanos() as f64 / n as f64;
        let pace = self.ns_per_error.get();
        self.ns_per_error.set(if pace == 0.0 || seen < pace {
            seen
        } else {
            pace + (seen - pace) / 8.0
        });
    }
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

    /// Connection attempts until one succeeds, one fails for good, or `timeout` passes; the
    /// pause between attempts doubles up to [`MAX_BACKOFF`], the info probe of each (which
    /// only a live daemon answers) up to a second.
    fn open_within(name: &str, timeout: Duration) -> Result<(Connection, Info), ClientError> {
        let started = Instant::now();
        let mut pause = Duration::from_millis(5);
        let mut probe = Duration::from_millis(250);
        loop {
            let left = timeout.saturating_sub(started.elapsed());
            match Connection::open(
                name,
                probe.min(left).max(Duration::from_millis(1)),
                started + timeout,
            ) {
                Ok(done) => return Ok(done),
                Err(Attempt::Fail(e)) => return Err(e),
                Err(Attempt::Retry(why)) => {
                    if started.elapsed() >= timeout {
                        return Err(ClientError::NotServed {
                            name: name.to_string(),
                            waited: started.elapsed(),
                            why,
                        });
                    }
                    std::thread::sleep(pause.min(timeout.saturating_sub(started.elapsed())));
                    pause = (pause * 2).min(MAX_BACKOFF);
                    probe = (probe * 2).min(Duration::from_secs(1));
                }
            }
        }
    }

    /// The database's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// The description the daemon gave when connecting (`info()` asks again).
    pub fn described(&self) -> &Info {
        &self.info
    }

    /// Sends a request with `send`, waits for its answer with `poll`; when none comes within
    /// `resend_after`, opens a fresh connection (a restarted daemon) and sends it once more
    /// there.
    fn call<P, T>(
        &self,
        resend_after: Duration,
        timeout: Duration,
        yield_for: Duration,
        send: impl Fn(&Connection) -> Result<P, ClientError>,
        poll: impl Fn(&P) -> Result<Option<T>, ClientError>,
    ) -> Result<T, ClientError> {
        {
            let connection = self.connection.borrow();
            let pending = send(&connection)?;
            let answer = self.answer(&connection, resend_after, timeout, yield_for, || {
                poll(&pending)
            })?;
            if let Some(answer) = answer {
                return Ok(answer);
            }
        }
        let left = timeout.saturating_sub(resend_after);
        self.reconnect(left)?;
        let connection = self.connection.borrow();
        let pending = send(&connection)?;
        wait(left, yield_for, || poll(&pending))
    }

    /// Waits for the answer `poll` looks for, of a request sent over `connection`. Unanswered
    /// within `resend_after`, but the daemon it went to still runs (an overloaded host): keeps
    /// this connection, its place and its request, and waits on until `timeout`. `None` if
    /// that daemon is gone (a restart is the likely cause: the caller reconnects).
    fn answer<T>(
        &self,
        connection: &Connection,
        resend_after: Duration,
        timeout: Duration,
        yield_for: Duration,
        mut poll: impl FnMut() -> Result<Option<T>, ClientError>,
    ) -> Result<Option<T>, ClientError> {
        match wait(resend_after.min(timeout), yield_for, &mut poll) {
            Err(ClientError::Timeout(_)) if resend_after < timeout => {
                if !connection.daemon_alive() {
                    return Ok(None);
                }
                match wait(timeout.saturating_sub(resend_after), yield_for, poll) {
                    Err(ClientError::Timeout(_)) => Err(ClientError::Timeout(timeout)),
                    done => done.map(Some),
                }
            }
            done => done.map(Some),
        }
    }

    /// Replaces the connection by a fresh one, waiting up to `within` for a daemon that
    /// answers `info` (a live one).
    fn reconnect(&self, within: Duration) -> Result<(), ClientError> {
        let (connection, _) = Client::open_within(&self.name, within)?;
        *self.connection.borrow_mut() = connection;
        Ok(())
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

    fn request(error: &[f64]) -> Result<wire::PredictRequest, ClientError> {
        if error.len() > wire::MAX_DIMS {
            return Err(ClientError::BadInput(format!(
                "{} error coordinates; at most {} fit a request",
                error.len(),
                wire::MAX_DIMS
            )));
        }
        let mut request = empty_request();
        request.dims = error.len() as u32;
        request.error[..error.len()].copy_from_slice(error);
        Ok(request)
    }

    /// Predicts the outcome of one input error (physical units). No allocation.
    pub fn predict(&self, error: &[f64]) -> Result<Prediction, ClientError> {
        let request = Client::request(error)?;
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

    /// Predicts many input errors; `errors` holds K values per error. Sent as requests of up to
    /// [`wire::BATCH_CAPACITY`] errors, answered in order. Up to [`BATCHES_IN_FLIGHT`] requests
    /// are in flight at once, so that the daemon computes the next while this client reads an
    /// answer and writes the request after. A request unanswered for [`RESEND_AFTER`] is
    /// waited for as a single one is: on, while the daemon runs; if it does not, the rest of
    /// the batch goes to a fresh connection (a restarted daemon), one request at a time.
    /// A request of more than 64 errors is waited for the way this client has measured to be
    /// answered sooner on its host (`WaitChoice`): sleeping first for half the time the
    /// daemon's recent answers suggest (`BatchPace`), so that its polling does not take a core
    /// from the daemon's workers, or polling and yielding the core where sleeps are slow.
    pub fn predict_batch(&self, errors: &[f64]) -> Result<Vec<Prediction>, ClientError> {
        let k = self.info.dims.max(1);
        if errors.is_empty() || errors.len() % k != 0 {
            return Err(ClientError::BadInput(format!(
                "{} values are not a whole number of {k}-coordinate errors",
                errors.len()
            )));
        }
        let chunks: Vec<&[f64]> = errors.chunks(k * wire::BATCH_CAPACITY).collect();
        let mut out = Vec::with_capacity(errors.len() / k);
        let mut answered = 0;
        let mut reconnect = false;
        {
            let connection = self.connection.borrow();
            let mut pending = std::collections::VecDeque::with_capacity(BATCHES_IN_FLIGHT);
            let (mut sent, mut in_flight) = (0, BATCHES_IN_FLIGHT);
            let mut previous_answer: Option<Instant> = None;
            while answered < chunks.len() {
                while sent < chunks.len() && pending.len() < in_flight {
                    match self.send_batch(&connection, chunks[sent]) {
                        Ok(p) => {
                            pending.push_back((p, Instant::now()));
                            sent += 1;
                        }
                        // A daemon that admits fewer requests in flight
                        // (`--max-active-requests`): fewer. Any other cause fails again
                        // once nothing is in flight, and is returned then.
                        Err(_) if !pending.is_empty() => in_flight = pending.len(),
                        Err(e) => return Err(e),
                    }
                }
                let Some((front, sent_at)) = pending.front() else {
                    break;
                };
                let n = chunks[answered].len() / k;
                // The daemon answers one connection's batches in order, so this one could
                // start when it was sent and the one before it had been answered.
                let start = previous_answer.map_or(*sent_at, |t| t.max(*sent_at));
                let wait = self.waits.choose(n);
                if wait == BatchWait::Sleep {
                    if let Some(sleep) = self.pace.first_sleep(n, start.elapsed()) {
                        std::thread::sleep(sleep);
                    }
                }
                let answer = self.answer(
                    &connection,
                    RESEND_AFTER,
                    self.timeout,
                    wait.yield_for(),
                    || receive_batch(front, n),
                )?;
                // Unanswered by a daemon that is gone: the rest goes to a fresh connection.
                let Some(answers) = answer else {
                    reconnect = true;
                    break;
                };
                let now = Instant::now();
                self.pace.answered(n, now - start);
                self.waits.answered(wait, n, now - start);
                previous_answer = Some(now);
                out.extend(answers);
                pending.pop_front();
                answered += 1;
            }
        }
        if reconnect {
            self.reconnect(self.timeout.saturating_sub(RESEND_AFTER))?;
        }
        for chunk in &chunks[answered..] {
            let n = chunk.len() / k;
            out.extend(self.call(
                RESEND_AFTER,
                self.timeout,
                self.waits.faster_for(n).yield_for(),
                |c| self.send_batch(c, chunk),
                |p| receive_batch(p, n),
            )?);
        }
        Ok(out)
    }

    /// Sends the errors of `chunk` (at most [`wire::BATCH_CAPACITY`]) as one batch request.
    fn send_batch(&self, c: &Connection, chunk: &[f64]) -> Result<PendingBatch, ClientError> {
        let k = self.info.dims.max(1);
        {
            let mut buffer = self.batch_buffer.borrow_mut();
            buffer.count = (chunk.len() / k) as u32;
            for (slot, e) in buffer.requests.iter_mut().zip(chunk.chunks_exact(k)) {
                *slot = Client::request(e)?;
            }
        }
        let port = c.batch_port()?;
        let loan = port.loan_uninit().map_err(ipc("loaning a batch"))?;
        let pending = loan
            .write_payload(**self.batch_buffer.borrow())
            .send()
            .map_err(ipc("sending a batch"))?;
        c.doorbell.notify().map_err(ipc("ringing the doorbell"))?;
        Ok(pending)
    }

    /// Success probability for a raw wire request (see [`gaussian`] for the common case).
    pub fn success_probability(
        &self,
        request: &wire::ProbabilityRequest,
    ) -> Result<Probability, ClientError> {
        let request = *request;
        let timeout = self.timeout.max(Duration::from_secs(10));
        let r = self.call(
            timeout,
            timeout,
            YIELD_FOR,
            |c| {
                let port = c.probability_port()?;
                let pending = port
                    .send_copy(request)
                    .map_err(ipc("sending probability"))?;
                c.doorbell_probability()?
                    .notify()
                    .map_err(ipc("ringing the doorbell"))?;
                Ok(pending)
            },
            |p| {
                Ok(p.receive()
                    .map_err(ipc("receiving probability"))?
                    .map(|r| *r.payload()))
            },
        )?;
        Probability::from_wire(&r)
    }

    /// Success probability of an empirical error set: `samples` holds K values per error
    /// (physical units), e.g. measured pose errors of a real camera. Sent in chunks of
    /// [`wire::EMPIRICAL_CAPACITY`] values; their answers are combined. `verdict` is a
    /// [`wire::verdict`] code.
    pub fn success_probability_empirical(
        &self,
        samples: &[f64],
        verdict: u32,
        criterion: &wire::Criterion,
    ) -> Result<Probability, ClientError> {
        let k = self.info.dims.max(1);
        if samples.is_empty() || samples.len() % k != 0 {
            return Err(ClientError::BadInput(format!(
                "{} values are not a whole number of {k}-coordinate errors",
                samples.len()
            )));
        }
        let timeout = self.timeout.max(Duration::from_secs(10));
        let per_chunk = (wire::EMPIRICAL_CAPACITY / k) * k;
        let mut combined: Option<Probability> = None;
        let mut request = Box::new(wire::EmpiricalRequest {
            layout_version: wire::LAYOUT_VERSION,
            dims: k as u32,
            verdict,
            samples: 0,
            criterion: *criterion,
            values: [0.0; wire::EMPIRICAL_CAPACITY],
        });
        for chunk in samples.chunks(per_chunk) {
            request.samples = (chunk.len() / k) as u32;
            request.values[..chunk.len()].copy_from_slice(chunk);
            let r = self.call(
                timeout,
                timeout,
                YIELD_FOR,
                |c| {
                    let port = c.empirical_port()?;
                    let loan = port.loan_uninit().map_err(ipc("loaning samples"))?;
                    let pending = loan
                        .write_payload(*request)
                        .send()
                        .map_err(ipc("sending samples"))?;
                    c.doorbell_probability()?
                        .notify()
                        .map_err(ipc("ringing the doorbell"))?;
                    Ok(pending)
                },
                |p| {
                    Ok(p.receive()
                        .map_err(ipc("receiving a probability"))?
                        .map(|r| *r.payload()))
                },
            )?;
            let part = Probability::from_wire(&r)?;
            combined = Some(match combined {
                None => part,
                Some(a) => combine(&a, &part),
            });
        }
        let mut p = combined.expect("at least one chunk");
        // The binomial standard error of the whole set as a sample of the true density.
        p.standard_error = (p.probability * (1.0 - p.probability) / p.samples as f64).sqrt();
        Ok(p)
    }
}

/// The answer for two chunks of one empirical set. Each fraction is a count over the chunk's
/// samples: the counts are recovered (rounded, exact for any count below 2^52) and divided
/// once, so the combined answer equals the whole set's, bit for bit.
fn combine(a: &Probability, b: &Probability) -> Probability {
    let (na, nb) = (a.samples as f64, b.samples as f64);
    let mix = |x: f64, y: f64| ((x * na).round() + (y * nb).round()) / (na + nb);
    Probability {
        probability: mix(a.probability, b.probability),
        standard_error: f64::NAN,
        probability_conservative: mix(a.probability_conservative, b.probability_conservative),
        probability_optimistic: mix(a.probability_optimistic, b.probability_optimistic),
        mass_beyond: mix(a.mass_beyond, b.mass_beyond),
        samples: a.samples + b.samples,
        replicates: 1,
        estimator: a.estimator,
        generation: a.generation.max(b.generation),
    }
}

fn empty_request() -> wire::PredictRequest {
    wire::PredictRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: 0,
        error: [0.0; wire::MAX_DIMS],
    }
}

/// A probability request for a Gaussian error density (mean, full covariance K x K row-major,
/// physical units) under the recorded success criterion, by quasi-Monte Carlo, with the
/// smooth boundary verdict (the daemon's default of probabilities).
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
        verdict: wire::verdict::SMOOTH,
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pause_between_polls_grows_with_the_wait_between_its_bounds() {
        let us = Duration::from_micros;
        assert_eq!(poll_pause(Duration::ZERO), POLL_PAUSE);
        assert_eq!(poll_pause(us(200)), POLL_PAUSE);
        assert_eq!(poll_pause(us(3_200)), us(200));
        assert_eq!(poll_pause(Duration::from_millis(16)), MAX_POLL_PAUSE);
        assert_eq!(poll_pause(Duration::from_secs(5)), MAX_POLL_PAUSE);
    }

    #[test]
    fn a_client_waits_for_batches_the_way_it_measured_faster_and_tries_the_other_now_and_then() {
        let choice = WaitChoice::default();
        // Small batches yield, as a predict does; larger ones try sleeping first.
        assert_eq!(choice.choose(64), BatchWait::Yield);
        assert_eq!(choice.faster_for(65), BatchWait::Sleep);
        assert_eq!(choice.choose(65), BatchWait::Sleep);
        // One request of 512 errors with the way `choose` picks, answered in the time per error
        // that way takes (ns); returns the way.
        let request = |sleep_ns: u64, yield_ns: u64| {
            let wait = choice.choose(512);
            let ns = match wait {
                BatchWait::Sleep => sleep_ns,
                BatchWait::Yield => yield_ns,
            };
            choice.answered(wait, 512, Duration::from_nanos(512 * ns));
            wait
        };
        // The first requests alternate, starting with sleeping.
        let first: Vec<BatchWait> = (0..TRY_BOTH_WAITS_FIRST)
            .map(|_| request(1000, 500))
            .collect();
        let turns = [BatchWait::Sleep, BatchWait::Yield];
        assert!(first.iter().zip(turns.iter().cycle()).all(|(a, b)| a == b));
        // Then the faster way, and the other once in TRY_OTHER_WAIT_EVERY requests.
        let rest = TRY_OTHER_WAIT_EVERY - TRY_BOTH_WAITS_FIRST;
        let ways: Vec<BatchWait> = (0..rest).map(|_| request(1000, 500)).collect();
        assert!(ways[..rest as usize - 1]
            .iter()
            .all(|&w| w == BatchWait::Yield));
        assert_eq!(ways.last(), Some(&BatchWait::Sleep));
        assert_eq!(choice.faster_for(100), BatchWait::Yield);
        assert_eq!(choice.faster_for(16), BatchWait::Yield);
        // One slow answer (the host busy for a moment) does not flip the choice.
        assert_eq!(request(1000, 20_000), BatchWait::Yield);
        assert_eq!(request(1000, 500), BatchWait::Yield);
        // Small batches teach nothing, however slow.
        choice.answered(BatchWait::Yield, 64, Duration::from_secs(1));
        assert_eq!(request(1000, 500), BatchWait::Yield);
        // Yielding that stays slow (a host where it steals the daemon's cores) flips it, within
        // a few dozen requests; sleeping is then used, and yielding tried now and then.
        let flipped = (0..64).position(|_| request(1000, 3000) == BatchWait::Sleep);
        assert!(flipped.is_some_and(|i| i > 4), "{flipped:?}");
        let ways: Vec<BatchWait> = (0..TRY_OTHER_WAIT_EVERY)
            .map(|_| request(1000, 3000))
            .collect();
        let yields = ways.iter().filter(|&&w| w == BatchWait::Yield).count();
        assert_eq!(yields, 1);
        assert_eq!(choice.faster_for(100), BatchWait::Sleep);
    }

    #[test]
    fn a_batch_pace_sleeps_half_the_expected_time_and_follows_faster_answers_at_once() {
        let pace = BatchPace::default();
        let ms = Duration::from_millis;
        // Nothing seen yet: no sleep.
        assert_eq!(pace.first_sleep(512, Duration::ZERO), None);
        // 512 errors in 1 ms: a batch of 512 sleeps 0.5 ms less what has passed.
        pace.answered(512, ms(1));
        let sleep = |n, waited| pace.first_sleep(n, waited).map(|d| d.as_micros());
        assert_eq!(sleep(512, Duration::ZERO), Some(500));
        assert_eq!(sleep(512, Duration::from_micros(300)), Some(200));
        assert_eq!(sleep(1024, Duration::ZERO), Some(1000));
        // Not worth a sleep: past half the expected time, or shorter than the timer slack.
        assert_eq!(sleep(512, Duration::from_micros(600)), None);
        assert_eq!(sleep(512, Duration::from_micros(460)), None);
        assert_eq!(sleep(255, Duration::ZERO), None);
        // Small batches neither sleep nor teach the pace (their fixed cost dominates).
        pace.answered(16, ms(10));
        assert_eq!(sleep(512, Duration::ZERO), Some(500));
        // A slower answer (9 ms) moves the pace an eighth of the way: 2 ms per 512.
        pace.answered(512, ms(9));
        assert_eq!(sleep(512, Duration::ZERO), Some(1000));
        // A faster one is taken at once.
        pace.answered(512, Duration::from_micros(200));
        assert_eq!(sleep(512, Duration::ZERO), Some(100));
        // One answer that came late (a stalled daemon) sleeps no longer than the cap.
        let late = BatchPace::default();
        late.answered(512, Duration::from_secs(1));
        assert_eq!(late.first_sleep(512, Duration::ZERO), Some(MAX_BATCH_SLEEP));
    }
}
