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

use std::collections::HashSet;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::Mutex;

use serde::{Deserialize, Serialize};

use crate::db::{self, Contents, Database, DbError};
use crate::refine::{apply_step, budget_left, plan_step, Planned, RefineError, RefineParams, Step};
use crate::subtask::{ErrorAxis, Outcome, OutputAxis, StatusFlags, Subtask, SubtaskError};

/// The format tag of an ask file's first line.
pub const ASK_FORMAT: &str = "latticedb-ask";
/// The version of the ask/tell formats.
pub const ASK_VERSION: u32 = 1;
/// The version of the simulator protocol.
pub const SIMULATOR_PROTOCOL_VERSION: u32 = 1;

/// What an ask file is for: the first line.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AskHeader {
    /// Always [`ASK_FORMAT`].
    pub format: String,
    /// Always [`ASK_VERSION`].
    pub version: u32,
    /// The step id every outcome line must carry.
    pub step: String,
    /// The generation of the database the step was planned from.
    pub generation: u64,
    /// The refinement round and its phase (`bisect`, `search`, `fill`).
    pub round: u64,
    /// The phase.
    pub phase: String,
    /// Number of points (lines after the header); ids are `0..points`.
    pub points: usize,
    /// The database's subtask name (`latticedb simulate` runs a built-in one).
    pub subtask: String,
    /// The subtask's parameters as recorded in the database.
    pub subtask_parameters: serde_json::Value,
    /// Error axes: names, units and scales of `e_x`.
    pub error_axes: Vec<ErrorAxis>,
    /// Output axes: what `e_y` must hold.
    pub output_axes: Vec<OutputAxis>,
}

/// One point of an ask file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AskLine {
    /// The point's id within the step.
    pub id: u64,
    /// The input error to simulate, physical units.
    pub e_x: Vec<f64>,
    /// The step id (copy it into the outcome line).
    pub step: String,
}

/// One outcome told back.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TellLine {
    /// The point's id from the ask file.
    pub id: u64,
    /// The step id from the ask file.
    pub step: String,
    /// Status flags (bit 0 = success).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flags: Option<u32>,
    /// Success, for simulators without flags (give `flags` or `success`, not both).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success: Option<bool>,
    /// Output error, in the units of the database's output axes.
    pub e_y: Vec<f64>,
}

/// One point sent to a persistent simulator.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulatorRequest {
    /// A sequence number; the response must carry it back.
    pub id: u64,
    /// The input error, physical units.
    pub e_x: Vec<f64>,
}

/// A persistent simulator's answer to one [`SimulatorRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SimulatorResponse {
    /// The request's id.
    pub id: u64,
    /// Status flags (bit 0 = success).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flags: Option<u32>,
    /// Success, for simulators without flags.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub success: Option<bool>,
    /// Output error.
    pub e_y: Vec<f64>,
    /// Set instead of an outcome when the simulation itself failed; refinement stops with it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
}

/// The first line a persistent simulator receives: what it simulates.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimulatorHello {
    /// Always [`SIMULATOR_PROTOCOL_VERSION`].
    pub protocol: u32,
    /// The database's subtask name.
    pub subtask: String,
    /// Its recorded parameters.
    pub subtask_parameters: serde_json::Value,
    /// Error axes of `e_x`.
    pub error_axes: Vec<ErrorAxis>,
    /// Output axes `e_y` must hold.
    pub output_axes: Vec<OutputAxis>,
}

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

/// What an outcome line must look like, for error messages.
const TELL_LINE_HINT: &str = "(an outcome line is {\"id\": .., \"step\": .., \"flags\": .. or \"success\": true|false, \"e_y\": [..]}; NaN and infinity are not JSON: report a failed execution with its flags)";

/// The id of a step: `GENERATION-DIGEST` (digest in hex).
pub fn step_id(step: &Step) -> String {
    format!("{}-{:08x}", step.generation, step.digest())
}

fn phase_name(step: &Step) -> String {
    serde_json::to_value(step.round.phase)
        .ok()
        .and_then(|v| v.as_str().map(str::to_string))
        .unwrap_or_default()
}

/// The physical input error of a probe's scaled point.
fn physical(axes: &[ErrorAxis], point: &[f64]) -> Vec<f64> {
    axes.iter()
        .zip(point)
        .map(|(a, x)| a.to_physical(*x))
        .collect()
}

