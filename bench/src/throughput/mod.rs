//! `throughput`: batch predict through the daemon at growing batch sizes, success-probability
//! integration (interpolant evaluations per second, QMC and directional), many concurrent
//! clients at a robot's control rate, and database build speed (Rapier episodes per second).
//!
//! Each measurement has its module and gives its part of the report as JSON; this one runs them
//! around one daemon and assembles the report, [`tables`] prints it for people.

mod batch;
mod clients;
mod episodes;
mod precision;
mod probability;
mod tables;

use std::path::{Path, PathBuf};

use anyhow::Result;
use latticedb::db::Database;
use serde_json::{json, Value};

use crate::report::{self, Target};
use crate::setup::{self, Server, TempDir};
use crate::Wait;

/// Options of `throughput`.
#[derive(Debug, clap::Args)]
pub struct ThroughputArgs {
    /// A short run (well under a minute).
    #[arg(long)]
    pub quick: bool,
    /// Print JSON instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// The 6D database (default: a 6D/1004 star database built once into target/bench).
    #[arg(long)]
    pub db6: Option<PathBuf>,
    /// Control period of each concurrent client, microseconds (1000: a 1 kHz robot loop).
    #[arg(long, default_value_t = 1000)]
    pub client_period_us: u64,
}

/// Every measurement's part of the report.
struct Figures {
    batch: Value,
    probability: Value,
    precision: Value,
    concurrent: Value,
    build: Value,
}

/// Runs `throughput`.
pub fn run(args: &ThroughputArgs) -> Result<()> {
    let db6 = setup::database_6d(args.db6.as_deref())?;
    let db = setup::open_database(&db6)?;
    let threads = rayon::current_num_threads();
    let figures = measure(args, &db, &db6, threads)?;
    let targets = targets(&figures);
    let out = json!({
        "command": "throughput",
        "unix_time_s": report::unix_time_s(),
        "quick": args.quick,
        "threads": threads,
        "database": {"path": db6.display().to_string(), "dims": db.dims(), "directions": db.direction_count()},
        "batch_predict": figures.batch,
        "success_probability": figures.probability,
        "probability_to_standard_error": figures.precision,
        "concurrent_clients": figures.concurrent,
        "build": figures.build,
        "targets": targets,
    });
    report::emit(args.json, &out, || {
        tables::print(&out);
        report::print_targets(&targets);
    })
}

/// The measurements through one daemon (events mode, not pinned: batches use both cores) and
/// in process, then the build rates once the daemon is gone, so that the episodes have the
/// cores to themselves.
fn measure(args: &ThroughputArgs, db: &Database, db6: &Path, threads: usize) -> Result<Figures> {
    let dir = TempDir::new("latticedb-bench-tp")?;
    let name = format!("bench{}-tp-6d", std::process::id());
    let link = dir.path().join(format!("{name}.ldb"));
    std::os::unix::fs::symlink(std::fs::canonicalize(db6)?, &link)?;
    let mut daemon_args = setup::server_args("serve-daemon", Wait::Events, None);
    daemon_args.push(link.display().to_string());
    let mut daemon = Server::start("daemon", &daemon_args)?;
    let client = setup::connect(&name)?;
    let local = latticedb::local::LocalClient::connect(&name, setup::CONNECT_TIMEOUT)?;
    if !local.wait_for_snapshot(setup::CONNECT_TIMEOUT) {
        anyhow::bail!("no published snapshot of {name}: {:?}", local.status());
    }
    let batch = batch::rates(db, &client, &local, args.quick)?;
    let probability = probability::rates(db, args.quick, threads)?;
    let precision = precision::cost(db, &client)?;
    let concurrent = clients::concurrent(db, &name, args.quick, args.client_period_us)?;
    daemon.check_alive()?;
    drop(client);
    drop(daemon);
    let build = episodes::rates(args.quick)?;
    Ok(Figures {
        batch,
        probability,
        precision,
        concurrent,
        build,
    })
}

/// `field` of the row of the JSON array `rows` whose `key` is `n`; NaN without such a row.
fn row_field(rows: &Value, key: &str, n: u64, field: &str) -> f64 {
    rows.as_array()
        .and_then(|rows| rows.iter().find(|r| r[key] == n))
        .and_then(|r| r[field].as_f64())
        .unwrap_or(f64::NAN)
}

/// The published targets.
fn targets(f: &Figures) -> Vec<Target> {
    let per_core = |e: &str| {
        f.probability[e]["evaluations_per_s_per_core"]
            .as_f64()
            .unwrap_or(f64::NAN)
    };
    vec![
        Target::at_least(
            "batch predict of 1024 (6D), predictions/s",
            row_field(&f.batch["daemon"], "batch", 1024, "predictions_per_s"),
            5e6,
        ),
        Target::at_least(
            "batch predict in process, all threads (6D), predictions/s",
            f.batch["in_process_all_threads_per_s"]
                .as_f64()
                .unwrap_or(f64::NAN),
            8e6,
        ),
        Target::at_least(
            "local batches of 1024 over in-process predict_batch, 1 thread",
            f.batch["local_batch_1024_1_thread_per_s"]
                .as_f64()
                .unwrap_or(f64::NAN)
                / f.batch["in_process_1_thread_per_s"]
                    .as_f64()
                    .unwrap_or(f64::NAN),
            1.0,
        ),
        Target::at_least("QMC evaluations/s per core (6D)", per_core("qmc"), 4e6),
        Target::at_most(
            "probability to se 0.001 in process, in predictions",
            f.precision["in_process"]["in_predictions"]
                .as_f64()
                .unwrap_or(f64::NAN),
            20_000.0,
        ),
        Target::at_most(
            "probability to se 0.001 via the daemon, in predictions",
            f.precision["daemon"]["in_predictions"]
                .as_f64()
                .unwrap_or(f64::NAN),
            20_000.0,
        ),
        Target::at_most(
            "32 clients: p99 / single-client p99",
            row_field(
                &f.concurrent["levels"],
                "clients",
                32,
                "p99_ratio_to_single",
            ),
            10.0,
        ),
    ]
}
