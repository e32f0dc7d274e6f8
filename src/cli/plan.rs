//! The `plan`, `simulate` and `import` commands: databases from outcomes measured elsewhere.

use anyhow::{bail, Context, Result};
use latticedb::db::{self};
use latticedb::plan::{OutcomeLine, Plan};
use latticedb::subtask::{ErrorAxis, OutputAxis, Subtask, Unit};
use rayon::prelude::*;
use std::path::PathBuf;
use std::time::Duration;

use super::build::{make_subtask, RadialChoice, SubtaskArg};
use super::lattice::{make_directions, LatticeChoice};

#[derive(clap::Args)]
pub(crate) struct PlanArgs {
    #[command(flatten)]
    pub(crate) lattice: LatticeChoice,
    #[command(flatten)]
    pub(crate) radial: RadialChoice,
    /// Take name and error axes from a built-in subtask (then `simulate` can run the plan).
    #[arg(long, value_enum, conflicts_with = "axes")]
    pub(crate) subtask: Option<SubtaskArg>,
    /// The instance of a region-suite family (`suite-*` subtasks only).
    #[arg(long, requires = "subtask")]
    pub(crate) seed: Option<u64>,
    /// Error axes as name:unit:scale, comma-separated (scale = physical amount per lattice
    /// unit), e.g. x:m:0.01,y:mm:10,yaw:deg:15. Units m, cm, mm, um, rad, mrad, deg, N, mN, kN
    /// or 1; the plan's points are in SI (metres, radians, newtons).
    #[arg(long, value_delimiter = ',')]
    pub(crate) axes: Vec<String>,
    /// Name recorded as the subtask of the imported database.
    #[arg(long, default_value = "external")]
    pub(crate) name: String,
    /// The plan file to write.
    #[arg(long)]
    pub(crate) out: PathBuf,
}

#[derive(clap::Args)]
pub(crate) struct SimulateArgs {
    /// The plan file, or an ask file of `refine --ask`.
    #[arg(long, required_unless_present = "stdio")]
    pub(crate) plan: Option<PathBuf>,
    /// The built-in subtask to run (default: the one the plan or ask file names).
    #[arg(long, value_enum)]
    pub(crate) subtask: Option<SubtaskArg>,
    /// The instance of a region-suite family given with --subtask.
    #[arg(long, requires = "subtask")]
    pub(crate) seed: Option<u64>,
    /// Only samples with id % N == I, given as I/N (for job arrays).
    #[arg(long, value_name = "I/N")]
    pub(crate) shard: Option<String>,
    /// Outcome file to write (default: standard output).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
    /// Speak the JSON-lines simulator protocol on standard input and output instead (the
    /// subtask named by its hello line): `refine --simulator 'latticedb simulate --stdio'`.
    #[arg(long, conflicts_with_all = ["plan", "shard", "out"])]
    pub(crate) stdio: bool,
}

#[derive(clap::Args)]
pub(crate) struct ImportArgs {
    /// The plan file the outcomes were computed for.
    #[arg(long)]
    pub(crate) plan: PathBuf,
    /// Outcome lines: {"id": .., "flags": .. | "success": .., "e_y": [..]}.
    #[arg(long)]
    pub(crate) outcomes: PathBuf,
    /// Output axes as name:unit, comma-separated, in the units the outcomes give them (converted
    /// to SI on import), e.g. dx:mm,dyaw:deg. Default: the built-in subtask's for a plan made
    /// with --subtask, else y1..yM, dimensionless.
    #[arg(long, value_delimiter = ',')]
    pub(crate) outputs: Vec<String>,
    /// The database file to write (atomically).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Accept rays whose outcomes stop at their first failure (the samples beyond it are
    /// recorded as failures not simulated, for refinement to fill): for success regions that
    /// do not succeed again beyond a failure along a ray.
    #[arg(long)]
    pub(crate) rays_stop_at_first_failure: bool,
}

/// A unit as written on the command line: the SI unit it is stored in and the factor that
/// converts a value in it to SI (`mm` is 0.001 m).
pub(crate) fn parse_unit(text: &str) -> Result<(Unit, f64)> {
    use std::f64::consts::PI;
    Ok(match text {
        "m" | "metre" | "meter" => (Unit::Metre, 1.0),
        "cm" => (Unit::Metre, 1e-2),
        "mm" => (Unit::Metre, 1e-3),
        "um" | "µm" => (Unit::Metre, 1e-6),
        "rad" | "radian" => (Unit::Radian, 1.0),
        "mrad" => (Unit::Radian, 1e-3),
        "deg" | "degree" | "°" => (Unit::Radian, PI / 180.0),
        "N" | "newton" => (Unit::Newton, 1.0),
        "mN" => (Unit::Newton, 1e-3),
        "kN" => (Unit::Newton, 1e3),
        "1" | "" | "dimensionless" => (Unit::Dimensionless, 1.0),
        other => bail!(
            "unknown unit {other:?} (use m, cm, mm, um, rad, mrad, deg, N, mN, kN or 1; values \
             are converted to m, rad and N)"
        ),
    })
}

/// `name:unit:scale`, the scale in `unit` per lattice unit (`x:mm:10`: 1 lattice unit is 10 mm,
/// stored as 0.01 m).
pub(crate) fn parse_error_axis(text: &str) -> Result<ErrorAxis> {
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
    let (unit, to_si) = parse_unit(unit)?;
    Ok(ErrorAxis::new(name, unit, scale * to_si))
}

