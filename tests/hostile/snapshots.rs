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

/// Waits until `local` reports a refusal whose message contains `expected` (and differs from
/// `before`, the refusal of the sample published before), `tick` called meanwhile (the forger
/// handing its history to new subscribers).
fn refused(
    local: &LocalClient,
    expected: &str,
    before: &Option<String>,
    tick: &dyn Fn(),
) -> String {
    let started = Instant::now();
    loop {
        tick();
        if let Some(why) = local.refused() {
            if why.contains(expected) && Some(&why) != before.as_ref() {
                assert!(matches!(local.status(), LocalStatus::RoundTrip));
                return why;
            }
        }
        assert!(
            started.elapsed() < Duration::from_secs(20),
            "never refused with {expected:?}: {:?}",
            local.refused()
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
    let mut before = None;
    for (bytes, expected) in [
        (vec![0xab; 4096], "magic"),
        (good[..good.len() / 2].to_vec(), "bytes"),
        (flipped, "checksum"),
    ] {
        publish(&bytes);
        let why = refused(&local, expected, &before, &|| {
            publisher.update_connections().unwrap();
        });
        before = Some(why);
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
    assert!(matches!(local.status(), LocalStatus::RoundTrip));
}
