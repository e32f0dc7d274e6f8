//! The `probability` command: success probability for an error density (paper eq. 5), in process or from a daemon.

use anyhow::{bail, Context, Result};
use clap::ValueEnum;
use latticedb::criterion::{Criterion, SuccessTable};
use latticedb::db::Database;
use latticedb::integrate::{integrate, Density, Estimator, Gaussian, IntegrationParams, Verdict};
use latticedb::predict::Predictor;
use serde_json::json;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use super::print_report;
use super::serve::is_database_name;

#[derive(clap::Args)]
pub(crate) struct ProbabilityArgs {
    /// The database file, or the name of a database served by `latticedb serve`.
    pub(crate) file: PathBuf,
    /// Mean of a Gaussian error density, comma-separated, physical units (default: zero).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub(crate) mean: Vec<f64>,
    /// Full covariance of the Gaussian, K x K row-major, comma-separated, physical units squared.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        conflicts_with = "sigma"
    )]
    pub(crate) cov: Vec<f64>,
    /// Standard deviations of an axis-aligned Gaussian, comma-separated, physical units.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    pub(crate) sigma: Vec<f64>,
    /// Lower corner of a uniform box density (with --box-upper) instead of a Gaussian.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        requires = "box_upper"
    )]
    pub(crate) box_lower: Vec<f64>,
    /// Upper corner of a uniform box density.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        requires = "box_lower"
    )]
    pub(crate) box_upper: Vec<f64>,
    /// Measured error samples instead of a density: a text file with one error per line
    /// (comma- or space-separated, physical units).
    #[arg(long, value_name = "FILE")]
    pub(crate) empirical: Option<PathBuf>,
    /// A success criterion over the stored outcomes, as JSON or @FILE, e.g.
    /// '{"bounds": {"box": {"lower": [-0.1, -0.1], "upper": [0.1, 0.1]}}}'
    /// (default: the criterion recorded at build time).
    #[arg(long)]
    pub(crate) criterion: Option<String>,
    /// Estimator.
    #[arg(long, value_enum, default_value = "qmc")]
    pub(crate) estimator: EstimatorArg,
    /// Which verdict counts as success.
    #[arg(long, value_enum, default_value = "interpolated")]
    pub(crate) verdict: VerdictArg,
    /// Points (qmc) or directions (directional).
    #[arg(long)]
    pub(crate) samples: Option<usize>,
    /// Seed of the scrambling.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u32,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum EstimatorArg {
    /// Scrambled Sobol quasi-Monte Carlo through the interpolant.
    Qmc,
    /// Whitened directions with exact radial chi-square mass (Gaussians only).
    Directional,
}

#[derive(Clone, Copy, ValueEnum)]
pub(crate) enum VerdictArg {
    /// Thresholded interpolated success indicator.
    Interpolated,
    /// The paper's conservative polyhedral verdict.
    Conservative,
}

pub(crate) fn parse_criterion(text: &str) -> Result<Criterion> {
    let json = match text.strip_prefix('@') {
        Some(path) => std::fs::read_to_string(path)
            .with_context(|| format!("reading the criterion file {path}"))?,
        None => text.to_string(),
    };
    Ok(Criterion::from_json(&json)?)
}

pub(crate) fn read_rows(path: &Path, dims: usize) -> Result<Vec<f64>> {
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
pub(crate) fn criterion_to_wire(c: &Criterion) -> Result<latticedb_ipc_types::Criterion> {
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
pub(crate) fn probability_served(name: &str, args: &ProbabilityArgs) -> Result<()> {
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

pub(crate) fn print_probability_served(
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

pub(crate) fn probability_command(args: &ProbabilityArgs) -> Result<()> {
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
