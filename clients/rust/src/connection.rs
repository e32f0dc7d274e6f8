//! One connection to the daemon ([`Connection`]: a node and the ports of the services it has
//! used), and how a [`Client`]'s requests ride through a daemon restart: a request unanswered
//! for [`RESEND_AFTER`] is waited for on while the daemon it went to still runs (an overloaded
//! host keeps the client's place), and sent once more on a fresh connection if it does not.

use std::cell::OnceCell;
use std::time::{Duration, Instant};

use iceoryx2::node::NodeView;
use iceoryx2::port::client::Client as IpcClient;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::client::ClientCreateError;
use iceoryx2::service::port_factory::request_response::PortFactory as RequestResponseService;
use latticedb_ipc_types as wire;

use crate::error::ipc;
use crate::wait::wait;
use crate::{shown, Client, ClientError, Info, YIELD_FOR};

/// How long a cheap request (info, predict, batch) may go unanswered before the client asks
/// whether its daemon still runs: if it does (an overloaded host), the client keeps its place
/// and waits on; if not, it tries a fresh connection and sends the request again (once). Far
/// beyond any answer of a live daemon (tens of microseconds to milliseconds), short enough to
/// ride through a restart.
pub const RESEND_AFTER: Duration = Duration::from_millis(1500);

/// Longest pause between two connection attempts.
const MAX_BACKOFF: Duration = Duration::from_millis(200);

/// A client port of a request-response service.
type Port<Req, Resp> = IpcClient<ipc::Service, Req, (), Resp, ()>;
/// The info service: its servers say which daemon a connection talks to.
type InfoService =
    RequestResponseService<ipc::Service, wire::InfoRequest, (), wire::InfoResponse, ()>;

/// The ports of one connection to the daemon: `info` and its doorbell from the start, the
/// others when first used.
pub(crate) struct Connection {
    pub(crate) info: Port<wire::InfoRequest, wire::InfoResponse>,
    /// The info service itself: its servers say which daemon this connection talks to.
    info_service: InfoService,
    /// The nodes of the info service's servers when the connection's first probe was answered
    /// (or went unanswered): the daemon its requests go to.
    daemon_nodes: Vec<iceoryx2::identifiers::UniqueNodeId>,
    pub(crate) doorbell: Notifier<ipc::Service>,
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
pub(crate) enum Attempt {
    /// Nothing final: no daemon (yet), stale services of a killed one, one still starting.
    Retry(String),
    /// Final: full, wrong types, bad name.
    Fail(ClientError),
}

/// A method returning the request-response port of a service, opened on first use.
macro_rules! lazy_port {
    ($method:ident, $field:ident, $kind:literal, $req:ty, $resp:ty) => {
        pub(crate) fn $method(&self) -> Result<&Port<$req, $resp>, ClientError> {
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
    /// The iceoryx2 name of the service `kind` of database `name`; a name iceoryx2 cannot take
    /// is bad input, final at once.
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
    pub(crate) fn open(
        name: &str,
        probe: Duration,
        deadline: Instant,
    ) -> Result<(Connection, Info), Attempt> {
        let node = NodeBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| Attempt::Fail(ipc("creating a node")(e)))?;
        let (info_service, info) = Connection::open_info(&node, name)?;
        let doorbell = Connection::open_doorbell(&node, name)?;
        let mut connection = Connection {
            info,
            info_service,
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
        let info = connection.probe(probe, deadline)?;
        Ok((connection, info))
    }

    /// The info service of `name` and a client port of it: the admission ticket. A daemon
    /// full at its client limit, or one with another wire layout, is final; anything else
    /// (no daemon yet, one still creating its services) is a retry.
    fn open_info(
        node: &Node<ipc::Service>,
        name: &str,
    ) -> Result<(InfoService, Port<wire::InfoRequest, wire::InfoResponse>), Attempt> {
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
        Ok((service, info))
    }

    /// A notifier of the doorbell of `name`, which wakes the daemon's cheap services. A
    /// missing one is a retry: a starting daemon creates it after its info service.
    fn open_doorbell(
        node: &Node<ipc::Service>,
        name: &str,
    ) -> Result<Notifier<ipc::Service>, Attempt> {
        node.service_builder(&Connection::service_name(name, "doorbell").map_err(Attempt::Fail)?)
            .event()
            .open()
            .map_err(|e| Attempt::Retry(format!("doorbell: {e:?}")))?
            .notifier_builder()
            .create()
            .map_err(|e| Attempt::Retry(format!("doorbell: {e:?}")))
    }

    /// Asks `info` within `probe`, doubling it (up to a second) while the daemon that does not
    /// answer is alive, until `deadline`. Records the daemon the connection talks to: the
    /// servers of the info service once the probe was answered (or went unanswered).
    fn probe(&mut self, mut probe: Duration, deadline: Instant) -> Result<Info, Attempt> {
        loop {
            match self.info_within(probe) {
                Ok(info) => {
                    // The daemon that answered is among the servers there now.
                    self.daemon_nodes = server_nodes(&self.info_service);
                    return Ok(info);
                }
                Err(ClientError::Timeout(_)) => {
                    self.daemon_nodes = server_nodes(&self.info_service);
                    if !self.daemon_alive() {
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

    pub(crate) fn doorbell_probability(&self) -> Result<&Notifier<ipc::Service>, ClientError> {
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

/// Connecting, and sending a request once more on a fresh connection when the daemon it went
/// to is gone.
impl Client {
    /// Connection attempts until one succeeds, one fails for good, or `timeout` passes; the
    /// pause between attempts doubles up to [`MAX_BACKOFF`], the info probe of each (which
    /// only a live daemon answers) up to a second.
    pub(crate) fn open_within(
        name: &str,
        timeout: Duration,
    ) -> Result<(Connection, Info), ClientError> {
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

    /// Sends a request with `send`, waits for its answer with `poll`; when none comes within
    /// `resend_after`, opens a fresh connection (a restarted daemon) and sends it once more
    /// there.
    pub(crate) fn call<P, T>(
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
    pub(crate) fn answer<T>(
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
    pub(crate) fn reconnect(&self, within: Duration) -> Result<(), ClientError> {
        let (connection, _) = Client::open_within(&self.name, within)?;
        *self.connection.borrow_mut() = connection;
        Ok(())
    }
}
