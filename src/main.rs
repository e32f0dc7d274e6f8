//! The `latticedb` command line: a thin layer over the library. Each command's arguments and
//! body live in `cli/`, one module per command family.

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// mimalloc, not the system allocator: the daemon's threads free what others allocated (a
/// batch's request is freed on a pool thread), and glibc's `free` then takes the allocating
/// thread's arena lock; a low-priority pool thread preempted while holding it would hold up
/// the prediction thread's next allocation, whatever its priority. mimalloc frees across
/// threads without a lock.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

mod cli;
use cli::build::{build_command, BuildArgs};
use cli::lattice::{lattice_command, LatticeArgs};
use cli::plan::{
    import_command, plan_command, simulate_command, ImportArgs, PlanArgs, SimulateArgs,
};
use cli::probability::{probability_command, ProbabilityArgs};
use cli::query::{info_command, query_command, InfoArgs, QueryArgs};
use cli::refine::{refine_command, RefineArgs};
use cli::serve::{ipc_layout_command, serve_command, IpcLayoutArgs, ServeArgs};
use cli::upgrade::{upgrade_command, UpgradeArgs};
use cli::validate::{plot_curves_command, validate_command, PlotCurvesArgs, ValidateArgs};

#[derive(Parser)]
#[command(
    name = "latticedb",
    version,
    about = "Reusable simulated robot subtask executions on a hyperspherical lattice"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Build a lattice of error directions and its cells, and report their size and coverage.
    Lattice(LatticeArgs),
    /// Simulate a subtask on a lattice and write the outcome database (.ldb).
    Build(BuildArgs),
    /// Describe a database file.
    Info(InfoArgs),
    /// Convert database files of an older format version to the current one, in place.
    Upgrade(UpgradeArgs),
    /// Predict the outcome of one input error from a database file.
    Query(QueryArgs),
    /// Success probability for an error density (paper eq. 5).
    Probability(ProbabilityArgs),
    /// Write the sample points of a lattice and radial schedule (JSON lines), for outcomes
    /// measured elsewhere (a laboratory, another simulator, a cluster).
    Plan(PlanArgs),
    /// Simulate the samples of a plan with a built-in subtask, optionally one shard of them,
    /// writing outcome lines for `import`.
    Simulate(SimulateArgs),
    /// Build a database from a plan and a JSON-lines file of outcomes for its samples.
    Import(ImportArgs),
    /// Serve databases to co-located processes over iceoryx2 shared memory (the main job).
    Serve(ServeArgs),
    /// Print the wire layout of every IPC type (sizes, alignments, field offsets).
    IpcLayout(IpcLayoutArgs),
    /// Validate a database against real simulations of random perturbations (paper section 7):
    /// confusion matrices, histogram of boundary distances, pictures.
    Validate(ValidateArgs),
    /// Refine a database with more simulations where they change answers most (boundary
    /// bisection, cell splitting, filling), writing each round as a new generation atomically.
    Refine(RefineArgs),
    /// Draw line charts (PNG and SVG) from a CSV of `series,x,y` rows, e.g. accuracy against
    /// simulations spent (docs/refine.sh uses it).
    PlotCurves(PlotCurvesArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Lattice(args) => lattice_command(&args),
        Command::Build(args) => build_command(&args),
        Command::Info(args) => info_command(&args),
        Command::Upgrade(args) => upgrade_command(&args),
        Command::Query(args) => query_command(&args),
        Command::Probability(args) => probability_command(&args),
        Command::Plan(args) => plan_command(&args),
        Command::Simulate(args) => simulate_command(&args),
        Command::Import(args) => import_command(&args),
        Command::Validate(args) => validate_command(&args),
        Command::Refine(args) => refine_command(&args),
        Command::PlotCurves(args) => plot_curves_command(&args),
        Command::Serve(args) => serve_command(&args),
        Command::IpcLayout(args) => ipc_layout_command(&args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        // The reader of our output went away (`latticedb query ... | head -1`): done.
        Err(e)
            if e.chain().any(|c| {
                c.downcast_ref::<std::io::Error>()
                    .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
            }) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
