//! The `latticedb` command line: a thin layer over the library.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::json;

use latticedb::build::{build_file, RadialSchedule};
use latticedb::cells::Cells;
use latticedb::criterion::{Criterion, SuccessTable};
use latticedb::daemon::{self, DaemonConfig, Limits, WaitMode};
use latticedb::db::{self, Database};
use latticedb::integrate::{integrate, Density, Estimator, Gaussian, IntegrationParams, Verdict};
use latticedb::lattice::{self, DirectionSet};
use latticedb::plan::{OutcomeLine, Plan};
use latticedb::plot;
use latticedb::predict::{Predictor, Status};
use latticedb::subtask::analytic::Costly;
use latticedb::subtask::{self, ErrorAxis, OutputAxis, Subtask, Unit};
use latticedb::validate::{validate, ValidateParams};
use rayon::prelude::*;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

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

#[derive(clap::Args)]
struct PlotCurvesArgs {
    /// CSV rows `series,x,y` (a header line and `#` comments are skipped).
    csv: PathBuf,
    /// Output stem: STEM.png and STEM.svg.
    #[arg(long)]
    out: PathBuf,
    /// Chart title.
    #[arg(long, default_value = "")]
    title: String,
    /// X axis label.
    #[arg(long, default_value = "x")]
    x_label: String,
    /// Y axis label.
    #[arg(long, default_value = "y")]
    y_label: String,
}

#[derive(clap::Args)]
struct RefineArgs {
    /// The database file (built from a built-in subtask); replaced after every round.
    file: PathBuf,
    /// Refinement simulations the file may record in total (reruns continue towards it).
    #[arg(long, default_value_t = 10_000)]
    max_simulations: usize,
    /// Target tolerance on success radii, scaled lattice units (default: epsilon / 2).
    #[arg(long)]
    tolerance: Option<f64>,
    /// New directions per round as a fraction of the current count.
    #[arg(long, default_value_t = 0.25)]
    growth: f64,
    /// At most this many rounds.
    #[arg(long, default_value_t = 1000)]
    max_rounds: usize,
    /// Simulation threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    /// Make every simulation take at least this long (emulates a physics engine's cost with
    /// an analytic subtask, for demonstrations and tests).
    #[arg(long, default_value_t = 0)]
    emulated_cost_ms: u64,
    /// The error density the database will serve, if known: standard deviations of a
    /// zero-mean Gaussian, physical units (metres, radians), one value or one per error
    /// coordinate. Cells are then split where misclassified probability mass is largest.
    #[arg(long, value_delimiter = ',')]
    sigma: Vec<f64>,
    /// Do not draw a progress bar.
    #[arg(long)]
    quiet: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct ServeArgs {
    /// Database files or directories of them (default: the shipped databases in data/).
    files: Vec<PathBuf>,
    /// How to wait for requests.
    #[arg(long, value_enum, default_value = "events")]
    wait: WaitArg,
    /// Clients per service.
    #[arg(long, default_value_t = Limits::default().max_clients)]
    max_clients: usize,
    /// Requests a client may have in flight per service.
    #[arg(long, default_value_t = Limits::default().max_active_requests)]
    max_active_requests: usize,
    /// Errors in one batch request.
    #[arg(long, default_value_t = Limits::default().max_batch)]
    max_batch: usize,
    /// Points or directions in one probability request.
    #[arg(long, default_value_t = Limits::default().max_samples)]
    max_samples: usize,
    /// How often the files are checked for replacement, milliseconds.
    #[arg(long, default_value_t = 200)]
    watch_interval_ms: u64,
    /// Refine the served databases in the background with more simulations (low-priority
    /// threads; each round is written to the file and swapped in). Only databases of built-in
    /// subtasks are refined.
    #[arg(long)]
    refine: bool,
    /// Refinement budget per file (simulations recorded in the file in total).
    #[arg(long, default_value_t = 10_000)]
    refine_max_simulations: usize,
    /// Refinement threads.
    #[arg(long, default_value_t = 1)]
    refine_threads: usize,
    /// Refinement tolerance on success radii, lattice units (default: epsilon / 2).
    #[arg(long)]
    refine_tolerance: Option<f64>,
    /// The error density to refine for (as `refine --sigma`: one value for every coordinate,
    /// or one per coordinate; a database of another dimension is then not refined).
    #[arg(long, value_delimiter = ',')]
    refine_sigma: Vec<f64>,
}

#[derive(Clone, Copy, ValueEnum)]
enum WaitArg {
    /// Sleep until a client rings (near-zero idle CPU).
    Events,
    /// Busy polling of predict requests (lowest latency; keeps one core busy).
    Spin,
}

#[derive(clap::Args)]
struct IpcLayoutArgs {
    /// Print JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct ValidateArgs {
    /// The database file (built from a built-in subtask).
    file: PathBuf,
    /// Number of perturbations to simulate.
    #[arg(long, default_value_t = 4000)]
    perturbations: usize,
    /// Standard deviation of the zero-mean normal perturbations, in the error coordinates'
    /// physical units (metres, radians): one value for all or one per coordinate, e.g.
    /// 0.05,0.05,0.05,1,1,1. Default: half the sampled radius D along every coordinate.
    #[arg(long, value_delimiter = ',')]
    sigma: Vec<f64>,
    /// Seed of the perturbations.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Directory for report.json and the pictures (default: validation-NAME next to FILE).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Reuse (or write) the simulated ground truth of these perturbations in this file, to
    /// compare several databases of one subtask without simulating again.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Another database of the same 2D subtask whose estimated region is drawn too (the
    /// paper compares 6 and 12 directions in one picture).
    #[arg(long)]
    overlay: Option<PathBuf>,
    /// Do not draw a progress bar.
    #[arg(long)]
    quiet: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct ProbabilityArgs {
    /// The database file, or the name of a database served by `latticedb serve`.
    file: PathBuf,
    /// Mean of a Gaussian error density, comma-separated, physical units (default: zero).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    mean: Vec<f64>,
    /// Full covariance of the Gaussian, K x K row-major, comma-separated, physical units squared.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        conflicts_with = "sigma"
    )]
    cov: Vec<f64>,
    /// Standard deviations of an axis-aligned Gaussian, comma-separated, physical units.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    sigma: Vec<f64>,
    /// Lower corner of a uniform box density (with --box-upper) instead of a Gaussian.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        requires = "box_upper"
    )]
    box_lower: Vec<f64>,
    /// Upper corner of a uniform box density.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        requires = "box_lower"
    )]
    box_upper: Vec<f64>,
    /// Measured error samples instead of a density: a text file with one error per line
    /// (comma- or space-separated, physical units).
    #[arg(long, value_name = "FILE")]
    empirical: Option<PathBuf>,
    /// A success criterion over the stored outcomes, as JSON or @FILE, e.g.
    /// '{"bounds": {"box": {"lower": [-0.1, -0.1], "upper": [0.1, 0.1]}}}'
    /// (default: the criterion recorded at build time).
    #[arg(long)]
    criterion: Option<String>,
    /// Estimator.
    #[arg(long, value_enum, default_value = "qmc")]
    estimator: EstimatorArg,
    /// Which verdict counts as success.
    #[arg(long, value_enum, default_value = "interpolated")]
    verdict: VerdictArg,
    /// Points (qmc) or directions (directional).
    #[arg(long)]
    samples: Option<usize>,
    /// Seed of the scrambling.
    #[arg(long, default_value_t = 0)]
    seed: u32,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum EstimatorArg {
    /// Scrambled Sobol quasi-Monte Carlo through the interpolant.
    Qmc,
    /// Whitened directions with exact radial chi-square mass (Gaussians only).
    Directional,
}

