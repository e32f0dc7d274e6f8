//! `latticedb-bench`: latency and throughput of the latticedb daemon, each figure measured side
//! by side with what it is compared to (the bare iceoryx2 floor, a Unix-socket alternative, the
//! in-process call), because a shared 2-core VM's absolute timings drift from run to run.
//!
//! ```sh
//! cargo run --release -p latticedb-bench -- latency --quick
//! cargo run --release -p latticedb-bench -- throughput --quick --json
//! cargo run --release -p latticedb-bench -- memory
//! ```
//!
//! The servers it measures are child processes running this same binary with hidden
//! subcommands (`serve-daemon`, `serve-floor`, `serve-uds`).

/// The allocator of the `latticedb` binary (see its `main.rs`): the bench's daemon and its
/// clients allocate as the real ones do.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod c_client;
mod fingerprint;
mod floor;
mod isolation;
mod latency;
mod memory;
mod refining;
mod report;
mod setup;
mod swap;
mod throughput;
mod uds;

use std::path::PathBuf;
use std::time::Duration;

use anyhow::Result;
use clap::{Parser, Subcommand, ValueEnum};

/// How servers (and the floor's client) wait.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Wait {
    /// Busy polling.
    Spin,
    /// Event wake-ups (doorbell, waitset; blocking sockets).
    Events,
}

impl Wait {
    /// The name used on the command line and in the JSON.
    pub fn name(self) -> &'static str {
        match self {
            Wait::Spin => "spin",
            Wait::Events => "events",
        }
    }
}

#[derive(Parser)]
#[command(name = "latticedb-bench", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Predict round-trip latency: daemon vs iceoryx2 floor vs Unix socket vs in-process.
    Latency(latency::LatencyArgs),
    /// Batch predict, success probability, concurrent clients and database build rates.
    Throughput(throughput::ThroughputArgs),
    /// Predict latency while the daemon refines its database (serve --refine) vs idle.
    Refining(refining::RefiningArgs),
    /// A gauge of the host: load latency by working-set size (pointer chase).
    Memory(memory::MemoryArgs),
    /// Predictions at 1 kHz beside loops of batches and of probabilities, against idle.
    Isolation(isolation::IsolationArgs),
    /// A hash of every answer on each database, to show a change keeps the same bits.
    Fingerprint(fingerprint::FingerprintArgs),
    /// How soon a local client predicts on a new generation, and its latency meanwhile.
    Swap(swap::SwapArgs),
    /// (internal) The daemon, pinned, serving FILES.
    #[command(hide = true)]
    ServeDaemon {
        #[arg(long, value_enum)]
        wait: Wait,
        /// Refine the files in the background (one low-priority thread).
        #[arg(long)]
        refine: bool,
        #[arg(long)]
        pin: Option<usize>,
        /// `serve --realtime-priority`.
        #[arg(long)]
        realtime_priority: Option<u8>,
        files: Vec<PathBuf>,
    },
    /// (internal) The bare iceoryx2 floor server.
    #[command(hide = true)]
    ServeFloor {
        #[arg(long, value_enum)]
        wait: Wait,
        #[arg(long)]
        pin: Option<usize>,
        #[arg(long)]
        name: String,
    },
    /// (internal) The Unix-socket server.
    #[command(hide = true)]
    ServeUds {
        #[arg(long, value_enum)]
        wait: Wait,
        #[arg(long)]
        pin: Option<usize>,
        #[arg(long)]
        socket: PathBuf,
        files: Vec<PathBuf>,
    },
}

fn pin(core: Option<usize>) {
    if let Some(core) = core {
        setup::pin(core);
    }
}

fn main() {
    if let Err(e) = run(Cli::parse()) {
        eprintln!("latticedb-bench: {e:#}");
        std::process::exit(1);
    }
}

fn run(cli: Cli) -> Result<()> {
    iceoryx2::prelude::set_log_level_from_env_or(iceoryx2::prelude::LogLevel::Error);
    match cli.command {
        Command::Latency(args) => latency::run(&args),
        Command::Throughput(args) => throughput::run(&args),
        Command::Refining(args) => refining::run(&args),
        Command::Memory(args) => memory::run(&args),
        Command::Fingerprint(args) => fingerprint::run(&args),
        Command::Isolation(args) => isolation::run(&args),
        Command::Swap(args) => swap::run(&args),
        Command::ServeDaemon {
            wait,
            refine,
            pin: core,
            realtime_priority,
            files,
        } => {
            pin(core);
            let config = latticedb::daemon::DaemonConfig {
                files,
                wait: match wait {
                    Wait::Spin => latticedb::daemon::WaitMode::Spin,
                    Wait::Events => latticedb::daemon::WaitMode::Events,
                },
                limits: latticedb::daemon::Limits::default(),
                watch_interval: Duration::from_secs(1),
                realtime_priority,
                refine: refine.then(|| latticedb::daemon::RefineConfig {
                    threads: 1,
                    params: latticedb::refine::RefineParams {
                        max_simulations: 1_000_000,
                        ..Default::default()
                    },
                }),
            };
            latticedb::daemon::serve(&config, setup::stop_flag()?)?;
            Ok(())
        }
        Command::ServeFloor {
            wait,
            pin: core,
            name,
        } => {
            pin(core);
            floor::serve(&name, wait, &*setup::stop_flag()?)
        }
        Command::ServeUds {
            wait,
            pin: core,
            socket,
            files,
        } => {
            pin(core);
            uds::serve(&socket, &files, wait, setup::stop_flag()?)
        }
    }
}
