//! `latency`: round trips of predict requests from this process to the daemon, interleaved
//! block by block with the transport floor, the Unix-socket alternative and the in-process
//! call, in both wait modes. Servers not being measured are suspended (SIGSTOP) so that spinning
//! servers never compete for the two cores.
//!
//! A run is its [`Setup`] (databases, service names, sizes), then per wait mode the servers,
//! the connections and the interleaved blocks ([`measure`], over the [`transports`]), then the
//! report ([`report`]: ratios, targets, JSON or tables, the CDF picture).

mod measure;
mod report;
mod transports;

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use latticedb::db::Database;
use latticedb_ipc_types as wire;

use crate::setup::{self, Pinning, TempDir};
use crate::Wait;

/// Options of `latency`.
#[derive(Debug, clap::Args)]
pub struct LatencyArgs {
    /// A short run (under a minute): fewer rounds and smaller blocks.
    #[arg(long)]
    pub quick: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// Only this wait mode (default: both).
    #[arg(long, value_enum)]
    pub wait: Option<Wait>,
    /// Interleaved rounds (each measures every transport once; the first is warm-up).
    #[arg(long)]
    pub rounds: Option<usize>,
    /// Timed round trips per transport per round.
    #[arg(long)]
    pub block: Option<usize>,
    /// The 6D database (default: a 6D/1004 star database built once into target/bench).
    #[arg(long)]
    pub db6: Option<PathBuf>,
    /// The 2D database (default: data/grasp-2d-12.ldb).
    #[arg(long)]
    pub db2: Option<PathBuf>,
    /// Do not pin the client and the servers to separate cores.
    #[arg(long)]
    pub no_pin: bool,
    /// Where the CDF picture goes (default: target/bench/latency.{png,svg}).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// The databases linked into a private directory under per-run stems, so that the services
/// (the daemon serves a file under its stem) are unique to this run.
struct Links {
    /// The service names, 6D first.
    names: [String; 2],
    dir: TempDir,
}

impl Links {
    fn new(files: [&Path; 2]) -> Result<Links> {
        let dir = TempDir::new("latticedb-bench")?;
        let pid = std::process::id();
        let names = [format!("bench{pid}-6d"), format!("bench{pid}-2d")];
        for (file, name) in files.iter().zip(&names) {
            let target = std::fs::canonicalize(file)
                .with_context(|| format!("database {}", file.display()))?;
            std::os::unix::fs::symlink(&target, dir.path().join(format!("{name}.ldb")))?;
        }
        Ok(Links { names, dir })
    }

    /// The linked files, 6D first, as the servers' arguments.
    fn files(&self) -> Vec<String> {
        self.names
            .iter()
            .map(|n| {
                self.dir
                    .path()
                    .join(format!("{n}.ldb"))
                    .display()
                    .to_string()
            })
            .collect()
    }
}

/// What every wait mode measures with.
struct Setup {
    /// Counted before anything is pinned: asked later, the pinned client thread sees one core.
    pinning: Pinning,
    /// The database files, 6D first.
    paths: [PathBuf; 2],
    dbs: [Database; 2],
    links: Links,
    /// Interleaved rounds after the warm-up round.
    rounds: usize,
    /// Timed round trips per transport per round.
    block: usize,
}

impl Setup {
    fn new(args: &LatencyArgs) -> Result<Setup> {
        let pinning = Pinning::detect(args.no_pin);
        let paths = [
            setup::database_6d(args.db6.as_deref())?,
            setup::database_2d(args.db2.as_deref()),
        ];
        let dbs = [
            setup::open_database(&paths[0])?,
            setup::open_database(&paths[1])?,
        ];
        if dbs.iter().any(|db| db.dims() > wire::MAX_DIMS) {
            bail!(
                "the databases must have at most {} error dimensions",
                wire::MAX_DIMS
            );
        }
        let rounds = args
            .rounds
            .unwrap_or(if args.quick { 8 } else { 40 })
            .max(1);
        let block = args
            .block
            .unwrap_or(if args.quick { 1000 } else { 5000 })
            .max(10);
        let links = Links::new([&paths[0], &paths[1]])?;
        Ok(Setup {
            pinning,
            paths,
            dbs,
            links,
            rounds,
            block,
        })
    }
}

/// Runs `latency`.
pub fn run(args: &LatencyArgs) -> Result<()> {
    let setup = Setup::new(args)?;
    let waits = match args.wait {
        Some(w) => vec![w],
        None => vec![Wait::Spin, Wait::Events],
    };
    let mut modes = Vec::new();
    for wait in waits {
        modes.push((wait, measure::mode(wait, &setup)?));
    }
    let stem = args
        .out
        .clone()
        .unwrap_or_else(|| setup::cache_dir().join("latency"));
    report::report(args, &setup, &modes, &stem)
}
