//! `swap`: how soon a local client predicts on a new generation, and what its predictions
//! cost meanwhile. A local client (`latticedb::local::LocalClient`) of the daemon serving the
//! 6D database predicts in a loop; the bench renames new generations over the served file, and
//! a subscriber of its own times each generation's publication. Per swap: the delay from the
//! rename to the publication (the daemon's watcher, its open, the copy into the sample) and
//! from the publication to the local client's first answer on it (its copy, its open with
//! every check, the smooth model's fit); and the local predictions' latency through all of it.

use std::time::{Duration, Instant};

use anyhow::{bail, Result};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use latticedb::db::{self, Contents};
use latticedb::local::{LocalClient, LocalStatus};
use latticedb_ipc_types as wire;
use serde_json::json;

use crate::report::{self, Summary};
use crate::setup::{self, Server};
use crate::Wait;

/// Options of `swap`.
#[derive(Debug, clap::Args)]
pub struct SwapArgs {
    /// Three swaps instead of ten.
    #[arg(long)]
    pub quick: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// The 6D database (default: the bench's 6D/1004 star, built once).
    #[arg(long)]
    pub db6: Option<std::path::PathBuf>,
}

/// Runs `swap`.
pub fn run(args: &SwapArgs) -> Result<()> {
    let source = setup::database_6d(args.db6.as_deref())?;
    let db = setup::open_database(&source)?;
    let errors = setup::random_errors(&db, 4096, 29);
    let dir = setup::TempDir::new("latticedb-bench-swap")?;
    let name = format!("bench{}-swap", std::process::id());
    let path = dir.path().join(format!("{name}.ldb"));
    std::fs::copy(&source, &path)?;
    let mut daemon_args = setup::server_args("serve-daemon", Wait::Events, None);
    daemon_args.push(path.display().to_string());
    let mut daemon = Server::start("daemon", &daemon_args)?;
    let local = LocalClient::connect(&name, setup::CONNECT_TIMEOUT)?;
    if !local.wait_for_snapshot(setup::CONNECT_TIMEOUT) {
        bail!("no published snapshot: {:?}", local.status());
    }
    let node = NodeBuilder::new().create::<ipc::Service>()?;
    let service: ServiceName = wire::service_name(&name, "snapshot").as_str().try_into()?;
    let watcher = node
        .service_builder(&service)
        .publish_subscribe::<[u8]>()
        .user_header::<u64>()
        .open()?
        .subscriber_builder()
        .create()?;
    // The current generation first (handed to a new subscriber as history).
    let mut last = Vec::new();
    let subscribed = Instant::now();
    while !received(&watcher, &mut last)? {
        if subscribed.elapsed() > setup::CONNECT_TIMEOUT {
            bail!("the daemon never handed over its current snapshot");
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    let mut latency = report::histogram();
    let mut swaps = Vec::new();
    for s in 0..if args.quick { 3 } else { 10 } {
        let generation = db.generation() + 1 + s as u64;
        swaps.push(one_swap(
            &Swap {
                db: &db,
                path: &path,
                local: &local,
                watcher: &watcher,
                errors: &errors,
                generation,
            },
            &mut last,
            &mut latency,
        )?);
    }
    daemon.check_alive()?;
    let during = Summary::of(&latency);
    let out = json!({
        "command": "swap",
        "database": source.display().to_string(),
        "file_bytes": db.file_bytes(),
        "swaps": swaps,
        "local_predictions_during": during,
        "unix_time_s": report::unix_time_s(),
    });
    report::emit(args.json, &out, || {
        println!(
            "generations swapped under a local client ({} bytes each)",
            db.file_bytes()
        );
        for s in &swaps {
            println!(
                "  generation {}: published {:.1} ms after the rename, predicted on locally {:.1} ms after its publication",
                s["generation"],
                s["rename_to_publication_ms"].as_f64().unwrap_or(f64::NAN),
                s["publication_to_local_ms"].as_f64().unwrap_or(f64::NAN)
            );
        }
        report::print_table(
            "local predictions meanwhile",
            &[("local 6D".into(), during)],
        );
    })
}

/// What one swap needs.
struct Swap<'a> {
    db: &'a latticedb::db::Database,
    path: &'a std::path::Path,
    local: &'a LocalClient,
    watcher: &'a Subscriber<ipc::Service, [u8], u64>,
    errors: &'a [Vec<f64>],
    generation: u64,
}

/// Renames `generation` over the served file and predicts locally (into `latency`) until the
/// local client answers on it; returns the swap's delays.
fn one_swap(
    w: &Swap<'_>,
    last: &mut Vec<u8>,
    latency: &mut hdrhistogram::Histogram<u64>,
) -> Result<serde_json::Value> {
    let (db, generation) = (w.db, w.generation);
    let mut next = Contents::from_database(db);
    next.metadata.generation = generation;
    db::write_atomic(w.path, &next)?;
    let renamed = Instant::now();
    let (mut published, mut installed) = (None, None);
    let mut e_y = vec![0.0; db.output_dims()];
    let mut i = 0;
    while installed.is_none() {
        let t = Instant::now();
        std::hint::black_box(
            w.local
                .predict_into(&w.errors[i % w.errors.len()], &mut e_y)?,
        );
        latency.record((t.elapsed().as_nanos() as u64).max(1))?;
        i += 1;
        if published.is_none() && received(w.watcher, last)? {
            published = Some(renamed.elapsed());
        }
        if w.local.status() == (LocalStatus::Local { generation }) {
            installed = Some(renamed.elapsed());
        }
        if renamed.elapsed() > Duration::from_secs(60) {
            bail!("generation {generation} never reached the local client");
        }
    }
    let (published, installed) = (published.unwrap_or_default(), installed.unwrap_or_default());
    Ok(json!({
        "generation": generation,
        "rename_to_publication_ms": published.as_secs_f64() * 1e3,
        "publication_to_local_ms": installed.saturating_sub(published).as_secs_f64() * 1e3,
    }))
}

/// Whether a sample other than the last one seen has arrived (its header and section table,
/// whose checksums cover the file, differ); older ones are let go unread.
fn received(watcher: &Subscriber<ipc::Service, [u8], u64>, last: &mut Vec<u8>) -> Result<bool> {
    let mut new = false;
    while let Some(sample) = watcher.receive()? {
        let bytes = sample.payload();
        let head = &bytes[..bytes.len().min(4096)];
        if head != last.as_slice() {
            *last = head.to_vec();
            new = true;
        }
    }
    Ok(new)
}