/// What [`ask`] found.
#[derive(Debug, Clone, PartialEq)]
pub enum Asked {
    /// The step's points were written; its id and point count.
    Step {
        /// The step id.
        id: String,
        /// Points written.
        points: usize,
    },
    /// Nothing left worth simulating at this tolerance.
    Converged,
    /// The budget is spent.
    BudgetSpent,
}

/// Plans the next step of refining `database` and writes its points to `out` (atomically).
/// Nothing is written when there is nothing to ask.
pub fn ask(database: &Database, params: &RefineParams, out: &Path) -> Result<Asked, ExternalError> {
    let contents = Contents::from_database(database);
    let step = match plan_step(&contents, params, budget_left(&contents, params))? {
        Planned::Step(step) => step,
        Planned::Converged => return Ok(Asked::Converged),
        Planned::BudgetSpent => return Ok(Asked::BudgetSpent),
    };
    let meta = &contents.metadata;
    let id = step_id(&step);
    let header = AskHeader {
        format: ASK_FORMAT.into(),
        version: ASK_VERSION,
        step: id.clone(),
        generation: step.generation,
        round: step.round.number,
        phase: phase_name(&step),
        points: step.probes.len(),
        subtask: meta.subtask.clone(),
        subtask_parameters: meta.subtask_parameters.clone(),
        error_axes: meta.error_axes.clone(),
        output_axes: meta.output_axes.clone(),
    };
    let mut text = serde_json::to_string(&serde_json::json!({ "ask": header }))
        .expect("an ask header serialises");
    text.push('\n');
    for (i, probe) in step.probes.iter().enumerate() {
        let line = AskLine {
            id: i as u64,
            e_x: physical(&meta.error_axes, &probe.point),
            step: id.clone(),
        };
        text.push_str(&serde_json::to_string(&line).expect("an ask line serialises"));
        text.push('\n');
    }
    db::write_bytes_atomic(out, text.as_bytes())?;
    Ok(Asked::Step {
        id,
        points: step.probes.len(),
    })
}

