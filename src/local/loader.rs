//! The local client's loader thread: subscribes to the database's snapshots, copies each new
//! generation into private memory, opens it with every check, fits the smooth model, and
//! installs it for the predicting thread.

use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::{Duration, Instant};

use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use latticedb_ipc_types as wire;

use super::{lock, Generation, Shared};
use crate::daemon::answers::Loaded;
use crate::db::Database;

/// How long the loader sleeps when no new snapshot is waiting.
const POLL: Duration = Duration::from_millis(1);

/// After this long without a sample the loader subscribes anew, so that a daemon started
/// later or restarted (whose service may be a new one) is found; the new subscription
/// receives the current generation again, which is recognised and skipped.
const RESUBSCRIBE: Duration = Duration::from_secs(1);

/// The largest snapshot copied: a publisher's slice beyond it is refused unread (the largest
/// database file any reader accepts from a user is far smaller).
pub(super) const MAX_SNAPSHOT_BYTES: usize = 1 << 31;

/// Bytes at the start of a snapshot that identify its content: the header and section table,
/// whose checksums cover every section.
const IDENTIFYING_BYTES: usize = 4096;

type SnapshotSubscriber = Subscriber<ipc::Service, [u8], u64>;

/// Runs until the client is dropped.
pub(super) fn run(name: &str, shared: &Shared) {
    let node = match NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
    {
        Ok(node) => node,
        Err(e) => {
            *lock(&shared.refused) = Some(format!("no iceoryx2 node: {e:?}"));
            return;
        }
    };
    let service = wire::service_name(name, "snapshot");
    let mut subscriber: Option<SnapshotSubscriber> = None;
    let mut installed: Option<(u64, Vec<u8>)> = None;
    let mut quiet = Instant::now();
    while !shared.stop.load(Ordering::Acquire) {
        if subscriber.is_none() || quiet.elapsed() >= RESUBSCRIBE {
            // The old subscription's place is given back before the new one takes one.
            drop(subscriber.take());
            subscriber = subscribe(&node, &service);
            quiet = Instant::now();
        }
        let received = match subscriber.as_ref().map(|s| s.receive()) {
            Some(Ok(Some(sample))) => sample,
            Some(Err(_)) => {
                subscriber = None;
                continue;
            }
            _ => {
                std::thread::sleep(POLL);
                continue;
            }
        };
        quiet = Instant::now();
        let instance = *received.user_header();
        let bytes = received.payload();
        let key = &bytes[..bytes.len().min(IDENTIFYING_BYTES)];
        if installed
            .as_ref()
            .is_some_and(|(i, k)| *i == instance && k.as_slice() == key)
        {
            continue;
        }
        if bytes.len() > MAX_SNAPSHOT_BYTES {
            *lock(&shared.refused) = Some(format!(
                "a snapshot of {} bytes was published; at most {MAX_SNAPSHOT_BYTES} are read",
                bytes.len()
            ));
            continue;
        }
        // A private copy first: the shared bytes may change under the checks.
        let copy = bytes.to_vec();
        let key = key.to_vec();
        drop(received);
        match Database::from_bytes(format!("the snapshot of {name}"), &copy) {
            Ok(db) => {
                let generation = Generation::new(Loaded::new(db), instance);
                *lock(&shared.current) = Some(Arc::new(generation));
                *lock(&shared.refused) = None;
                shared.version.fetch_add(1, Ordering::Release);
                installed = Some((instance, key));
            }
            Err(e) => *lock(&shared.refused) = Some(e.to_string()),
        }
    }
}

/// A subscription to `service`, or `None` while nobody publishes it.
fn subscribe(node: &Node<ipc::Service>, service: &str) -> Option<SnapshotSubscriber> {
    let name: ServiceName = service.try_into().ok()?;
    node.service_builder(&name)
        .publish_subscribe::<[u8]>()
        .user_header::<u64>()
        .open()
        .ok()?
        .subscriber_builder()
        .create()
        .ok()
}