#[derive(Clone, Copy, ValueEnum)]
enum VerdictArg {
    /// Thresholded interpolated success indicator.
    Interpolated,
    /// The paper's conservative polyhedral verdict.
    Conservative,
}

#[derive(clap::Args)]
struct PlanArgs {
    #[command(flatten)]
    lattice: LatticeChoice,
    /// Radial step between samples, in scaled lattice units.
    #[arg(long)]
    epsilon: f64,
    /// Maximal sampled radius D, in scaled lattice units.
    #[arg(long)]
    max_radius: f64,
    /// Take name and error axes from a built-in subtask (then `simulate` can run the plan).
    #[arg(long, value_enum, conflicts_with = "axes")]
    subtask: Option<SubtaskArg>,
    /// Error axes as name:unit:scale, comma-separated (units m, rad, N, 1; scale = physical
    /// amount per lattice unit), e.g. x:m:0.01,y:m:0.01,yaw:rad:0.3.
    #[arg(long, value_delimiter = ',')]
    axes: Vec<String>,
    /// Name recorded as the subtask of the imported database.
    #[arg(long, default_value = "external")]
    name: String,
    /// The plan file to write.
    #[arg(long)]
    out: PathBuf,
}

#[derive(clap::Args)]
struct SimulateArgs {
    /// The plan file.
    #[arg(long)]
    plan: PathBuf,
    /// The built-in subtask the plan was made for.
    #[arg(long, value_enum)]
    subtask: SubtaskArg,
    /// Only samples with id % N == I, given as I/N (for job arrays).
    #[arg(long, value_name = "I/N")]
    shard: Option<String>,
    /// Outcome file to write (default: standard output).
    #[arg(long)]
    out: Option<PathBuf>,
}

#[derive(clap::Args)]
struct ImportArgs {
    /// The plan file the outcomes were computed for.
    #[arg(long)]
    plan: PathBuf,
    /// Outcome lines: {"id": .., "flags": .. | "success": .., "e_y": [..]}.
    #[arg(long)]
    outcomes: PathBuf,
    /// Output axes as name:unit, comma-separated (default y1..yM, dimensionless).
    #[arg(long, value_delimiter = ',')]
    outputs: Vec<String>,
    /// The database file to write (atomically).
    #[arg(long)]
    out: PathBuf,
}

#[derive(Clone, Copy, ValueEnum)]
enum SubtaskArg {
    /// Grasping the part from its fixture with a two-finger gripper (Rapier; 2D, 3D or 6D).
    Grasp,
    /// Placing the part on a compliant fixture (Rapier; 2D, 3D or 6D).
    Place,
    /// Analytic non-convex star-shaped region (unitless axes).
    Star,
    /// Analytic convex ellipsoid (unitless axes).
    Ellipsoid,
}

impl SubtaskArg {
    fn kind(self) -> &'static str {
        match self {
            SubtaskArg::Grasp => "grasp",
            SubtaskArg::Place => "place",
            SubtaskArg::Star => "star",
            SubtaskArg::Ellipsoid => "ellipsoid",
        }
    }
}

