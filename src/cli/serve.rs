//! The `serve` command (the main job) and `ipc-layout`.

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use latticedb::daemon::{self, DaemonConfig, Limits, WaitMode};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::Duration;

#[derive(clap::Args)]
pub(crate) struct ServeArgs {
    /// Database files or directories of them (default: the shipped databases in data/).
    pub(crate) files: Vec<PathBuf>,
    /// How to wait for requests.
    #[arg(long, value_enum, default_value = "events")]
    pub(crate) wait: WaitArg,
    /// Give the thread that answers predictions real-time priority N (SCHED_FIFO, 1-99; events
    /// mode only; needs CAP_SYS_NICE or `ulimit -r` of at least N), so that nothing else on the
    /// host delays a prediction.
    #[arg(long, value_name = "N")]
    pub(crate) realtime_priority: Option<u8>,
    /// Clients per service.
    #[arg(long, default_value_t = Limits::default().max_clients)]
    pub(crate) max_clients: usize,
    /// Requests a client may have in flight per service.
    #[arg(long, default_value_t = Limits::default().max_active_requests)]
    pub(crate) max_active_requests: usize,
    /// Errors in one batch request.
    #[arg(long, default_value_t = Limits::default().max_batch)]
    pub(crate) max_batch: usize,
    /// Points or directions in one probability request.
    #[arg(long, default_value_t = Limits::default().max_samples)]
    pub(crate) max_samples: usize,
    /// How often the files are checked for replacement, milliseconds.
    #[arg(long, default_value_t = 200)]
    pub(crate) watch_interval_ms: u64,
    /// Refine the served databases in the background with more simulations (low-priority
    /// threads; each round is written to the file and swapped in). Only databases of built-in
    /// subtasks are refined.
    #[arg(long)]
    pub(crate) refine: bool,
    /// Refinement budget per file (simulations recorded in the file in total).
    #[arg(long, default_value_t = 10_000)]
    pub(crate) refine_max_simulations: usize,
    /// Refinement threads.
    #[arg(long, default_value_t = 1)]
    pub(crate) refine_threads: usize,
    /// Refinement tolerance on success radii, lattice units (default: epsilon / 2).
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) refine_tolerance: Option<f64>,
    /// The error density to refine for (as `refine --sigma`: one value for every coordinate,
    /// or one per coordinate; a database of another dimension is then not refined).
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub(crate) refine_sigma: Vec<f64>,
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum WaitArg {
    /// Sleep until a client rings (near-zero idle CPU).
    Events,
    /// Busy polling of predict requests (lowest latency; keeps one core busy).
    Spin,
}

#[derive(clap::Args)]
pub(crate) struct IpcLayoutArgs {
    /// Print JSON.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn database_files(args: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let roots: Vec<PathBuf> = if args.is_empty() {
        let local = PathBuf::from("data");
        if local.is_dir() {
            vec![local]
        } else {
            vec![Path::new(env!("CARGO_MANIFEST_DIR")).join("data")]
        }
    } else {
        args.to_vec()
    };
    let mut files = Vec::new();
    for root in roots {
        if root.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(&root)
                .with_context(|| format!("reading {}", root.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|e| e == "ldb"))
                .collect();
            found.sort();
            if found.is_empty() {
                bail!("{} holds no .ldb files", root.display());
            }
            files.extend(found);
        } else {
            files.push(root);
        }
    }
    Ok(files)
}

pub(crate) fn serve_command(args: &ServeArgs) -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        // Colours only for a person at a terminal: a daemon's log usually goes to a file or a
        // journal, where escape codes are noise (and NO_COLOR turns them off anywhere).
        .with_ansi(
            std::io::IsTerminal::is_terminal(&std::io::stderr())
                && std::env::var_os("NO_COLOR").is_none_or(|v| v.is_empty()),
        )
        .init();
    let config = DaemonConfig {
        files: database_files(&args.files)?,
        wait: match args.wait {
            WaitArg::Events => WaitMode::Events,
            WaitArg::Spin => WaitMode::Spin,
        },
        limits: Limits {
            max_clients: args.max_clients.max(1),
            max_active_requests: args.max_active_requests.max(1),
            max_batch: args.max_batch.max(1),
            max_samples: args.max_samples.max(1),
            max_nodes: (2 * args.max_clients).max(16),
        },
        watch_interval: Duration::from_millis(args.watch_interval_ms.max(10)),
        realtime_priority: args.realtime_priority,
        refine: args.refine.then(|| daemon::RefineConfig {
            threads: args.refine_threads.max(1),
            params: latticedb::refine::RefineParams {
                max_simulations: args.refine_max_simulations,
                tolerance: args.refine_tolerance,
                sigma: (!args.refine_sigma.is_empty()).then(|| args.refine_sigma.clone()),
                ..Default::default()
            },
        }),
    };
    daemon::serve(&config, Arc::new(AtomicBool::new(false)))?;
    Ok(())
}

pub(crate) fn ipc_layout_command(args: &IpcLayoutArgs) -> Result<()> {
    let contract = latticedb_ipc_types::contract();
    if args.json {
        outln!("{}", serde_json::to_string_pretty(&contract)?);
        return Ok(());
    }
    outln!(
        "latticedb wire contract, layout version {} (--json for all of it)",
        contract.layout_version
    );
    outln!("\nservices:");
    for s in &contract.services {
        let payload = |p: &Option<latticedb_ipc_types::contract::Payload>| {
            p.as_ref().map_or(String::new(), |p| {
                if p.slice {
                    format!("[{}]", p.ty)
                } else {
                    p.ty.to_string()
                }
            })
        };
        match s.doorbell {
            Some(bell) => outln!(
                "  {:<44} {} -> {}, then ring {bell}",
                s.name,
                payload(&s.request),
                payload(&s.response)
            ),
            None => match &s.publishes {
                Some(sample) => outln!(
                    "  {:<44} publish-subscribe, publishes {}",
                    s.name,
                    payload(&Some(sample.clone()))
                ),
                None => outln!("  {:<44} event (doorbell)", s.name),
            },
        }
    }
    for set in &contract.codes {
        outln!("\n{} ({}):", set.name, set.fields.join(", "));
        for c in &set.codes {
            outln!("  {:>3}  {:<22} {}", c.value, c.name, c.meaning);
        }
    }
    for l in &contract.types {
        outln!("\n{} (size {}, align {})", l.type_name, l.size, l.align);
        for f in &l.fields {
            outln!(
                "  {:<44} {:<20} offset {:>5}  size {:>5}",
                f.name,
                f.ty,
                f.offset,
                f.size
            );
        }
    }
    Ok(())
}

/// A served database name (no path separator, no extension, not an existing file).
pub(crate) fn is_database_name(file: &Path) -> bool {
    !file.exists() && file.extension().is_none() && file.components().count() == 1
}
