//! A simulator in another process, spoken to in JSON lines over its standard input and output.

use std::io::{BufRead, BufReader, BufWriter, Write};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::Mutex;

use super::protocol::{
    SimulatorHello, SimulatorRequest, SimulatorResponse, SIMULATOR_PROTOCOL_VERSION,
};
use super::{cut, outcome_of};
use crate::db;
use crate::subtask::{ErrorAxis, Outcome, OutputAxis, Subtask, SubtaskError};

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
