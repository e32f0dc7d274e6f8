//! The `refine` command: refinement, standalone, with a progress bar; by a
//! persistent external simulator (`--simulator`); or one step at a time for any simulator or a
//! cluster (`--ask`, `--tell`).

use anyhow::{bail, Result};
use latticedb::db::Database;
use latticedb::refine::RefineParams;
use latticedb::subtask::analytic::Costly;
use latticedb::subtask::{self, Subtask};
use serde_json::json;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::{per_coordinate, print_report};

#[derive(clap::Args)]
pub(crate) struct RefineArgs {
    /// The database file; replaced atomically after every step.
    pub(crate) file: PathBuf,
    /// Write the next step's points (physical units, JSON lines) to `--out` instead of
    /// simulating them; tell their outcomes back with `--tell`. Prints what was asked.
    #[arg(long, requires = "out", conflicts_with_all = ["tell", "simulator"])]
    pub(crate) ask: bool,
    /// The ask file to write (with `--ask`).
    #[arg(long, requires = "ask")]
    pub(crate) out: Option<PathBuf>,
    /// Apply the outcomes of an asked step (lines {"id", "step", "flags" or "success", "e_y"},
    /// any order) as the next generation. Give the same refinement options as the ask.
    #[arg(long, value_name = "OUTCOMES", conflicts_with = "simulator")]
    pub(crate) tell: Option<PathBuf>,
    /// Simulate with this command (run once with `sh -c`) speaking the JSON-lines simulator
    /// protocol on its standard input and output (docs/cluster.md), instead of a built-in
    /// subtask.
    #[arg(long, value_name = "CMD")]
    pub(crate) simulator: Option<String>,
    /// Seconds the `--simulator` may take to answer one request before it counts as hung (it
    /// and everything it started are then ended, and the command fails).
    #[arg(long, value_name = "SECONDS", default_value = "300", value_parser = super::positive_seconds)]
    pub(crate) simulator_timeout: std::time::Duration,
    /// Refinement simulations the file may record in total (reruns continue towards it).
    #[arg(long, default_value_t = 10_000)]
    pub(crate) max_simulations: usize,
    /// Target tolerance on success radii, scaled lattice units (default: epsilon / 2).
    #[arg(long, allow_negative_numbers = true)]
    pub(crate) tolerance: Option<f64>,
    /// New directions per round as a fraction of the current count.
    #[arg(long, default_value_t = 0.25, allow_negative_numbers = true)]
    pub(crate) growth: f64,
    /// At most this many rounds.
    #[arg(long, default_value_t = 1000)]
    pub(crate) max_rounds: usize,
    /// Simulation threads (default: all cores).
    #[arg(long)]
    pub(crate) threads: Option<usize>,
    /// Make every simulation take at least this long (emulates a physics engine's cost with
    /// an analytic subtask, for demonstrations and tests).
    #[arg(long, default_value_t = 0)]
    pub(crate) emulated_cost_ms: u64,
    /// The error density the database will serve, if known: standard deviations of a
    /// zero-mean Gaussian, physical units (metres, radians), one value or one per error
    /// coordinate. Cells are then split where misclassified probability mass is largest.
    #[arg(long, value_delimiter = ',', allow_negative_numbers = true)]
    pub(crate) sigma: Vec<f64>,
    /// Do not draw a progress bar.
    #[arg(long)]
    pub(crate) quiet: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn refine_command(args: &RefineArgs) -> Result<()> {
    use latticedb::refine::refine_file;
    let database = Database::open(&args.file)?;
    let meta = database.metadata().clone();
    if !(args.growth.is_finite() && args.growth > 0.0) {
        bail!("--growth must be a positive fraction");
    }
    if let Some(t) = args.tolerance {
        if !(t.is_finite() && t > 0.0) {
            bail!("--tolerance must be a positive radius in lattice units");
        }
    }
    let params = RefineParams {
        max_simulations: args.max_simulations,
        tolerance: args.tolerance,
        growth: args.growth,
        max_rounds: args.max_rounds,
        sigma: per_coordinate(&args.sigma, meta.error_axes.len())?,
    };
    if args.ask {
        return ask_command(args, &database, &params);
    }
    if let Some(outcomes) = &args.tell {
        return tell_command(args, &database, &params, outcomes);
    }
    // refine_file reads the file itself, step by step.
    drop(database);
    let task = refine_subtask(args, &meta)?;
    let already = meta.refinement.as_ref().map(|r| r.simulations).unwrap_or(0);
    let bar = latticedb::progress::Progress::new(
        "refine",
        "simulations",
        args.max_simulations as u64,
        already,
        !args.quiet,
    );
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()?;
    let started = Instant::now();
    let mut on_round = |round: &latticedb::db::RefinementRound, next: &latticedb::db::Contents| {
        bar.message(format!(
            "round {}: {} directions, generation {}",
            round.round,
            next.cells.as_ref().direction_count(),
            next.metadata.generation
        ));
    };
    let on_simulation = || bar.inc(1);
    let summary = pool.install(|| {
        refine_file(
            &args.file,
            task.as_ref(),
            &params,
            &mut on_round,
            &on_simulation,
        )
    })?;
    bar.finish();
    let out = json!({
        "file": args.file.display().to_string(),
        "rounds": summary.rounds,
        "stopped": summary.stopped,
        "refinement_simulations": summary.total_refinement_simulations,
        "directions": summary.directions,
        "elapsed_s": started.elapsed().as_secs_f64(),
    });
    print_report(&out, args.json)
}

/// `refine --ask`: the next step's points to `--out`.
fn ask_command(args: &RefineArgs, database: &Database, params: &RefineParams) -> Result<()> {
    use latticedb::external::{self, Asked};
    let generation = database.generation();
    let out = args.out.as_ref().expect("clap requires --out");
    let report = match external::ask(database, params, out)? {
        Asked::Step { id, points } => json!({
            "status": "asked", "step": id, "points": points,
            "out": out.display().to_string(), "generation": generation,
        }),
        Asked::Converged => json!({"status": "converged", "generation": generation}),
        Asked::BudgetSpent => json!({"status": "budget spent", "generation": generation}),
    };
    print_report(&report, args.json)
}

/// `refine --tell`: the outcomes in `outcomes` landed as the next generation.
fn tell_command(
    args: &RefineArgs,
    database: &Database,
    params: &RefineParams,
    outcomes: &std::path::Path,
) -> Result<()> {
    use latticedb::external::{self, Told};
    let report = match external::tell(database, params, outcomes)? {
        Told::Applied {
            generation,
            outcomes,
            missing,
            round_finished,
        } => json!({
            "status": "applied", "generation": generation, "outcomes": outcomes,
            "missing": missing, "round_finished": round_finished,
        }),
        Told::AlreadyApplied { generation } => {
            json!({"status": "already applied, nothing changed", "generation": generation})
        }
    };
    print_report(&report, args.json)
}

/// What simulates the refinement: `--simulator`, or the built-in subtask the file records,
/// slowed to `--emulated-cost-ms` per simulation if asked.
fn refine_subtask(args: &RefineArgs, meta: &latticedb::db::Metadata) -> Result<Box<dyn Subtask>> {
    use latticedb::external::ExternalSimulator;
    let task: Box<dyn Subtask> = match &args.simulator {
        Some(command) => Box::new(ExternalSimulator::start_with_timeout(
            command,
            meta,
            args.simulator_timeout,
        )?),
        None => subtask::builtin_for(&meta.subtask, &meta.subtask_parameters).map_err(|e| {
            anyhow::anyhow!(
                "{e}: the database's subtask {:?} is not built into latticedb; refine it with \
                 --simulator 'CMD' (a simulator speaking the JSON-lines protocol) or step by \
                 step with --ask and --tell",
                meta.subtask
            )
        })?,
    };
    Ok(if args.emulated_cost_ms == 0 {
        task
    } else {
        Box::new(Costly::new(
            task,
            Duration::from_millis(args.emulated_cost_ms),
        ))
    })
}
