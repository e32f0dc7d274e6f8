//! The `info` and `query` commands: describe a database, predict one error (from a file or a daemon).

use anyhow::{bail, Result};
use latticedb::criterion::SuccessTable;
use latticedb::db::{self, Database};
use latticedb::predict::{Predictor, Status, Verdict};
use serde_json::json;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use super::probability::{parse_criterion, VerdictArg};
use super::serve::is_database_name;
use super::{database_name, print_report};

#[derive(clap::Args)]
pub(crate) struct InfoArgs {
    /// The database file, or the name of a database served by `latticedb serve` (a file stem:
    /// then what its daemon reports).
    pub(crate) file: PathBuf,
    /// For a served database: how long to wait for its daemon to answer, seconds (a name no
    /// daemon serves fails after this).
    #[arg(long, value_name = "SECONDS", default_value = "5", value_parser = super::positive_seconds)]
    pub(crate) timeout: Duration,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
}

#[derive(clap::Args)]
pub(crate) struct QueryArgs {
    /// The database file, or the name of a database served by `latticedb serve` (a file stem).
    pub(crate) file: PathBuf,
    /// For a served database: how long to wait for its daemon to answer, seconds (a name no
    /// daemon serves fails after this).
    #[arg(long, value_name = "SECONDS", default_value = "5", value_parser = super::positive_seconds)]
    pub(crate) timeout: Duration,
    /// The input error, comma-separated, in the database's physical units (one per axis).
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required_unless_present = "errors",
        conflicts_with = "errors"
    )]
    pub(crate) error: Vec<f64>,
    /// Predict every error of this file (`-`: standard input) instead: one error per line, as a
    /// JSON array, a JSON object with `e_x`, or comma-separated numbers (the first line may be a
    /// CSV header; blank lines are skipped, any other line that is not an error is refused).
    /// Prints one JSON object per error, in order, or CSV with `--csv`.
    #[arg(long, value_name = "FILE")]
    pub(crate) errors: Option<PathBuf>,
    /// With `--errors`: print CSV (a header line, then one row per error) instead of JSON lines.
    #[arg(long, requires = "errors")]
    pub(crate) csv: bool,
    /// Judge by this success criterion (JSON or @FILE; see `probability --help`).
    #[arg(long)]
    pub(crate) criterion: Option<String>,
    /// The verdict `success` answers (the other verdicts are reported beside it).
    #[arg(long, value_enum, default_value = "cautious")]
    pub(crate) verdict: VerdictArg,
    /// For a served database: ask this many times and report round-trip latency percentiles
    /// (a first look; `bench/` measures systematically).
    #[arg(long, default_value_t = 1)]
    pub(crate) repeat: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    pub(crate) json: bool,
}

pub(crate) fn info_command(args: &InfoArgs) -> Result<()> {
    if is_database_name(&args.file) {
        return info_served(&args.file.to_string_lossy(), args);
    }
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
        "simulations": database.simulations(),
        "refinement_rounds": database.metadata().refinement.as_ref().map(|r| r.rounds.len()).unwrap_or(0),
        // The density the last round refined for (null: plain splitting, or never refined).
        "refinement_sigma": database.metadata().refinement.as_ref().and_then(|r| r.rounds.last()).and_then(|r| r.sigma.clone()),
        "default_verdict": latticedb::predict::DEFAULT_VERDICT.name(),
        "default_probability_verdict": latticedb::predict::DEFAULT_PROBABILITY_VERDICT.name(),
        "generation": database.generation(),
        "created_unix_s": meta.created_unix_s,
        "format_version": db::FORMAT_VERSION,
        "file_bytes": database.file_bytes(),
        // Where the size goes: each section's payload (names as in error messages, snake case).
        "section_bytes": database
            .section_bytes()
            .into_iter()
            .map(|(section, bytes)| (section.name().replace(' ', "_"), json!(bytes)))
            .collect::<serde_json::Map<_, _>>(),
    });
    print_report(&out, args.json)
}

/// `info NAME`: what the daemon serving `name` reports of the generation it serves.
fn info_served(name: &str, args: &InfoArgs) -> Result<()> {
    let client = latticedb_client::Client::connect_with_timeout(name, args.timeout)?;
    let info = client.info()?;
    let verdict = |code| {
        latticedb::convert::verdict_from_code(code)
            .map(|v| v.name())
            .unwrap_or("unknown")
    };
    let out = json!({
        "name": name,
        "served_by": "daemon",
        "subtask": info.subtask,
        "dims": info.dims,
        "outputs": info.output_dims,
        "directions": info.directions,
        "samples": info.samples,
        "simulations": info.simulations,
        "scales": info.scales,
        "epsilon": info.epsilon_lattice_units,
        "max_radius": info.max_radius_lattice_units,
        "default_verdict": verdict(info.default_verdict),
        "default_probability_verdict": verdict(info.default_probability_verdict),
        "generation": info.generation,
    });
    print_report(&out, args.json)
}

