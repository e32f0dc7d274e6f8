//! Why a call fails: [`ClientError`], with iceoryx2's own errors kept in [`IpcError`], and
//! [`shown`], the form in which messages show a database name.

use std::time::Duration;

use iceoryx2::service::builder::request_response::RequestResponseOpenError;
use iceoryx2::service::port_factory::client::ClientCreateError;

use latticedb_ipc_types::Status;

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

/// The conversion of an iceoryx2 error into a [`ClientError::Ipc`] that says what the client was
/// doing (`context`), for `map_err`.
pub(crate) fn ipc<E: Into<IpcError>>(context: &'static str) -> impl FnOnce(E) -> ClientError {
    move |e| ClientError::Ipc {
        context,
        source: e.into(),
    }
}
