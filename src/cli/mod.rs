//! The command line's commands, one module per command family; each parses its clap
//! arguments and calls the library (a thin layer: everything that is not argument handling or
//! printing lives in `latticedb`).

use anyhow::{bail, Result};

/// `println!` that returns the write's error instead of panicking: a closed stdout (`| head`)
/// ends the command, quietly (see `main`).
macro_rules! outln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        writeln!(std::io::stdout().lock(), $($t)*)?
    }};
}

pub(crate) mod build;
pub(crate) mod lattice;
pub(crate) mod plan;
pub(crate) mod probability;
pub(crate) mod query;
pub(crate) mod refine;
pub(crate) mod serve;
pub(crate) mod upgrade;
pub(crate) mod validate;

/// `--sigma`-style values: none, one for every coordinate, or one per coordinate.
pub(crate) fn per_coordinate(values: &[f64], k: usize) -> Result<Option<Vec<f64>>> {
    Ok(match values.len() {
        0 => None,
        1 => Some(vec![values[0]; k]),
        n if n == k => Some(values.to_vec()),
        n => bail!("--sigma has {n} values; give one, or one per error coordinate ({k})"),
    })
}

pub(crate) use latticedb::daemon::database_name;

/// Prints a flat JSON report: pretty JSON with `--json`, otherwise one `key  value` line each.
pub(crate) fn print_report(out: &serde_json::Value, as_json: bool) -> Result<()> {
    if as_json {
        outln!("{}", serde_json::to_string_pretty(out)?);
    } else if let Some(fields) = out.as_object() {
        let width = fields.keys().map(String::len).max().unwrap_or(0);
        for (key, value) in fields {
            outln!("{key:<width$}  {value}");
        }
    }
    Ok(())
}

/// A duration given in seconds on the command line (`--timeout 2.5`): positive and finite.
pub(crate) fn positive_seconds(text: &str) -> Result<std::time::Duration, String> {
    let seconds: f64 = text
        .trim()
        .parse()
        .map_err(|_| format!("{text:?} is not a number of seconds"))?;
    if !(seconds.is_finite() && seconds > 0.0 && seconds < 1e9) {
        return Err(format!("{text} seconds: give a positive number of seconds"));
    }
    Ok(std::time::Duration::from_secs_f64(seconds))
}