/// Reads the header of an ask file (for `latticedb simulate`) and its points.
pub fn read_ask(path: &Path) -> Result<(AskHeader, Vec<AskLine>), ExternalError> {
    let io = |error| ExternalError::Io {
        path: path.to_path_buf(),
        error,
    };
    let bad = |line: usize, detail: String| ExternalError::BadLine {
        path: path.to_path_buf(),
        line,
        detail,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut lines = BufReader::new(file).lines();
    let first = lines
        .next()
        .ok_or_else(|| bad(1, "empty file".into()))?
        .map_err(io)?;
    #[derive(Deserialize)]
    struct First {
        ask: AskHeader,
    }
    let header = serde_json::from_str::<First>(&first)
        .map_err(|e| bad(1, format!("not an ask header ({e})")))?
        .ask;
    if header.format != ASK_FORMAT || header.version != ASK_VERSION {
        return Err(bad(
            1,
            format!(
                "an ask file of format {:?} version {}; this build reads {ASK_FORMAT:?} version {ASK_VERSION}",
                header.format, header.version
            ),
        ));
    }
    let mut points = Vec::with_capacity(header.points.min(1 << 20));
    for (n, line) in lines.enumerate() {
        let line = line.map_err(io)?;
        if line.trim().is_empty() {
            continue;
        }
        let point: AskLine = serde_json::from_str(&line).map_err(|e| bad(n + 2, e.to_string()))?;
        if point.step != header.step || point.id != points.len() as u64 {
            return Err(bad(
                n + 2,
                "a point of another step, or out of order".into(),
            ));
        }
        points.push(point);
    }
    if points.len() != header.points {
        return Err(bad(
            points.len() + 1,
            format!("{} points of {} (a cut file?)", points.len(), header.points),
        ));
    }
    Ok((header, points))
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

/// What [`tell`] did.
#[derive(Debug, Clone, PartialEq)]
pub enum Told {
    /// A new generation landed.
    Applied {
        /// Its generation.
        generation: u64,
        /// Outcomes applied.
        outcomes: usize,
        /// Points of the step without an outcome (asked again next time).
        missing: usize,
        /// Whether the step ended a refinement round.
        round_finished: bool,
    },
    /// These outcomes were applied before: nothing changed.
    AlreadyApplied {
        /// The database's generation.
        generation: u64,
    },
}

/// The non-blank lines of an outcome file, with their 1-based numbers.
fn outcome_lines(outcomes: &Path) -> Result<Vec<(usize, String)>, ExternalError> {
    let io = |error| ExternalError::Io {
        path: outcomes.to_path_buf(),
        error,
    };
    let file = std::fs::File::open(outcomes).map_err(io)?;
    let mut lines = Vec::new();
    for (n, line) in BufReader::new(file).lines().enumerate() {
        let line = line.map_err(io)?;
        if !line.trim().is_empty() {
            lines.push((n + 1, line));
        }
    }
    Ok(lines)
}

/// The step id the first outcome line names.
fn first_step_id(outcomes: &Path, lines: &[(usize, String)]) -> Result<String, ExternalError> {
    let Some((n, line)) = lines.first() else {
        return Err(ExternalError::BadLine {
            path: outcomes.to_path_buf(),
            line: 1,
            detail: "no outcome lines".into(),
        });
    };
    #[derive(Deserialize)]
    struct Id {
        step: String,
    }
    serde_json::from_str::<Id>(line)
        .map(|i| i.step)
        .map_err(|e| ExternalError::BadLine {
            path: outcomes.to_path_buf(),
            line: *n,
            detail: format!("{e} {TELL_LINE_HINT}"),
        })
}

/// The outcomes of `lines` for the step `step` of `points` points with `m` outputs, by point.
fn read_tell(
    outcomes: &Path,
    lines: &[(usize, String)],
    step: &str,
    points: usize,
    m: usize,
) -> Result<Vec<Option<Outcome>>, ExternalError> {
    let bad = |line: usize, detail: String| ExternalError::BadLine {
        path: outcomes.to_path_buf(),
        line,
        detail,
    };
    let mut out: Vec<Option<Outcome>> = vec![None; points];
    let mut seen = HashSet::new();
    for (n, line) in lines {
        let n = *n;
        let t: TellLine =
            serde_json::from_str(line).map_err(|e| bad(n, format!("{e} {TELL_LINE_HINT}")))?;
        if t.step != step {
            return Err(bad(
                n,
                format!("step {} among outcomes of step {step}", t.step),
            ));
        }
        if t.id as usize >= points {
            return Err(bad(
                n,
                format!("id {} is not a point of the step (0..{points})", t.id),
            ));
        }
        if !seen.insert(t.id) {
            return Err(bad(n, format!("a second outcome for id {}", t.id)));
        }
        out[t.id as usize] = Some(outcome_of(t.flags, t.success, t.e_y, m).map_err(|d| bad(n, d))?);
    }
    Ok(out)
}

/// Applies the outcomes in `outcomes` to `database` (refined with `params`, the options of the
/// ask) and replaces its file atomically with the next generation.
pub fn tell(
    database: &Database,
    params: &RefineParams,
    outcomes: &Path,
) -> Result<Told, ExternalError> {
    let contents = Contents::from_database(database);
    let meta = &contents.metadata;
    let lines = outcome_lines(outcomes)?;
    let told = first_step_id(outcomes, &lines)?;
    if let Some(last) = meta.refinement.as_ref().and_then(|r| r.last_step) {
        if format!("{}-{:08x}", last.generation, last.digest) == told {
            return Ok(Told::AlreadyApplied {
                generation: meta.generation,
            });
        }
    }
    let step = match plan_step(&contents, params, budget_left(&contents, params))? {
        Planned::Step(step) => step,
        other => {
            return Err(ExternalError::Stale {
                path: outcomes.to_path_buf(),
                told,
                generation: meta.generation,
                next: match other {
                    Planned::Converged => "none (converged)".into(),
                    _ => "none (budget spent)".into(),
                },
                why: "nothing is asked at this generation with these options".into(),
            })
        }
    };
    let next = step_id(&step);
    if next != told {
        let told_generation = told.split('-').next().and_then(|g| g.parse::<u64>().ok());
        let why = match told_generation {
            Some(g) if g < meta.generation => format!(
                "they were asked at generation {g}, and the file has moved on (a stale ask)"
            ),
            Some(g) if g == meta.generation => "the ask was made with other refinement options (--max-simulations, --sigma, --tolerance, --growth must be the ask's)".into(),
            _ => "they were not asked of this database".into(),
        };
        return Err(ExternalError::Stale {
            path: outcomes.to_path_buf(),
            told,
            generation: meta.generation,
            next,
            why,
        });
    }
    let outcomes_read = read_tell(
        outcomes,
        &lines,
        &next,
        step.probes.len(),
        meta.output_axes.len(),
    )?;
    let applied = outcomes_read.iter().filter(|o| o.is_some()).count();
    if applied == 0 {
        return Err(ExternalError::BadLine {
            path: outcomes.to_path_buf(),
            line: 1,
            detail: "no outcomes".into(),
        });
    }
    let (next_contents, record) = apply_step(&contents, &step, &outcomes_read)?;
    db::write_atomic(database.path(), &next_contents)?;
    Ok(Told::Applied {
        generation: next_contents.metadata.generation,
        outcomes: applied,
        missing: step.probes.len() - applied,
        round_finished: record.is_some(),
    })
}

/// A simulator in another process, spoken to in JSON lines: started once with `sh -c CMD`, it
/// reads a [`SimulatorHello`] line, then one [`SimulatorRequest`] per point, and writes one
/// [`SimulatorResponse`] per request, in order. Its standard error passes through.
///
/// As a [`Subtask`] it stands for the database's own subtask (name, axes and parameters from the
/// file), so refinement, which checks them, runs on it unchanged. Requests are sent one at a
/// time (the protocol is a strict alternation, easy to implement in any language); a simulator
/// that wants parallelism runs its own workers behind it.
pub struct ExternalSimulator {
    name: String,
    parameters: serde_json::Value,
    error_axes: Vec<ErrorAxis>,
    output_axes: Vec<OutputAxis>,
    command: String,
    io: Mutex<Pipes>,
}

struct Pipes {
    child: Child,
    stdin: Option<BufWriter<ChildStdin>>,
    stdout: BufReader<ChildStdout>,
    next_id: u64,
    line: String,
}

impl std::fmt::Debug for ExternalSimulator {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExternalSimulator")
            .field("command", &self.command)
            .field("subtask", &self.name)
            .finish()
    }
}

impl ExternalSimulator {
    /// Starts `command` (a shell command line) as the simulator of the subtask described by
    /// `meta`, and sends it the hello line.
    pub fn start(command: &str, meta: &db::Metadata) -> Result<ExternalSimulator, SubtaskError> {
        let failed = |what: String| SubtaskError::Failed(format!("simulator `{command}`: {what}"));
        let mut child = Command::new("sh")
            .arg("-c")
            .arg(command)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .map_err(|e| failed(format!("cannot start it: {e}")))?;
        let stdin = BufWriter::new(child.stdin.take().expect("piped stdin"));
        let stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        let sim = ExternalSimulator {
            name: meta.subtask.clone(),
            parameters: meta.subtask_parameters.clone(),
            error_axes: meta.error_axes.clone(),
            output_axes: meta.output_axes.clone(),
            command: command.to_string(),
            io: Mutex::new(Pipes {
                child,
                stdin: Some(stdin),
                stdout,
                next_id: 0,
                line: String::new(),
            }),
        };
        let hello = SimulatorHello {
            protocol: SIMULATOR_PROTOCOL_VERSION,
            subtask: sim.name.clone(),
            subtask_parameters: sim.parameters.clone(),
            error_axes: sim.error_axes.clone(),
            output_axes: sim.output_axes.clone(),
        };
        {
            let mut io = sim.io.lock().unwrap_or_else(|e| e.into_inner());
            let text = serde_json::to_string(&serde_json::json!({ "hello": hello }))
                .expect("a hello serialises");
            let stdin = io.stdin.as_mut().expect("open until dropped");
            writeln!(stdin, "{text}")
                .and_then(|_| stdin.flush())
                .map_err(|e| failed(format!("it does not read its input: {e}")))?;
        }
        Ok(sim)
    }

    fn failed(&self, what: String) -> SubtaskError {
        SubtaskError::Failed(format!("simulator `{}`: {what}", self.command))
    }
}

impl Drop for ExternalSimulator {
    fn drop(&mut self) {
        let io = self.io.get_mut().unwrap_or_else(|e| e.into_inner());
        // Closing its input tells the simulator to end; give it a second, then kill it.
        if let Some(mut stdin) = io.stdin.take() {
            let _ = stdin.flush();
        }
        for _ in 0..50 {
            if let Ok(Some(_)) = io.child.try_wait() {
                return;
            }
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
        let _ = io.child.kill();
        let _ = io.child.wait();
    }
}

/// `text` cut to at most `max` characters for a message.
fn cut(text: &str, max: usize) -> String {
    match text.char_indices().nth(max) {
        Some((i, _)) => format!("{}...", &text[..i]),
        None => text.to_string(),
    }
}

impl Subtask for ExternalSimulator {
    fn name(&self) -> &str {
        &self.name
    }

    fn error_axes(&self) -> &[ErrorAxis] {
        &self.error_axes
    }

    fn output_axes(&self) -> &[OutputAxis] {
        &self.output_axes
    }

    fn parameters(&self) -> serde_json::Value {
        self.parameters.clone()
    }

    fn simulate(&self, error_m_rad: &[f64]) -> Result<Outcome, SubtaskError> {
        crate::subtask::check_error(&self.error_axes, error_m_rad)?;
        let mut guard = self.io.lock().unwrap_or_else(|e| e.into_inner());
        let io = &mut *guard;
        let id = io.next_id;
        io.next_id += 1;
        let request = SimulatorRequest {
            id,
            e_x: error_m_rad.to_vec(),
        };
        let text = serde_json::to_string(&request).expect("a request serialises");
        let stdin = io.stdin.as_mut().expect("open until dropped");
        writeln!(stdin, "{text}")
            .and_then(|_| stdin.flush())
            .map_err(|e| self.failed(format!("it stopped reading ({e})")))?;
        io.line.clear();
        let n = io
            .stdout
            .read_line(&mut io.line)
            .map_err(|e| self.failed(format!("reading its answer: {e}")))?;
        if n == 0 {
            let status = io.child.try_wait().ok().flatten();
            return Err(self.failed(match status {
                Some(s) => format!("it exited ({s}) without answering request {id}"),
                None => format!("it closed its output without answering request {id}"),
            }));
        }
        let response: SimulatorResponse = serde_json::from_str(io.line.trim()).map_err(|e| {
            self.failed(format!(
                "answer to request {id} is not a response line ({e}): {}",
                cut(io.line.trim(), 200)
            ))
        })?;
        if response.id != id {
            return Err(self.failed(format!(
                "answered id {} to request {id} (answers must come in order)",
                response.id
            )));
        }
        if let Some(error) = response.error {
            return Err(self.failed(format!("request {id} failed: {error}")));
        }
        outcome_of(
            response.flags,
            response.success,
            response.e_y,
            self.output_axes.len(),
        )
        .map_err(|d| self.failed(format!("answer to request {id}: {d}")))
    }
}

/// Serves the simulator protocol on `input` and `output` (the other end of
/// [`ExternalSimulator`]; `latticedb simulate --stdio`): reads the hello line, makes the subtask
/// it names with `make`, and answers every request. A reference implementation, and the way to
/// run a built-in subtask as an external simulator.
pub fn serve_protocol(
    make: impl FnOnce(&SimulatorHello) -> Result<Box<dyn Subtask>, String>,
    input: impl BufRead,
    mut output: impl Write,
) -> Result<(), String> {
    let mut lines = input.lines();
    let subtask = match lines.next() {
        Some(Ok(first)) => {
            #[derive(Deserialize)]
            struct First {
                hello: SimulatorHello,
            }
            let hello = serde_json::from_str::<First>(&first)
                .map_err(|e| format!("the first line must be {{\"hello\": ..}} ({e})"))?
                .hello;
            if hello.protocol != SIMULATOR_PROTOCOL_VERSION {
                return Err(format!(
                    "protocol version {}; this build speaks {SIMULATOR_PROTOCOL_VERSION}",
                    hello.protocol
                ));
            }
            make(&hello)?
        }
        Some(Err(e)) => return Err(e.to_string()),
        None => return Ok(()),
    };
    for line in lines {
        let line = line.map_err(|e| e.to_string())?;
        if line.trim().is_empty() {
            continue;
        }
        let request: SimulatorRequest =
            serde_json::from_str(&line).map_err(|e| format!("request line: {e}"))?;
        let response = match subtask.simulate(&request.e_x) {
            Ok(o) => SimulatorResponse {
                id: request.id,
                flags: Some(o.flags.0),
                success: None,
                e_y: o.output,
                error: None,
            },
            Err(e) => SimulatorResponse {
                id: request.id,
                flags: None,
                success: None,
                e_y: Vec::new(),
                error: Some(e.to_string()),
            },
        };
        let text = serde_json::to_string(&response).map_err(|e| e.to_string())?;
        writeln!(output, "{text}")
            .and_then(|_| output.flush())
            .map_err(|e| e.to_string())?;
    }
    Ok(())
}