#[derive(clap::Args)]
struct BuildArgs {
    /// The subtask to simulate.
    #[arg(long, value_enum)]
    subtask: SubtaskArg,
    #[command(flatten)]
    lattice: LatticeChoice,
    /// Radial step between samples, in scaled lattice units.
    #[arg(long)]
    epsilon: f64,
    /// Maximal sampled radius D, in scaled lattice units.
    #[arg(long)]
    max_radius: f64,
    /// Output file (written atomically). Finished samples go to OUT.ckpt as they complete; if
    /// the build is interrupted, rerunning the same command continues from there.
    #[arg(long)]
    out: PathBuf,
    /// Spend this many milliseconds per simulation (analytic subtasks answer instantly; this
    /// emulates a physics engine's pace to try out progress, resume and refinement).
    #[arg(long, value_name = "MS", default_value_t = 0)]
    emulated_cost_ms: u64,
    /// Do not draw a progress bar.
    #[arg(long)]
    quiet: bool,
}

#[derive(clap::Args)]
struct InfoArgs {
    /// The database file.
    file: PathBuf,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args)]
struct QueryArgs {
    /// The database file, or the name of a database served by `latticedb serve` (a file stem).
    file: PathBuf,
    /// The input error, comma-separated, in the database's physical units (one per axis).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    error: Vec<f64>,
    /// Judge by this success criterion (JSON or @FILE; see `probability --help`).
    #[arg(long)]
    criterion: Option<String>,
    /// For a served database: ask this many times and report round-trip latency percentiles
    /// (a first look; `bench/` measures systematically).
    #[arg(long, default_value_t = 1)]
    repeat: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
enum FamilyArg {
    /// The paper's Lovisolo-da Silva construction (any dimension).
    Lovisolo,
    /// Equally spaced angles (2 dimensions).
    Circle,
    /// The icosahedron and its geodesic subdivisions (3 dimensions).
    Geodesic,
}

#[derive(clap::Args)]
struct LatticeArgs {
    #[command(flatten)]
    lattice: LatticeChoice,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

/// With no size given, the paper's lattices: delta 0.8 for lovisolo (98 directions in 6D),
/// 12 directions for circle, 42 for geodesic.
#[derive(clap::Args)]
#[command(group(clap::ArgGroup::new("size").args(["delta", "count"])))]
struct LatticeChoice {
    /// Error dimension K (2 to 8); 6 is a full pose error.
    #[arg(long, default_value_t = 6)]
    dims: usize,
    /// Angular spacing between neighbouring directions, in radians.
    #[arg(long)]
    delta: Option<f64>,
    /// Number of directions wanted (the nearest the family can make, for lovisolo).
    #[arg(long)]
    count: Option<usize>,
    /// Construction to use.
    #[arg(long, value_enum, default_value = "lovisolo")]
    family: FamilyArg,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Lattice(args) => lattice_command(&args),
        Command::Build(args) => build_command(&args),
        Command::Info(args) => info_command(&args),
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
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn make_directions(args: &LatticeChoice) -> Result<DirectionSet> {
    let set = match (args.family, args.delta, args.count) {
        (FamilyArg::Lovisolo, Some(delta), _) => lattice::lovisolo(args.dims, delta)?,
        (FamilyArg::Lovisolo, None, Some(count)) => lattice::lovisolo_with_count(args.dims, count)?,
        (FamilyArg::Lovisolo, None, None) => lattice::lovisolo(args.dims, 0.8)?,
        (FamilyArg::Circle, delta, count) => {
            let n = match (delta, count) {
                (_, Some(n)) => n,
                (Some(delta), None) => {
                    if !(delta.is_finite() && delta > 0.0) {
                        bail!("--delta must be a positive angle in radians");
                    }
                    (2.0 * std::f64::consts::PI / delta).round() as usize
                }
                (None, None) => 12,
            };
            lattice::build(args.dims, lattice::Family::Circle { n })?
        }
        (FamilyArg::Geodesic, None, count) => {
            let subdivisions = lattice::geodesic_subdivisions_for(count.unwrap_or(42))?;
            lattice::build(args.dims, lattice::Family::Geodesic { subdivisions })?
        }
        (FamilyArg::Geodesic, Some(_), _) => {
            bail!("the geodesic family is chosen by --count (12, 42, 162, 642, ...), not --delta")
        }
    };
    Ok(set)
}

fn lattice_command(args: &LatticeArgs) -> Result<()> {
    let t0 = Instant::now();
    let set = make_directions(&args.lattice)?;
    let lattice_s = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let cells = Cells::build(&set).context("triangulating the directions")?;
    let cells_s = t1.elapsed().as_secs_f64();
    let covering = cells.covering_radius_rad();
    let min_angle = set.min_neighbour_angle_rad();
    let family = serde_json::to_value(set.family())?;
    if args.json {
        let out = json!({
            "dims": set.dims(),
            "family": family,
            "directions": set.len(),
            "cells": cells.len(),
            "covering_radius": covering,
            "min_neighbour_angle": min_angle,
            "hull_jitter": cells.jitter(),
            "build_seconds": { "lattice": lattice_s, "cells": cells_s },
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        println!("dimensions            {}", set.dims());
        println!("family                {}", family);
        println!("directions            {}", set.len());
        println!("cells                 {}", cells.len());
        println!(
            "covering radius       {:.4} rad ({:.2} deg)",
            covering,
            covering.to_degrees()
        );
        println!("hull jitter           {:e}", cells.jitter());
        println!(
            "min neighbour angle   {:.4} rad ({:.2} deg)",
            min_angle,
            min_angle.to_degrees()
        );
        println!(
            "build time            {:.3} s (lattice {:.3} s, cells {:.3} s)",
            lattice_s + cells_s,
            lattice_s,
            cells_s
        );
    }
    Ok(())
}

fn build_command(args: &BuildArgs) -> Result<()> {
    let set = make_directions(&args.lattice)?;
    let dims = args.lattice.dims;
    let cost = Duration::from_millis(args.emulated_cost_ms);
    let subtask = make_subtask(args.subtask, dims, cost)?;
    let schedule = RadialSchedule {
        epsilon: args.epsilon,
        max_radius: args.max_radius,
    };
    let started = Instant::now();
    let contents = build_file(subtask.as_ref(), &set, schedule, &args.out, !args.quiet)?;
    eprintln!(
        "wrote {}: {} samples on {} directions in {:.2} s",
        args.out.display(),
        contents.metadata.samples,
        set.len(),
        started.elapsed().as_secs_f64()
    );
    Ok(())
}

fn make_subtask(kind: SubtaskArg, dims: usize, cost: Duration) -> Result<Box<dyn Subtask>> {
    let task = subtask::builtin(kind.kind(), dims)?;
    Ok(if cost.is_zero() {
        task
    } else {
        Box::new(Costly::new(task, cost))
    })
}

fn parse_unit(text: &str) -> Result<Unit> {
    Ok(match text {
        "m" | "metre" | "meter" => Unit::Metre,
        "rad" | "radian" => Unit::Radian,
        "N" | "newton" => Unit::Newton,
        "1" | "" | "dimensionless" => Unit::Dimensionless,
        other => bail!("unknown unit {other:?} (use m, rad, N or 1)"),
    })
}

fn parse_error_axis(text: &str) -> Result<ErrorAxis> {
    let parts: Vec<&str> = text.split(':').collect();
    let [name, unit, scale] = parts[..] else {
        bail!("error axis {text:?} is not name:unit:scale");
    };
    let scale: f64 = scale
        .parse()
        .with_context(|| format!("scale of axis {name:?}"))?;
    if !(scale.is_finite() && scale > 0.0) {
        bail!("scale of axis {name:?} must be a positive number");
    }
    Ok(ErrorAxis::new(name, parse_unit(unit)?, scale))
}

fn parse_output_axis(text: &str) -> Result<OutputAxis> {
    match text.split_once(':') {
        Some((name, unit)) => Ok(OutputAxis::new(name, parse_unit(unit)?)),
        None => Ok(OutputAxis::new(text, Unit::Dimensionless)),
    }
}

fn parse_criterion(text: &str) -> Result<Criterion> {
    let json = match text.strip_prefix('@') {
        Some(path) => std::fs::read_to_string(path)
            .with_context(|| format!("reading the criterion file {path}"))?,
        None => text.to_string(),
    };
    Ok(Criterion::from_json(&json)?)
}

fn read_rows(path: &Path, dims: usize) -> Result<Vec<f64>> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut values = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let row: Vec<f64> = line
            .split(|c: char| c == ',' || c.is_whitespace())
            .filter(|t| !t.is_empty())
            .map(|t| t.parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{} line {}: not a row of numbers", path.display(), n + 1))?;
        if row.len() != dims {
            bail!(
                "{} line {}: {} values, the database has {dims} error coordinates",
                path.display(),
                n + 1,
                row.len()
            );
        }
        values.extend(row);
    }
    Ok(values)
}

/// The wire form of a library criterion (box or ellipsoid bounds, or flags only).
fn criterion_to_wire(c: &Criterion) -> Result<latticedb_ipc_types::Criterion> {
    use latticedb::criterion::OutputBounds;
    use latticedb_ipc_types::MAX_OUTPUTS;
    let mut w = latticedb_ipc_types::Criterion::RECORDED;
    w.required_flags = c.required_flags;
    w.forbidden_flags = c.forbidden_flags;
    let (kind, a, b) = match &c.bounds {
        OutputBounds::None => (1, &[][..], &[][..]),
        OutputBounds::Box { lower, upper } => (2, &lower[..], &upper[..]),
        OutputBounds::Ellipsoid { centre, semi_axes } => (3, &centre[..], &semi_axes[..]),
    };
    if a.len() > MAX_OUTPUTS || b.len() > MAX_OUTPUTS {
        bail!("at most {MAX_OUTPUTS} output bounds fit a request");
    }
    w.kind = kind;
    w.a[..a.len()].copy_from_slice(a);
    w.b[..b.len()].copy_from_slice(b);
    Ok(w)
}

/// `probability NAME`: the same question asked of a daemon.
fn probability_served(name: &str, args: &ProbabilityArgs) -> Result<()> {
    use latticedb_ipc_types as wire;
    let client = latticedb_client::Client::connect_with_timeout(name, Duration::from_secs(15))?;
    let k = client.info()?.dims;
    let verdict = match args.verdict {
        VerdictArg::Interpolated => wire::verdict::INTERPOLATED,
        VerdictArg::Conservative => wire::verdict::CONSERVATIVE,
    };
    let criterion = match &args.criterion {
        Some(text) => criterion_to_wire(&parse_criterion(text)?)?,
        None => wire::Criterion::RECORDED,
    };
    let started = Instant::now();
    if let Some(path) = &args.empirical {
        let samples = read_rows(path, k)?;
        let started = Instant::now();
        let r = client.success_probability_empirical(&samples, verdict, &criterion)?;
        return print_probability_served(&r, started, args.json);
    }
    let mean = if args.mean.is_empty() {
        vec![0.0; k]
    } else {
        args.mean.clone()
    };
    let mut request = if !args.box_lower.is_empty() {
        let mut r = latticedb_client::gaussian(&vec![0.0; k], &vec![0.0; k * k], 1)?;
        r.density = wire::density::UNIFORM_BOX;
        if args.box_lower.len() != k || args.box_upper.len() != k {
            bail!("the box needs {k} lower and {k} upper values");
        }
        r.lower[..k].copy_from_slice(&args.box_lower);
        r.upper[..k].copy_from_slice(&args.box_upper);
        r
    } else {
        let cov = match (args.cov.is_empty(), args.sigma.is_empty()) {
            (false, _) => args.cov.clone(),
            (true, false) => {
                if args.sigma.len() != mean.len() {
                    bail!(
                        "{} standard deviations for a {}-dimensional mean",
                        args.sigma.len(),
                        mean.len()
                    );
                }
                let n = mean.len();
                (0..n * n)
                    .map(|ij| {
                        if ij / n == ij % n {
                            args.sigma[ij / n].powi(2)
                        } else {
                            0.0
                        }
                    })
                    .collect()
            }
            (true, true) => bail!(
                "give an error density: --sigma or --cov (with --mean), or --box-lower/--box-upper"
            ),
        };
        latticedb_client::gaussian(&mean, &cov, 1)?
    };
    request.estimator = match args.estimator {
        EstimatorArg::Qmc => wire::estimator::QUASI_MONTE_CARLO,
        EstimatorArg::Directional => wire::estimator::DIRECTIONAL,
    };
    request.verdict = verdict;
    request.seed = args.seed;
    request.samples = args.samples.unwrap_or(match args.estimator {
        EstimatorArg::Qmc => 1 << 18,
        EstimatorArg::Directional => 1 << 12,
    }) as u64;
    request.criterion = criterion;
    let r = client.success_probability(&request)?;
    print_probability_served(&r, started, args.json)
}

fn print_probability_served(
    r: &latticedb_client::Probability,
    started: Instant,
    as_json: bool,
) -> Result<()> {
    let out = json!({
        "probability": r.probability,
        "standard_error": r.standard_error,
        "mass_beyond": r.mass_beyond,
        "samples": r.samples,
        "generation": r.generation,
        "elapsed_s": started.elapsed().as_secs_f64(),
        "served_by": "daemon",
    });
    print_report(&out, as_json)
}

fn probability_command(args: &ProbabilityArgs) -> Result<()> {
    if is_database_name(&args.file) {
        return probability_served(&args.file.to_string_lossy(), args);
    }
    let database = Database::open(&args.file)?;
    let k = database.dims();
    let base = Predictor::new(&database);
    let table;
    let predictor = match &args.criterion {
        Some(text) => {
            let criterion = parse_criterion(text)?;
            table = SuccessTable::for_database(&criterion, &database)?;
            base.with_criterion(&table)?
        }
        None => base,
    };
    let density = if let Some(path) = &args.empirical {
        Density::Empirical {
            dims: k,
            samples: read_rows(path, k)?,
        }
    } else if !args.box_lower.is_empty() {
        Density::UniformBox {
            lower: args.box_lower.clone(),
            upper: args.box_upper.clone(),
        }
    } else {
        let mean = if args.mean.is_empty() {
            vec![0.0; k]
        } else {
            args.mean.clone()
        };
        let gaussian = match (args.cov.is_empty(), args.sigma.is_empty()) {
            (false, _) => Gaussian::new(&mean, &args.cov)?,
            (true, false) => Gaussian::diagonal(&mean, &args.sigma)?,
            (true, true) => bail!(
                "give an error density: --sigma or --cov (with --mean), --box-lower/--box-upper, or --empirical"
            ),
        };
        Density::Gaussian(gaussian)
    };
    let estimator = match args.estimator {
        EstimatorArg::Qmc => Estimator::QuasiMonteCarlo,
        EstimatorArg::Directional => Estimator::Directional,
    };
    let params = IntegrationParams {
        samples: args.samples.unwrap_or(match estimator {
            Estimator::QuasiMonteCarlo => 1 << 18,
            Estimator::Directional => 1 << 12,
        }),
        estimator,
        verdict: match args.verdict {
            VerdictArg::Interpolated => Verdict::Interpolated,
            VerdictArg::Conservative => Verdict::Conservative,
        },
        seed: args.seed,
    };
    let started = Instant::now();
    let result = integrate(&predictor, &density, &params)?;
    let out = json!({
        "probability": result.probability,
        "standard_error": result.standard_error,
        "mass_beyond": result.mass_beyond,
        "samples": result.samples,
        "replicates": result.replicates,
        "estimator": result.estimator,
        "verdict": params.verdict,
        "generation": database.generation(),
        "elapsed_s": started.elapsed().as_secs_f64(),
    });
    print_report(&out, args.json)
}

fn plan_command(args: &PlanArgs) -> Result<()> {
    let set = make_directions(&args.lattice)?;
    let schedule = RadialSchedule {
        epsilon: args.epsilon,
        max_radius: args.max_radius,
    };
    let (name, parameters, axes) = match args.subtask {
        Some(kind) => {
            let task = make_subtask(kind, args.lattice.dims, Duration::ZERO)?;
            (
                task.name().to_string(),
                task.parameters(),
                task.error_axes().to_vec(),
            )
        }
        None if args.axes.is_empty() => bail!("give --axes name:unit:scale,... or --subtask"),
        None => (
            args.name.clone(),
            serde_json::Value::Null,
            args.axes
                .iter()
                .map(|a| parse_error_axis(a))
                .collect::<Result<_>>()?,
        ),
    };
    let plan = Plan::new(&name, parameters, axes, &set, schedule)?;
    let tmp = args.out.with_extension("plan.tmp");
    let file =
        std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    plan.write(std::io::BufWriter::new(file))
        .with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &args.out).with_context(|| format!("writing {}", args.out.display()))?;
    eprintln!(
        "wrote {}: {} samples on {} directions",
        args.out.display(),
        plan.header.samples,
        plan.header.directions
    );
    Ok(())
}

fn simulate_command(args: &SimulateArgs) -> Result<()> {
    let plan = Plan::read(&args.plan)?;
    let task = make_subtask(args.subtask, plan.header.error_axes.len(), Duration::ZERO)?;
    if task.name() != plan.header.subtask || task.parameters() != plan.header.subtask_parameters {
        bail!(
            "the plan was made for {:?}, not {:?}",
            plan.header.subtask,
            task.name()
        );
    }
    let (index, count) = match &args.shard {
        None => (0, 1),
        Some(text) => {
            let parsed = text
                .split_once('/')
                .and_then(|(i, n)| Some((i.parse::<u64>().ok()?, n.parse::<u64>().ok()?)));
            match parsed {
                Some((i, n)) if n > 0 && i < n => (i, n),
                _ => bail!("--shard must be I/N with 0 <= I < N, got {text:?}"),
            }
        }
    };
    let ids: Vec<u64> = (0..plan.header.samples)
        .filter(|id| id % count == index)
        .collect();
    let lines: Vec<String> = ids
        .par_iter()
        .map(|&id| {
            let sample = plan.sample(id);
            let outcome = task.simulate(&sample.e_x)?;
            Ok(serde_json::to_string(&OutcomeLine {
                id,
                flags: Some(outcome.flags.0),
                success: None,
                e_y: outcome.output,
            })?)
        })
        .collect::<Result<_>>()?;
    let mut text = lines.join("\n");
    text.push('\n');
    match &args.out {
        Some(path) => db::write_bytes_atomic(path, text.as_bytes())?,
        None => std::io::Write::write_all(&mut std::io::stdout().lock(), text.as_bytes())?,
    }
    Ok(())
}

fn import_command(args: &ImportArgs) -> Result<()> {
    let plan = Plan::read(&args.plan)?;
    let outputs = if args.outputs.is_empty() {
        None
    } else {
        Some(
            args.outputs
                .iter()
                .map(|a| parse_output_axis(a))
                .collect::<Result<Vec<_>>>()?,
        )
    };
    let contents = plan.import(&args.outcomes, outputs)?;
    db::write_atomic(&args.out, &contents)?;
    eprintln!(
        "wrote {}: {} imported samples",
        args.out.display(),
        contents.metadata.samples
    );
    Ok(())
}

fn database_files(args: &[PathBuf]) -> Result<Vec<PathBuf>> {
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

fn serve_command(args: &ServeArgs) -> Result<()> {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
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
        refine: args.refine.then(|| daemon::RefineConfig {
            threads: args.refine_threads.max(1),
            params: latticedb::sampler::RefineParams {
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

fn ipc_layout_command(args: &IpcLayoutArgs) -> Result<()> {
    let layouts: Vec<serde_json::Value> = latticedb_ipc_types::layouts()
        .iter()
        .map(|l| {
            json!({
                "type_name": l.type_name,
                "size": l.size,
                "align": l.align,
                "fields": l.fields.iter().map(|f| json!({"name": f.name, "offset": f.offset, "size": f.size})).collect::<Vec<_>>(),
            })
        })
        .collect();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&json!({
                "layout_version": latticedb_ipc_types::LAYOUT_VERSION,
                "types": layouts
            }))?
        );
    } else {
        for l in latticedb_ipc_types::layouts() {
            println!("{} (size {}, align {})", l.type_name, l.size, l.align);
            for f in &l.fields {
                println!(
                    "  {:<32} offset {:>4}  size {:>4}",
                    f.name, f.offset, f.size
                );
            }
        }
    }
    Ok(())
}

/// A served database name (no path separator, no extension, not an existing file).
fn is_database_name(file: &Path) -> bool {
    !file.exists() && file.extension().is_none() && file.components().count() == 1
}

fn query_served(name: &str, args: &QueryArgs) -> Result<()> {
    if args.criterion.is_some() {
        bail!(
            "--criterion is not supported over IPC for single predictions; give the file instead"
        );
    }
    // Generous: a busy machine (or a daemon still starting) may take seconds to answer first.
    let client = latticedb_client::Client::connect_with_timeout(name, Duration::from_secs(15))?;
    let mut p = client.predict(&args.error)?;
    let mut latency = serde_json::Value::Null;
    if args.repeat > 1 {
        let mut round_trips_ns: Vec<u64> = Vec::with_capacity(args.repeat as usize);
        for _ in 0..args.repeat {
            let started = Instant::now();
            p = client.predict(&args.error)?;
            round_trips_ns.push(started.elapsed().as_nanos() as u64);
        }
        round_trips_ns.sort_unstable();
        let at = |q: f64| {
            let i = ((round_trips_ns.len() - 1) as f64 * q).round() as usize;
            round_trips_ns[i] as f64 / 1000.0
        };
        latency = json!({
            "round_trips": round_trips_ns.len(),
            "p50_us": at(0.5),
            "p99_us": at(0.99),
            "p999_us": at(0.999),
            "max_us": at(1.0),
        });
    }
    let out = json!({
        "status": if p.known { "ok" } else { "unknown" },
        "success_interpolated": if p.known { json!(p.success_interpolated) } else { json!(null) },
        "success": if p.known { json!(p.success) } else { json!(null) },
        "success_conservative": p.success_conservative,
        "radius": p.radius_lattice_units,
        "boundary_radius": p.boundary_radius_lattice_units,
        "margin": p.margin_lattice_units,
        "e_y": if p.known { json!(p.e_y()) } else { json!(null) },
        "cell": p.cell,
        "generation": p.generation,
        "served_by": "daemon",
        "latency": latency,
    });
    print_report(&out, args.json)
}

fn plot_curves_command(args: &PlotCurvesArgs) -> Result<()> {
    let text = std::fs::read_to_string(&args.csv)
        .with_context(|| format!("reading {}", args.csv.display()))?;
    let mut series: Vec<latticedb::plot::Series> = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let parts: Vec<&str> = line.split(',').map(str::trim).collect();
        let [name, x, y] = parts[..] else {
            bail!("{} line {}: not `series,x,y`", args.csv.display(), n + 1);
        };
        let (Ok(x), Ok(y)) = (x.parse::<f64>(), y.parse::<f64>()) else {
            if n == 0 {
                continue; // a header
            }
            bail!(
                "{} line {}: x and y must be numbers",
                args.csv.display(),
                n + 1
            );
        };
        match series.iter_mut().find(|s| s.0 == name) {
            Some(s) => s.1.push((x, y)),
            None => series.push((name.to_string(), vec![(x, y)])),
        }
    }
    if series.is_empty() {
        bail!("{} has no data rows", args.csv.display());
    }
    let files = latticedb::plot::curves(
        &args.out,
        &args.title,
        &args.x_label,
        &args.y_label,
        &series,
    )?;
    for f in files {
        println!("{}", f.display());
    }
    Ok(())
}

/// `--sigma`-style values: none, one for every coordinate, or one per coordinate.
fn per_coordinate(values: &[f64], k: usize) -> Result<Option<Vec<f64>>> {
    Ok(match values.len() {
        0 => None,
        1 => Some(vec![values[0]; k]),
        n if n == k => Some(values.to_vec()),
        n => bail!("--sigma has {n} values; give one, or one per error coordinate ({k})"),
    })
}

fn refine_command(args: &RefineArgs) -> Result<()> {
    use indicatif::{ProgressBar, ProgressStyle};
    use latticedb::sampler::{refine_file, RefineParams};
    let database = Database::open(&args.file)?;
    let meta = database.metadata().clone();
    drop(database);
    let task = subtask::builtin_for(&meta.subtask, &meta.subtask_parameters)?;
    let task: Box<dyn Subtask> = if args.emulated_cost_ms == 0 {
        task
    } else {
        Box::new(Costly::new(
            task,
            Duration::from_millis(args.emulated_cost_ms),
        ))
    };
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
    let already = meta.refinement.as_ref().map(|r| r.simulations).unwrap_or(0);
    let bar = if args.quiet {
        ProgressBar::hidden()
    } else {
        let bar = ProgressBar::new(args.max_simulations as u64);
        bar.set_style(
            ProgressStyle::with_template(
                "refine [{elapsed_precise}] {wide_bar} {pos}/{len} simulations ({per_sec}, ETA {eta}) {msg}",
            )
            .expect("valid template"),
        );
        bar.set_position(already.min(args.max_simulations as u64));
        bar.reset_eta();
        bar
    };
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads.unwrap_or(0))
        .build()?;
    let started = Instant::now();
    let mut on_round = |round: &latticedb::sampler::RefinementRound,
                        next: &latticedb::db::Contents| {
        bar.set_message(format!(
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
    bar.finish_and_clear();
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

fn validate_command(args: &ValidateArgs) -> Result<()> {
    let database = Database::open(&args.file)?;
    let meta = database.metadata();
    let task = subtask::builtin_for(&meta.subtask, &meta.subtask_parameters)?;
    let k = database.dims();
    let sigma = match per_coordinate(&args.sigma, k)? {
        None => database
            .scales()
            .iter()
            .map(|s| 0.5 * database.max_radius() * s)
            .collect(),
        Some(sigma) => sigma,
    };
    let params = ValidateParams {
        perturbations: args.perturbations,
        sigma,
        seed: args.seed,
        progress: !args.quiet,
        truth: args.truth.clone(),
    };
    let name = database_name(&args.file);
    let validation = validate(&database, task.as_ref(), &params)?;
    let dir = args
        .out
        .clone()
        .unwrap_or_else(|| args.file.with_file_name(format!("validation-{name}")));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let title = format!(
        "{} on {} directions",
        meta.subtask,
        database.direction_count()
    );
    let mut pictures = plot::histogram(&dir.join("histogram"), &validation, &title)?;
    if k == 2 {
        let overlay = match &args.overlay {
            Some(path) => {
                let other = Database::open(path)?;
                if other.metadata().subtask != meta.subtask {
                    bail!(
                        "--overlay {} is a {} database, not {}",
                        path.display(),
                        other.metadata().subtask,
                        meta.subtask
                    );
                }
                Some(other)
            }
            None => None,
        };
        pictures.extend(plot::regions(
            &dir.join("regions"),
            &validation,
            &database,
            overlay.as_ref(),
            &title,
        )?);
    }
    let summary = json!({
        "name": name,
        "subtask": meta.subtask,
        "directions": database.direction_count(),
        "perturbations": validation.perturbations.len(),
        "sigma": validation.sigma,
        "seed": validation.seed,
        "conservative": validation.conservative.summary(),
        "interpolated": validation.interpolated.summary(),
        "beyond_max_radius": validation.beyond,
        "simulation_seconds": validation.simulation_seconds,
        "pictures": pictures,
    });
    let report = json!({ "summary": summary, "histogram": validation.histogram, "perturbations": validation.perturbations });
    db::write_bytes_atomic(
        &dir.join("report.json"),
        serde_json::to_string_pretty(&report)?.as_bytes(),
    )?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let c = &validation.conservative;
        let i = &validation.interpolated;
        println!(
            "{} ({} directions), {} perturbations, sigma {:?}",
            meta.subtask,
            database.direction_count(),
            c.total(),
            validation.sigma
        );
        println!("conservative:  correct {:.2} %  TP {:.2} %  FP {:.2} %  TN {:.2} %  FN {:.2} %  FP among failures {:.2} %",
            100.0 * c.accuracy(), 100.0 * c.share(c.true_positive), 100.0 * c.share(c.false_positive),
            100.0 * c.share(c.true_negative), 100.0 * c.share(c.false_negative), 100.0 * c.false_positive_rate());
        println!(
            "interpolated:  correct {:.2} %  FP among failures {:.2} %  FN among successes {:.2} %",
            100.0 * i.accuracy(),
            100.0 * i.false_positive_rate(),
            100.0 * i.false_negative_rate()
        );
        println!(
            "beyond D: {}; simulations took {:.1} s; report and pictures in {}",
            validation.beyond,
            validation.simulation_seconds,
            dir.display()
        );
    }
    Ok(())
}

/// The database's service name: the file stem (data/grasp-2d-12.ldb is `grasp-2d-12`).
fn database_name(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default()
}

fn info_command(args: &InfoArgs) -> Result<()> {
    let database = Database::open(&args.file)?;
    let meta = database.metadata();
    let cells = database.cells();
    let out = json!({
        "name": database_name(&args.file),
        "subtask": meta.subtask,
        "subtask_parameters": meta.subtask_parameters,
        "dims": database.dims(),
        "outputs": database.output_dims(),
        "error_axes": meta.error_axes,
        "output_axes": meta.output_axes,
        "lattice": meta.lattice,
        "directions": database.direction_count(),
        "cells": cells.len(),
        "covering_radius": cells.covering_radius_rad(),
        "radial_steps": database.radial_steps(),
        "epsilon": database.epsilon(),
        "max_radius": database.max_radius(),
        "samples": database.sample_count(),
        "simulations": latticedb::sampler::simulations_of(database.flags(), database.metadata().refinement.as_ref()),
        "refinement_rounds": database.metadata().refinement.as_ref().map(|r| r.rounds.len()).unwrap_or(0),
        "generation": database.generation(),
        "created_unix_s": meta.created_unix_s,
        "format_version": db::FORMAT_VERSION,
    });
    print_report(&out, args.json)
}

fn query_command(args: &QueryArgs) -> Result<()> {
    if is_database_name(&args.file) {
        return query_served(&args.file.to_string_lossy(), args);
    }
    let database = Database::open(&args.file)?;
    let base = Predictor::new(&database);
    let table;
    let predictor = match &args.criterion {
        Some(text) => {
            table = SuccessTable::for_database(&parse_criterion(text)?, &database)?;
            base.with_criterion(&table)?
        }
        None => base,
    };
    let (p, e_y) = predictor.predict(&args.error)?;
    let known = p.status == Status::Ok;
    let out = json!({
        "status": if known { "ok" } else { "unknown" },
        "success_interpolated": if known { json!(p.success_interpolated) } else { json!(null) },
        "success": if known { json!(p.success) } else { json!(null) },
        "success_conservative": p.success_conservative,
        "radius": p.radius_lattice_units,
        "boundary_radius": p.boundary_radius_lattice_units,
        "margin": p.margin_lattice_units,
        "e_y": if known { json!(e_y) } else { json!(null) },
        "cell": p.cell,
        "generation": database.generation(),
    });
    print_report(&out, args.json)
}

/// Prints a flat JSON report: pretty JSON with `--json`, otherwise one `key  value` line each.
fn print_report(out: &serde_json::Value, as_json: bool) -> Result<()> {
    if as_json {
        println!("{}", serde_json::to_string_pretty(out)?);
    } else if let Some(fields) = out.as_object() {
        let width = fields.keys().map(String::len).max().unwrap_or(0);
        for (key, value) in fields {
            println!("{key:<width$}  {value}");
        }
    }
    Ok(())
}
