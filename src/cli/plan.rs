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
    /// Error axes as name:unit:scale, comma-separated (units m, rad, N, 1; scale = physical
    /// amount per lattice unit), e.g. x:m:0.01,y:m:0.01,yaw:rad:0.3.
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
    /// The plan file.
    #[arg(long)]
    pub(crate) plan: PathBuf,
    /// The built-in subtask the plan was made for.
    #[arg(long, value_enum)]
    pub(crate) subtask: SubtaskArg,
    /// Only samples with id % N == I, given as I/N (for job arrays).
    #[arg(long, value_name = "I/N")]
    pub(crate) shard: Option<String>,
    /// Outcome file to write (default: standard output).
    #[arg(long)]
    pub(crate) out: Option<PathBuf>,
}

#[derive(clap::Args)]
pub(crate) struct ImportArgs {
    /// The plan file the outcomes were computed for.
    #[arg(long)]
    pub(crate) plan: PathBuf,
    /// Outcome lines: {"id": .., "flags": .. | "success": .., "e_y": [..]}.
    #[arg(long)]
    pub(crate) outcomes: PathBuf,
    /// Output axes as name:unit, comma-separated (default y1..yM, dimensionless).
    #[arg(long, value_delimiter = ',')]
    pub(crate) outputs: Vec<String>,
    /// The database file to write (atomically).
    #[arg(long)]
    pub(crate) out: PathBuf,
}

pub(crate) fn parse_unit(text: &str) -> Result<Unit> {
    Ok(match text {
        "m" | "metre" | "meter" => Unit::Metre,
        "rad" | "radian" => Unit::Radian,
        "N" | "newton" => Unit::Newton,
        "1" | "" | "dimensionless" => Unit::Dimensionless,
        other => bail!("unknown unit {other:?} (use m, rad, N or 1)"),
    })
}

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
    Ok(ErrorAxis::new(name, parse_unit(unit)?, scale))
}

pub(crate) fn parse_output_axis(text: &str) -> Result<OutputAxis> {
    match text.split_once(':') {
        Some((name, unit)) => Ok(OutputAxis::new(name, parse_unit(unit)?)),
        None => Ok(OutputAxis::new(text, Unit::Dimensionless)),
    }
}

pub(crate) fn plan_command(args: &PlanArgs) -> Result<()> {
    let set = make_directions(&args.lattice)?;
    let schedule = args.radial.schedule();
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

pub(crate) fn simulate_command(args: &SimulateArgs) -> Result<()> {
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

pub(crate) fn import_command(args: &ImportArgs) -> Result<()> {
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
    db::check_writable(&args.out)?;
    let contents = plan.import(&args.outcomes, outputs)?;
    db::write_atomic(&args.out, &contents)?;
    eprintln!(
        "wrote {}: {} imported samples",
        args.out.display(),
        contents.metadata.samples
    );
    Ok(())
}
