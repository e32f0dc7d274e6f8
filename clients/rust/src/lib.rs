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
//!
//! The crate, one concept per module (everything public is re-exported here):
//!
//! | module | what it holds |
//! |---|---|
//! | `client` | [`Client`]: connecting, `info`, `predict` |
//! | `batch` | [`Client::predict_batch`]: requests in flight, in order |
//! | `probability` | [`Client::success_probability`], [`Client::success_probability_empirical`] and [`gaussian`] |
//! | `connection` | one connection's node and ports; resending on a fresh one when the daemon is gone ([`RESEND_AFTER`]) |
//! | `wait` | how a call waits without taking the daemon's cores ([`SPIN_FOR`], [`YIELD_FOR`]; the batch waiting policies) |
//! | `answers` | [`Info`], [`Prediction`], [`Probability`] and their conversion from the wire |
//! | `error` | [`ClientError`], [`IpcError`], [`shown`] |

#![warn(missing_docs)]

mod answers;
mod batch;
mod client;
mod connection;
mod error;
mod probability;
mod wait;

pub use answers::{Info, Prediction, Probability};
pub use batch::BATCHES_IN_FLIGHT;
pub use client::Client;
pub use connection::RESEND_AFTER;
pub use error::{shown, ClientError, IpcError};
pub use latticedb_ipc_types::Status;
pub use probability::{gaussian, gaussian_to, mixture, FIRST_SAMPLES};
pub use wait::{SPIN_FOR, YIELD_FOR};
