//! Refinement by any simulator: the ask/tell files and the JSON-lines simulator protocol.
//!
//! A refinement is a sequence of *steps* ([`crate::refine`]): a batch of independent points,
//! planned from the file alone, whose outcomes land as one new generation. Everything here
//! hands those points to something other than a built-in subtask:
//!
//! - **ask/tell** (`latticedb refine FILE --ask --out next.jsonl`, then `--tell
//!   outcomes.jsonl`): the step's points go to a file, in physical units, like a plan; whoever
//!   computes them (a lab, another simulator, a cluster running `latticedb simulate` in shards)
//!   writes outcome lines; telling them validates every line and lands the generation
//!   atomically. The ask file's first line is `{"ask": AskHeader}`, every further line an
//!   [`AskLine`] `{"id": 3, "e_x": [..], "step": "7-1a2b3c4d"}`. Outcome lines are
//!   [`TellLine`]s `{"id": 3, "step": "7-1a2b3c4d", "flags": 1, "e_y": [..]}` (or `"success":
//!   true` instead of `flags`), in any order, from any number of files concatenated.
//! - **a persistent simulator** (`latticedb refine FILE --simulator 'CMD ARGS'`): CMD is started
//!   once and fed one [`SimulatorRequest`] line per point on its standard input; it answers each
//!   with one [`SimulatorResponse`] line on its standard output, in order. See
//!   [`ExternalSimulator`].
//!
//! The step id `GENERATION-DIGEST` names what the outcomes were computed for: the generation the
//! step was planned from and a digest of its points. A tell whose id is not the file's next
//! step is refused (a stale ask, or other refinement options than the ask's); the id of the
//! last step applied is recorded in the file, so telling the same outcomes twice changes
//! nothing. A tell may be partial (a shard still running): the points without an outcome are
//! asked again by the next ask, and only a complete tell gives the generation `refine` would
//! have written.

mod ask;
mod protocol;
mod simulator;
mod tell;

pub use ask::{ask, read_ask, step_id, AskHeader, AskLine, Asked, ASK_FORMAT, ASK_VERSION};
pub use protocol::{
    serve_protocol, SimulatorHello, SimulatorRequest, SimulatorResponse, SIMULATOR_PROTOCOL_VERSION,
};
pub use simulator::ExternalSimulator;
pub use tell::{tell, TellLine, Told};

use std::path::PathBuf;

use crate::db::DbError;
use crate::refine::RefineError;
use crate::subtask::{Outcome, StatusFlags};

/// Why an ask, a tell or an external simulator failed.
#[derive(Debug, thiserror::Error)]
pub enum ExternalError {
    /// Reading or writing a file failed.
    #[error("{path}: {error}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        error: std::io::Error,
    },
    /// The database could not be read or written.
    #[error(transparent)]
    Db(#[from] DbError),
    /// An input file that is no regular file, too large, or not text (see [`crate::input`]).
    #[error(transparent)]
    Input(#[from] crate::input::InputError),
    /// Planning or applying the step failed.
    #[error(transparent)]
    Refine(#[from] RefineError),
    /// A line of an outcome file is malformed or does not belong to the step.
    #[error("{path} line {line}: {detail}")]
    BadLine {
        /// The file.
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        detail: String,
    },
    /// The outcomes answer another step than the database's next one.
    #[error("{path}: the outcomes answer step {told}, but the next step of the database (generation {generation}) is {next}: {why}")]
    Stale {
        /// The outcome file.
        path: PathBuf,
        /// The step id the outcomes carry.
        told: String,
        /// The database's generation.
        generation: u64,
        /// The step the database would ask now (or what it would do instead).
        next: String,
        /// Why they differ.
        why: String,
    },
}

/// An outcome from its flags or success field and its output, checked against `m` outputs.
fn outcome_of(
    flags: Option<u32>,
    success: Option<bool>,
    e_y: Vec<f64>,
    m: usize,
) -> Result<Outcome, String> {
    // An outcome is simulated by definition, whatever bits the simulator sent.
    let flags =
        StatusFlags(crate::plan::outcome_flags(flags, success)? & !StatusFlags::UNSIMULATED.0);
    if e_y.len() != m {
        return Err(format!(
            "e_y has {} values; the database has {m} outputs",
            e_y.len()
        ));
    }
    if let Some(i) = e_y.iter().position(|v| !v.is_finite()) {
        return Err(format!("e_y[{i}] is not finite"));
    }
    if let Some(i) = crate::db::first_unstorable(&e_y) {
        return Err(format!(
            "e_y[{i}] is {:e}, beyond the f32 range the database stores",
            e_y[i]
        ));
    }
    Ok(Outcome { flags, output: e_y })
}

/// `text` cut to at most `max` characters for a message.
fn cut(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        Some((i, _)) => format!("{}...", &text[..i]),
        None => text.to_string(),
    }
}
