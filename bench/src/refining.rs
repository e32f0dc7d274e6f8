//! `refining`: predict latency while the daemon refines the database it serves (`serve
//! --refine`: Rapier simulations on a low-priority thread, each round written and swapped in)
//! against the same daemon idle, in phases idle / refining / idle so that drift shows.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::Result;
use serde_json::{json, Value};

use crate::report::{self, Summary, Target};
use crate::setup::{self, Server, TempDir};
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
    let db = setup::open_database(&source)?;
    let errors = setup::random_errors(&db, 4096, 13);
    let phase = Duration::from_secs(if args.quick { 3 } else { 20 });
    let mut modes = serde_json::Map::new();
    let mut targets = Vec::new();
    {
        let dir = TempDir::new("latticedb-bench-refining")?;
        let phases = Phases {
            source: &source,
            dir: dir.path(),
            errors: &errors,
            phase,
            settle: Duration::from_secs(if args.quick { 1 } else { 3 }),
        };
        for wait in [Wait::Events, Wait::Spin] {
            let (target, figures) = phases.measure(wait)?;
            targets.push(target);
            modes.insert(wait.name().into(), figures);
        }
    }
    let out = json!({
        "command": "refining",
        "database": source.display().to_string(),
        "seconds_per_phase": phase.as_secs(),
        "modes": modes,
        "targets": targets,
    });
    report::emit(args.json, &out, || {
        print_tables(&out);
        report::print_targets(&targets);
    })
}

/// What each wait mode measures with.
struct Phases<'a> {
    /// The database copied for each daemon.
    source: &'a Path,
    /// Where the copies go.
    dir: &'a Path,
    errors: &'a [Vec<f64>],
    /// How long each phase lasts.
    phase: Duration,
    /// How long the refiner runs before its phase is measured.
    settle: Duration,
}

impl Phases<'_> {
    /// Phases idle / refining / idle of one wait mode: an idle daemon measured, then suspended
    /// while a second daemon refines its own copy and is measured, then the idle one again. The
    /// target, and the mode's figures.
    fn measure(&self, wait: Wait) -> Result<(Target, Value)> {
        let name = format!("bench{}-refining-{}", std::process::id(), wait.name());
        let idle_path = self.dir.join(format!("{name}-idle.ldb"));
        let busy_path = self.dir.join(format!("{name}.ldb"));
        std::fs::copy(self.source, &idle_path)?;
        std::fs::copy(self.source, &busy_path)?;
        let idle_daemon = start_daemon(wait, &idle_path, false)?;
        let idle = setup::connect(&format!("{name}-idle"))?;
        let (before, _, _) = phase(&idle, self.errors, self.phase)?;
        idle_daemon.pause();
        let busy_daemon = start_daemon(wait, &busy_path, true)?;
        let busy = setup::connect(&name)?;
        // Let the refiner get going (its first round) before measuring.
        std::thread::sleep(self.settle);
        let (during, g0, g1) = phase(&busy, self.errors, self.phase)?;
        let simulations = busy.info()?.simulations;
        drop(busy);
        drop(busy_daemon);
        idle_daemon.resume();
        let (after, _, _) = phase(&idle, self.errors, self.phase)?;
        let (before, during, after) = (
            Summary::of(&before),
            Summary::of(&during),
            Summary::of(&after),
        );
        let idle_p99 = 0.5 * (before.p99_us + after.p99_us);
        let ratio = during.p99_us / idle_p99;
        let target = Target::at_most(
            &format!("{}: p99 refining / p99 idle", wait.name()),
            ratio,
            2.0,
        );
        let figures = json!({
            "idle_before": before,
            "refining": during,
            "idle_after": after,
            "p99_ratio_to_idle": ratio,
            "generations_during": [g0, g1],
            "simulations_at_end": simulations,
        });
        Ok((target, figures))
    }
}

/// A daemon serving `path` in wait mode `wait`, refining it when `refine` says so.
fn start_daemon(wait: Wait, path: &Path, refine: bool) -> Result<Server> {
    let mut args = setup::server_args("serve-daemon", wait, None);
    if refine {
        args.push("--refine".into());
    }
    args.push(path.display().to_string());
    Server::start("daemon", &args)
}

/// Each mode's phases as a table.
fn print_tables(out: &Value) {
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
}