/// `name:unit` (or `name`, dimensionless), and the factor that converts the simulator's values
/// in `unit` to SI.
pub(crate) fn parse_output_axis(text: &str) -> Result<(OutputAxis, f64)> {
    match text.split_once(':') {
        Some((name, unit)) => {
            let (unit, to_si) = parse_unit(unit)?;
            Ok((OutputAxis::new(name, unit), to_si))
        }
        None => Ok((OutputAxis::new(text, Unit::Dimensionless), 1.0)),
    }
}

pub(crate) fn plan_command(args: &PlanArgs) -> Result<()> {
    let set = make_directions(&args.lattice)?;
    let schedule = args.radial.schedule();
    let (name, parameters, axes) = match args.subtask {
        Some(kind) => {
            let task = make_subtask(kind, args.seed, args.lattice.dims, Duration::ZERO)?;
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

/// The shard `I/N` of `--shard` (all samples without it).
fn parse_shard(shard: &Option<String>) -> Result<(u64, u64)> {
    match shard {
        None => Ok((0, 1)),
        Some(text) => {
            let parsed = text
                .split_once('/')
                .and_then(|(i, n)| Some((i.parse::<u64>().ok()?, n.parse::<u64>().ok()?)));
            match parsed {
                Some((i, n)) if n > 0 && i < n => Ok((i, n)),
                _ => bail!("--shard must be I/N with 0 <= I < N, got {text:?}"),
            }
        }
    }
}

/// The built-in subtask for a plan's or ask's recorded name and parameters, or the one given.
fn subtask_for(
    given: Option<(SubtaskArg, Option<u64>)>,
    dims: usize,
    name: &str,
    parameters: &serde_json::Value,
) -> Result<Box<dyn Subtask>> {
    let task = match given {
        Some((kind, seed)) => make_subtask(kind, seed, dims, Duration::ZERO)?,
        None => latticedb::subtask::builtin_for(name, parameters).map_err(|e| {
            anyhow::anyhow!(
                "{e}: {name:?} is not a built-in subtask; simulate the file with your own \
                 simulator (its lines are {{\"id\", \"e_x\"}} in physical units)"
            )
        })?,
    };
    if task.name() != name {
        bail!("the file was made for {name:?}, not {:?}", task.name());
    }
    if task.parameters() != *parameters {
        bail!(
            "the file was made for {name:?} with the parameters {parameters}, not {} (another \
             --seed, or another version of the subtask)",
            task.parameters()
        );
    }
    Ok(task)
}

fn write_lines(out: &Option<PathBuf>, lines: Vec<String>) -> Result<()> {
    let mut text = lines.join("\n");
    text.push('\n');
    match out {
        Some(path) => db::write_bytes_atomic(path, text.as_bytes())?,
        None => std::io::Write::write_all(&mut std::io::stdout().lock(), text.as_bytes())?,
    }
    Ok(())
}

pub(crate) fn simulate_command(args: &SimulateArgs) -> Result<()> {
    use latticedb::external::{self, TellLine};
    if args.stdio {
        let given = args.subtask.map(|k| (k, args.seed));
        let stdin = std::io::stdin().lock();
        let stdout = std::io::stdout().lock();
        return external::serve_protocol(
            |hello| {
                subtask_for(
                    given,
                    hello.error_axes.len(),
                    &hello.subtask,
                    &hello.subtask_parameters,
                )
                .map_err(|e| e.to_string())
            },
            stdin,
            stdout,
        )
        .map_err(|e| anyhow::anyhow!("simulator protocol: {e}"));
    }
    let path = args.plan.as_ref().expect("clap requires --plan");
    let (index, count) = parse_shard(&args.shard)?;
    if is_ask_file(path)? {
        let (header, points) = external::read_ask(path)?;
        let task = subtask_for(
            args.subtask.map(|k| (k, args.seed)),
            header.error_axes.len(),
            &header.subtask,
            &header.subtask_parameters,
        )?;
        let lines: Vec<String> = points
            .par_iter()
            .filter(|p| p.id % count == index)
            .map(|p| {
                let outcome = task.simulate(&p.e_x)?;
                Ok(serde_json::to_string(&TellLine {
                    id: p.id,
                    step: p.step.clone(),
                    flags: Some(outcome.flags.0),
                    success: None,
                    e_y: outcome.output,
                })?)
            })
            .collect::<Result<_>>()?;
        return write_lines(&args.out, lines);
    }
    let plan = Plan::read(path)?;
    let task = subtask_for(
        args.subtask.map(|k| (k, args.seed)),
        plan.header.error_axes.len(),
        &plan.header.subtask,
        &plan.header.subtask_parameters,
    )?;
    let identity = plan.identity();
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
                plan: Some(identity.clone()),
            })?)
        })
        .collect::<Result<_>>()?;
    write_lines(&args.out, lines)
}

/// Whether the file at `path` is an ask file (first line `{"ask": ..}`) rather than a plan.
fn is_ask_file(path: &std::path::Path) -> Result<bool> {
    let first = latticedb::input::lines(path)?.next().transpose()?;
    Ok(first.is_some_and(|(_, line)| line.trim_start().starts_with("{\"ask\"")))
}

pub(crate) fn import_command(args: &ImportArgs) -> Result<()> {
    let plan =
        Plan::read(&args.plan)?.rays_may_stop_at_first_failure(args.rays_stop_at_first_failure);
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
    db::check_writable(&args.out)?;
    let contents = match outputs {
        None => plan.import(&args.outcomes, None)?,
        Some(axes) => {
            let (axes, to_si): (Vec<OutputAxis>, Vec<f64>) = axes.into_iter().unzip();
            plan.import_converted(&args.outcomes, Some(axes), &to_si)?
        }
    };
    db::write_atomic(&args.out, &contents)?;
    eprintln!(
        "wrote {}: {} imported samples",
        args.out.display(),
        contents.metadata.samples
    );
    Ok(())
}
