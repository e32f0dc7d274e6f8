//! Published snapshots: each generation of each served database, as the daemon validated it,
//! published once on the database's `snapshot` service (iceoryx2 publish-subscribe, a slice of
//! the file's bytes, the daemon's instance in the user header) for clients that predict in
//! their own process ([`crate::local`]). The service keeps the latest generation as history, so
//! a client that subscribes later receives it. A failure here costs only the local mode:
//! clients fall back to the round trip, and the daemon goes on serving.

use std::sync::Arc;

use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use latticedb_ipc_types as wire;
use tracing::warn;

use super::{Limits, Loaded, Served};

/// Chunks of the publisher's data segment, each as long as a generation's file: the latest,
/// the one before it while a client still copies it, and two for clients slow to let go.
/// A client holds a sample only while it copies it.
const CHUNKS: usize = 4;

/// The publisher of one served database and the generation it last published.
struct Snapshot {
    served: Arc<Served>,
    publisher: Publisher<ipc::Service, [u8], u64>,
    published: Option<Arc<Loaded>>,
    /// The generation whose publication last failed (logged once).
    failed: Option<u64>,
}

/// Every served database's publisher.
pub(super) struct Snapshots {
    snapshots: Vec<Snapshot>,
}

impl Snapshots {
    /// A publisher for each served database; one that cannot be created is logged and left
    /// out (its clients predict through the daemon).
    pub(super) fn new(node: &Node<ipc::Service>, served: &[Arc<Served>], limits: &Limits) -> Self {
        let snapshots = served
            .iter()
            .filter_map(|s| match publisher(node, s, limits) {
                Ok(publisher) => Some(Snapshot {
                    served: Arc::clone(s),
                    publisher,
                    published: None,
                    failed: None,
                }),
                Err(e) => {
                    warn!(
                        name = s.name,
                        "no published snapshots (local mode unavailable): {e}"
                    );
                    None
                }
            })
            .collect();
        let mut snapshots = Snapshots { snapshots };
        snapshots.publish_changes();
        snapshots
    }

    /// Publishes every generation swapped in since the last call, and hands the latest to
    /// clients that subscribed since (iceoryx2 delivers history when a publisher updates its
    /// connections).
    pub(super) fn publish_changes(&mut self) {
        for s in &mut self.snapshots {
            // First, so that chunks subscribers let go of (or left behind when they died) come
            // back before a loan needs them, and new subscribers get the history.
            if let Err(e) = s.publisher.update_connections() {
                warn!(name = s.served.name, "snapshot subscribers: {e:?}");
            }
            let current = s.served.get();
            if s.published
                .as_ref()
                .is_some_and(|p| Arc::ptr_eq(p, &current))
            {
                continue;
            }
            match publish(&s.publisher, current.db.bytes(), s.served.instance) {
                Ok(()) => {
                    s.published = Some(current);
                    s.failed = None;
                }
                Err(e) => {
                    let generation = current.db.generation();
                    if s.failed != Some(generation) {
                        warn!(
                            name = s.served.name,
                            generation, "snapshot not published (retried every 20 ms): {e}"
                        );
                        s.failed = Some(generation);
                    }
                }
            }
        }
    }
}

fn publisher(
    node: &Node<ipc::Service>,
    s: &Served,
    limits: &Limits,
) -> Result<Publisher<ipc::Service, [u8], u64>, String> {
    let name = wire::service_name(&s.name, "snapshot");
    let service: ServiceName = name.as_str().try_into().map_err(|e| format!("{e:?}"))?;
    super::cleanup::remove_hanging_service(
        node.config(),
        &service,
        MessagingPattern::PublishSubscribe,
    );
    let len = s.get().db.bytes().len();
    node.service_builder(&service)
        .publish_subscribe::<[u8]>()
        .user_header::<u64>()
        .max_publishers(1)
        .max_subscribers(limits.max_clients)
        .max_nodes(limits.max_nodes)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| format!("{name}: {e:?}"))?
        .publisher_builder()
        .initial_max_slice_len(len)
        .allocation_strategy(AllocationStrategy::PowerOfTwo)
        .override_sample_preallocation(|_| CHUNKS)
        .create()
        .map_err(|e| format!("{name}: {e:?}"))
}

/// One generation's bytes, with the daemon's instance in the header.
fn publish(
    publisher: &Publisher<ipc::Service, [u8], u64>,
    bytes: &[u8],
    instance: u64,
) -> Result<(), String> {
    let mut sample = publisher
        .loan_slice_uninit(bytes.len())
        .map_err(|e| format!("{e:?}"))?;
    *sample.user_header_mut() = instance;
    let sample = sample.write_from_slice(bytes);
    sample.send().map_err(|e| format!("{e:?}"))?;
    Ok(())
}