pub(crate) fn query_command(args: &QueryArgs) -> Result<()> {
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
    let verdict = args.verdict.verdict();
    // The smooth verdict needs its model, fitted over every ray of this database (or of the
    // criterion's table): once per command.
    let model = (verdict == Verdict::Smooth)
        .then(|| predictor.fit_smooth())
        .transpose()?;
    let predictor = match &model {
        Some(model) => predictor.with_smooth(model),
        None => predictor,
    };
    if let Some(path) = &args.errors {
        return query_many(&predictor, database.generation(), path, args.csv, verdict);
    }
    let (p, e_y) = predictor.predict(&args.error)?;
    print_report(
        &report(&Answer::local(&p, &e_y, database.generation(), verdict)),
        args.json,
    )
}

/// One error of an `--errors` line: a JSON array, `{"e_x": [..]}`, or comma-separated numbers;
/// `None` for a blank line or, if `first` (the first line that is not blank), a CSV header: a
/// row of column names, each starting with a letter. Any other line that is no error is
/// refused rather than skipped (a second header, a row of `0.001;0.002`): the answers are
/// printed in order, one per error, and a skipped row (a missing value written as `NA`) would
/// shift every answer after it onto the wrong error.
fn parse_error_line(line: &str, first: bool) -> Result<Option<Vec<f64>>, String> {
    let t = line.trim();
    if t.is_empty() {
        return Ok(None);
    }
    if t.starts_with('[') {
        return serde_json::from_str(t).map(Some).map_err(|e| e.to_string());
    }
    if t.starts_with('{') {
        #[derive(serde::Deserialize)]
        struct Line {
            e_x: Vec<f64>,
        }
        return serde_json::from_str::<Line>(t)
            .map(|l| Some(l.e_x))
            .map_err(|e| e.to_string());
    }
    let parsed: Result<Vec<f64>, _> = t.split(',').map(|v| v.trim().parse::<f64>()).collect();
    match parsed {
        Ok(v) => Ok(Some(v)),
        // A header row names the columns: each a name, none a number.
        Err(_) if first && t.split(',').all(is_column_name) => Ok(None),
        Err(e) => Err(format!("not a number: {e}")),
    }
}

/// A CSV column name: starts with a letter, then letters, digits, `_`, `-` or `.`.
fn is_column_name(field: &str) -> bool {
    let f = field.trim();
    f.chars().next().is_some_and(|c| c.is_alphabetic())
        && f.chars()
            .all(|c| c.is_alphanumeric() || matches!(c, '_' | '-' | '.' | ' '))
}

/// Predicts every error of `path` (`-`: stdin), printing JSON lines or CSV in order.
fn query_many(
    predictor: &Predictor<'_>,
    generation: u64,
    path: &std::path::Path,
    csv: bool,
    verdict: Verdict,
) -> Result<()> {
    use std::io::Write;
    let input: Box<dyn Iterator<Item = _>> = if path.as_os_str() == "-" {
        Box::new(latticedb::input::Lines::new(
            std::io::stdin().lock(),
            "standard input",
        ))
    } else {
        Box::new(latticedb::input::lines(path)?)
    };
    let stdout = std::io::stdout();
    let mut out = std::io::BufWriter::new(stdout.lock());
    let m = predictor.output_dims();
    if csv {
        let mut header = String::from(
            "status,success,success_boundary,success_conservative,success_optimistic,radius,margin,cell",
        );
        for j in 0..m {
            header.push_str(&format!(",e_y{j}"));
        }
        writeln!(out, "{header}")?;
    }
    let mut first = true;
    for line in input {
        let (number, line) = line?;
        let error = match parse_error_line(&line, first) {
            Ok(Some(e)) => e,
            Ok(None) => {
                first &= line.trim().is_empty();
                continue;
            }
            Err(detail) => bail!("{} line {number}: {detail}", path.display()),
        };
        first = false;
        let (p, e_y) = predictor
            .predict(&error)
            .map_err(|e| anyhow::anyhow!("{} line {number}: {e}", path.display()))?;
        let known = p.status == Status::Ok;
        let text = if csv {
            let b = |v: bool| {
                if known {
                    u8::from(v).to_string()
                } else {
                    String::new()
                }
            };
            let mut row = format!(
                "{},{},{},{},{},{},{},{}",
                if known { "ok" } else { "unknown" },
                b(p.verdict(verdict)),
                b(p.success_boundary),
                u8::from(p.success_conservative),
                b(p.success_optimistic),
                p.radius_lattice_units,
                p.margin_lattice_units,
                p.cell
            );
            for v in &e_y {
                row.push(',');
                if known {
                    row.push_str(&v.to_string());
                }
            }
            row
        } else {
            report(&Answer::local(&p, &e_y, generation, verdict)).to_string()
        };
        writeln!(out, "{text}")?;
    }
    out.flush()?;
    Ok(())
}

