//! The daemon against clients that lie, files changed under it, and load past its limits, as an
//! attacker or a careless administrator would try it: forged counts and iceoryx2 header fields
//! get an error status while other clients' answers stay bit-identical; a served file written
//! in place, truncated and deleted changes no answer until a valid file is renamed in; FIFOs,
//! directories and devices are refused at once; 100 clients against 64 places get 64 served
//! (busy, on a small host, yet keeping their places) and 36 told the daemon is full; a running
//! client rides through a daemon restart.
//!
//! - `forged.rs`: forged batch and empirical counts, and forged iceoryx2 header fields;
//! - `files.rs`: a served file written in place, truncated, deleted, or replaced by a FIFO;
//!   FIFOs, directories and devices given to the command line;
//! - `load.rs`: a hundred clients against 64 places, a stalled daemon, a restart under a
//!   running query;
//! - `cli.rs`: the command line ends quietly, refuses clearly and never wraps;
//! - `inputs.rs`: FIFOs, devices, sparse giants, endless lines, lying and changed files given to
//!   every input surface of the command line;
//! - `semantics.rs`: files whose sections disagree (boundaries and samples, a crafted refinement
//!   record, old headers and their metadata);
//! - `simulators.rs`: external simulators that hang, close their output, write endless lines or
//!   outlive their shell;
//! - `snapshots.rs`: forged snapshots published before the daemon's, for local clients.

#[path = "../common/mod.rs"]
mod common;

mod cli;
mod files;
mod forged;
mod inputs;
mod load;
mod semantics;
mod simulators;
mod snapshots;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use latticedb::db::Database;
use latticedb_client::Client;

use common::{check_answer, Daemon};

/// Clients in threads that predict `errors` in a loop (single and batched) until stopped,
/// checking every answer against the in-process one: any answer that differs fails.
struct Honest {
    stop: Arc<AtomicBool>,
    clients: Vec<JoinHandle<usize>>,
}

impl Honest {
    /// `count` honest clients of `daemon`, whose file is `db`.
    fn start(
        daemon: &Daemon,
        db: &Arc<Database>,
        errors: &Arc<Vec<Vec<f64>>>,
        count: usize,
    ) -> Honest {
        let stop = Arc::new(AtomicBool::new(false));
        let clients = (0..count)
            .map(|t| {
                let (name, db, errors, stop) = (
                    daemon.name.clone(),
                    Arc::clone(db),
                    Arc::clone(errors),
                    Arc::clone(&stop),
                );
                std::thread::spawn(move || {
                    let client =
                        Client::connect_with_timeout(&name, Duration::from_secs(20)).unwrap();
                    let flat: Vec<f64> = errors.iter().flatten().copied().collect();
                    let mut checked = 0;
                    while !stop.load(Ordering::Relaxed) {
                        for e in errors.iter().skip(t).step_by(count) {
                            let p = client.predict(e).unwrap();
                            check_answer(&db, e, &p).unwrap_or_else(|m| panic!("client {t}: {m}"));
                            checked += 1;
                        }
                        let batch = client.predict_batch(&flat).unwrap();
                        for (e, p) in errors.iter().zip(&batch) {
                            check_answer(&db, e, p)
                                .unwrap_or_else(|m| panic!("client {t} batch: {m}"));
                            checked += 1;
                        }
                    }
                    checked
                })
            })
            .collect();
        Honest { stop, clients }
    }

    /// Stops the clients: how many answers they checked.
    fn finish(self) -> usize {
        self.stop.store(true, Ordering::Relaxed);
        self.clients.into_iter().map(|h| h.join().unwrap()).sum()
    }
}
