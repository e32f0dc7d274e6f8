//! The local mode's snapshot service against a process that publishes on it before the daemon
//! does: garbage, a truncated database and one with a flipped byte are refused by the local
//! client (it says why and answers by the round trip), and the daemon, whose publisher cannot
//! join, serves all the same.

use std::time::{Duration, Instant};

use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use latticedb::db::Database;
use latticedb::local::{LocalClient, LocalStatus};
use latticedb_ipc_types as wire;

use crate::common::{self, check_answer, random_errors, Daemon};

/// Waits until `local` reports a refusal whose message contains `expected`, `tick` called
/// meanwhile (the forger handing its history to new subscribers).
fn refused(local: &LocalClient, expected: &str, tick: &dyn Fn()) {
    let started = Instant::now();
    loop {
        tick();
        if let LocalStatus::RoundTrip { refused: Some(why) } = local.status() {
            if why.contains(expected) {
                return;
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "never refused with {expected:?}: {:?}",
            local.status()
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

#[test]
fn forged_snapshots_are_refused_and_the_round_trip_answers() {
    let dir = tempfile::tempdir().unwrap();
    let name = common::unique("forgedsnap");
    let path = dir.path().join(format!("{name}.ldb"));
    std::fs::copy(common::shipped("grasp-2d-12.ldb"), &path).unwrap();
    let good = std::fs::read(&path).unwrap();
    // The forger: the snapshot service, created before any daemon, with its only publisher.
    let node = NodeBuilder::new().create::<ipc::Service>().unwrap();
    let service: ServiceName = wire::service_name(&name, "snapshot")
        .as_str()
        .try_into()
        .unwrap();
    let publisher = node
        .service_builder(&service)
        .publish_subscribe::<[u8]>()
        .user_header::<u64>()
        .max_publishers(1)
        .history_size(1)
        .subscriber_max_buffer_size(1)
        .subscriber_max_borrowed_samples(1)
        .create()
        .unwrap()
        .publisher_builder()
        .initial_max_slice_len(good.len())
        .create()
        .unwrap();
    let publish = |bytes: &[u8]| {
        let sample = publisher.loan_slice_uninit(bytes.len()).unwrap();
        sample.write_from_slice(bytes).send().unwrap();
    };
    let local = LocalClient::connect(&name, Duration::from_secs(20)).unwrap();
    let mut flipped = good.clone();
    flipped[good.len() / 2] ^= 0x40;
    for (bytes, expected) in [
        (vec![0xab; 4096], "the snapshot of"),
        (good[..good.len() / 2].to_vec(), "the snapshot of"),
        (flipped, "checksum"),
    ] {
        publish(&bytes);
        refused(&local, expected, &|| {
            publisher.update_connections().unwrap();
        });
    }
    // The daemon cannot publish on the forger's service, and serves regardless: the local
    // client answers through it.
    let daemon = Daemon::serving(dir, path, &[]);
    let db = Database::open(&daemon.path).unwrap();
    let _ = daemon.connect();
    for e in random_errors(&db, 50, 3) {
        let p = local.predict(&e).unwrap();
        check_answer(&db, &e, &p).unwrap();
    }
    assert!(matches!(local.status(), LocalStatus::RoundTrip { .. }));
}
