//! The `latticedb` command line: a thin layer over the library.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Parser, Subcommand, ValueEnum};
use serde_json::json;

use latticedb::build::{build_file, RadialSchedule};
use latticedb::cells::Cells;
use latticedb::db::{self, Database};
use latticedb::lattice::{self, DirectionSet};
use latticedb::predict::{Predictor, Status};
use latticedb::subtask::analytic::{Costly, Ellipsoid, Star};
use latticedb::subtask::Subtask;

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
}

#[derive(Clone, Copy, ValueEnum)]
enum SubtaskArg {
    /// Analytic non-convex star-shaped region (unitless axes).
    Star,
    /// Analytic convex ellipsoid (unitless axes).
    Ellipsoid,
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
    /// The database file.
    file: PathBuf,
    /// The input error, comma-separated, in the database's physical units (one per axis).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    error: Vec<f64>,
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
    let subtask: Box<dyn Subtask> = match args.subtask {
        SubtaskArg::Star => Box::new(Costly::new(Star::standard(dims)?, cost)),
        SubtaskArg::Ellipsoid => Box::new(Costly::new(Ellipsoid::standard(dims)?, cost)),
    };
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
        "generation": database.generation(),
        "created_unix_s": meta.created_unix_s,
        "format_version": db::FORMAT_VERSION,
    });
    print_report(&out, args.json)
}

fn query_command(args: &QueryArgs) -> Result<()> {
    let database = Database::open(&args.file)?;
    let predictor = Predictor::new(&database);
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
