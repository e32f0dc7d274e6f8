//! `refining`: predict latency while the daemon refines the database it serves (`serve
//! --refine`: Rapier simulations on a low-priority thread, each round written and swapped in)
//! against the same daemon idle, in phases idle / refining / idle so that drift shows.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use latticedb::db::Database;
use serde_json::json;

use crate::report::{self, Summary, Target};
use crate::setup::{self, Server};
use crate::Wait;

/// Options of `refining`.
#[derive(Debug, clap::Args)]
pub struct RefiningArgs {
    /// A short run.
    #[arg(long)]
    pub quick: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// The database to copy and refine (default: the shipped 3D grasp, Rapier).
    #[arg(long)]
    pub db: Option<PathBuf>,
}

/// Back-to-back predict round trips for `duration` (the first 200 untimed).
fn phase(
    client: &latticedb_client::Client,
    errors: &[Vec<f64>],
    duration: Duration,
) -> Result<(hdrhistogram::Histogram<u64>, u64, u64)> {
    let mut h = report::histogram();
    let first = client.info()?.generation;
    let began = Instant::now();
    let mut i = 0usize;
    while began.elapsed() < duration {
        let t = Instant::now();
        std::hint::black_box(client.predict(&errors[i % errors.len()])?);
        if i >= 200 {
            h.record((t.elapsed().as_nanos() as u64).max(1))?;
        }
        i += 1;
    }
    Ok((h, first, client.info()?.generation))
}

/// Runs `refining`.
pub fn run(args: &RefiningArgs) -> Result<()> {
    let source = args
        .db
        .clone()
        .unwrap_or_else(|| setup::workspace_root().join("data").join("grasp-3d-42.ldb"));
    let db = Database::open(&source).with_context(|| format!("opening {}", source.display()))?;
    let errors = setup::random_errors(&db, 4096, 13);
    let dir = std::env::temp_dir().join(format!("latticedb-bench-refining-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let n = Duration::from_secs(if args.quick { 3 } else { 20 });
    let mut modes = serde_json::Map::new();
    let mut targets = Vec::new();
    let result = (|| -> Result<()> {
        for wait in [Wait::Events, Wait::Spin] {
            let name = format!("bench{}-refining-{}", std::process::id(), wait.name());
            let idle_path = dir.join(format!("{name}-idle.ldb"));
            let busy_path = dir.join(format!("{name}.ldb"));
            std::fs::copy(&source, &idle_path)?;
            std::fs::copy(&source, &busy_path)?;
            let start = |path: &PathBuf, refine: bool| {
                let mut a = vec![
                    "serve-daemon".to_string(),
                    "--wait".into(),
                    wait.name().into(),
                ];
                if refine {
                    a.push("--refine".into());
                }
                a.push(path.display().to_string());
                Server::start("daemon", &a)
            };
            let idle_daemon = start(&idle_path, false)?;
            let idle = latticedb_client::Client::connect_with_timeout(
                &format!("{name}-idle"),
                Duration::from_secs(30),
            )?;
            let (before, _, _) = phase(&idle, &errors, n)?;
            idle_daemon.pause();
            let busy_daemon = start(&busy_path, true)?;
            let busy =
                latticedb_client::Client::connect_with_timeout(&name, Duration::from_secs(30))?;
            // Let the refiner get going (its first round) before measuring.
            std::thread::sleep(Duration::from_secs(if args.quick { 1 } else { 3 }));
            let (during, g0, g1) = phase(&busy, &errors, n)?;
            let simulations = busy.info()?.simulations;
            drop(busy);
            drop(busy_daemon);
            idle_daemon.resume();
            let (after, _, _) = phase(&idle, &errors, n)?;
            let (before, during, after) = (
                Summary::of(&before),
                Summary::of(&during),
                Summary::of(&after),
            );
            let idle_p99 = 0.5 * (before.p99_us + after.p99_us);
            let ratio = during.p99_us / idle_p99;
            targets.push(Target::at_most(
                &format!("{}: p99 refining / p99 idle", wait.name()),
                ratio,
                2.0,
            ));
            modes.insert(
                wait.name().into(),
                json!({
                    "idle_before": before,
                    "refining": during,
                    "idle_after": after,
                    "p99_ratio_to_idle": ratio,
                    "generations_during": [g0, g1],
                    "simulations_at_end": simulations,
                }),
            );
        }
        Ok(())
    })();
    let _ = std::fs::remove_dir_all(&dir);
    result?;
    let out = json!({
        "command": "refining",
        "database": source.display().to_string(),
        "seconds_per_phase": n.as_secs(),
        "modes": modes,
        "targets": targets,
    });
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        for (mode, m) in out["modes"].as_object().into_iter().flatten() {
            let rows: Vec<(String, Summary)> = ["idle_before", "refining", "idle_after"]
                .iter()
                .map(|k| {
                    (
                        k.to_string(),
                        serde_json::from_value(m[*k].clone()).expect("a summary"),
                    )
                })
                .collect();
            report::print_table(
                &format!(
                    "\n{mode} mode (generations {} while measuring)",
                    m["generations_during"]
                ),
                &rows,
            );
        }
        report::print_targets(&targets);
    }
    Ok(())
}