/// One answer, from a file or a daemon, as the report prints it.
struct Answer<'a> {
    known: bool,
    verdict: Verdict,
    success: bool,
    success_boundary: bool,
    success_conservative: bool,
    success_optimistic: bool,
    success_interpolated: f64,
    radius: f64,
    boundary_radius: f64,
    margin: f64,
    unbiased_boundary_radius: f64,
    conservative_boundary_radius: f64,
    e_y: &'a [f64],
    cell: u32,
    generation: u64,
}

/// The report of one answer (lattice units; `e_y` in the output axes' units); verdicts and
/// outputs are null when the error lies beyond the sampled radius.
impl<'a> Answer<'a> {
    /// The answer of a prediction made in this process.
    fn local(
        p: &latticedb::predict::Prediction,
        e_y: &'a [f64],
        generation: u64,
        verdict: Verdict,
    ) -> Answer<'a> {
        Answer {
            known: p.status == Status::Ok,
            verdict,
            success: p.verdict(verdict),
            success_boundary: p.success_boundary,
            success_conservative: p.success_conservative,
            success_optimistic: p.success_optimistic,
            success_interpolated: p.success_interpolated,
            radius: p.radius_lattice_units,
            boundary_radius: p.boundary_radius_lattice_units,
            margin: p.margin_lattice_units,
            unbiased_boundary_radius: p.unbiased_boundary_radius_lattice_units,
            conservative_boundary_radius: p.conservative_boundary_radius_lattice_units,
            e_y,
            cell: p.cell,
            generation,
        }
    }
}

fn report(a: &Answer<'_>) -> serde_json::Value {
    let known = |v: serde_json::Value| if a.known { v } else { json!(null) };
    json!({
        "status": if a.known { "ok" } else { "unknown" },
        "verdict": a.verdict.name(),
        "success": known(json!(a.success)),
        "success_boundary": known(json!(a.success_boundary)),
        "success_conservative": a.success_conservative,
        "success_optimistic": known(json!(a.success_optimistic)),
        "success_interpolated": known(if a.success_interpolated.is_finite() { json!(a.success_interpolated) } else { json!(null) }),
        "radius": a.radius,
        "boundary_radius": a.boundary_radius,
        "margin": a.margin,
        "unbiased_boundary_radius": a.unbiased_boundary_radius,
        "conservative_boundary_radius": a.conservative_boundary_radius,
        "e_y": known(json!(a.e_y)),
        "cell": a.cell,
        "generation": a.generation,
    })
}

pub(crate) fn query_served(name: &str, args: &QueryArgs) -> Result<()> {
    if args.errors.is_some() {
        bail!("--errors reads a database file; for a served database give its file instead");
    }
    if args.criterion.is_some() {
        bail!(
            "--criterion is not supported over IPC for single predictions; give the file instead"
        );
    }
    let client = latticedb_client::Client::connect_with_timeout(name, args.timeout)?;
    let verdict = latticedb::convert::verdict_code(args.verdict.verdict());
    let mut p = client.predict_with(&args.error, verdict)?;
    let mut latency = serde_json::Value::Null;
    if args.repeat > 1 {
        let mut round_trips_ns: Vec<u64> = Vec::with_capacity(args.repeat as usize);
        for _ in 0..args.repeat {
            let started = Instant::now();
            p = client.predict_with(&args.error, verdict)?;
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
    let mut out = report(&Answer {
        known: p.known,
        verdict: latticedb::convert::verdict_from_code(p.verdict).unwrap_or_default(),
        success: p.success,
        success_boundary: p.success_boundary,
        success_conservative: p.success_conservative,
        success_optimistic: p.success_optimistic,
        success_interpolated: p.success_interpolated,
        radius: p.radius_lattice_units,
        boundary_radius: p.boundary_radius_lattice_units,
        margin: p.margin_lattice_units,
        unbiased_boundary_radius: p.unbiased_boundary_radius_lattice_units,
        conservative_boundary_radius: p.conservative_boundary_radius_lattice_units,
        e_y: p.e_y(),
        cell: p.cell,
        generation: p.generation,
    });
    out["served_by"] = json!("daemon");
    out["latency"] = latency;
    print_report(&out, args.json)
}
