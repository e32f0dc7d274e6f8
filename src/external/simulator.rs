//! A simulator in another process, spoken to in JSON lines over its standard input and output.
//!
//! The child is never trusted to behave: it runs in a process group of its own, so that
//! whatever it starts (`sh -c 'VAR=x python3 sim.py'` is a shell and a Python process) is ended
//! with it on every exit path; every answer has a deadline ([`ANSWER_TIMEOUT`] unless told
//! otherwise), so a simulator that hangs, or closes its output while it goes on running, is an
//! error and not a wait forever; and an answer line is read up to [`MAX_LINE_BYTES`], so memory
//! does not follow whatever the child writes.

use std::io::{Read, Write};
use std::os::fd::AsRawFd;
use std::os::unix::process::CommandExt;
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use super::protocol::{
    SimulatorHello, SimulatorRequest, SimulatorResponse, SIMULATOR_PROTOCOL_VERSION,
};
use super::{cut, outcome_of};
use crate::db;
use crate::input::MAX_LINE_BYTES;
use crate::subtask::{ErrorAxis, Outcome, OutputAxis, Subtask, SubtaskError};

/// How long an external simulator may take to answer one request, unless told otherwise: long
/// enough for any physics simulation of one execution, short enough that a hung simulator is
/// noticed within minutes.
pub const ANSWER_TIMEOUT: Duration = Duration::from_secs(300);

/// How long a simulator is given to end by itself once its input is closed, and again after
/// SIGTERM, before its process group is killed.
const GRACE: Duration = Duration::from_secs(1);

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
    timeout: Duration,
    io: Mutex<Pipes>,
}

struct Pipes {
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: ChildStdout,
    /// Bytes read beyond the last complete line.
    pending: Vec<u8>,
    next_id: u64,
    /// Why the exchange broke down, once it has: requests queued behind a hung or dead
    /// simulator fail at once instead of each waiting out its deadline.
    broken: Option<String>,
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
    /// `meta`, and sends it the hello line; answers are awaited for [`ANSWER_TIMEOUT`].
    pub fn start(command: &str, meta: &db::Metadata) -> Result<ExternalSimulator, SubtaskError> {
        ExternalSimulator::start_with_timeout(command, meta, ANSWER_TIMEOUT)
    }

    /// [`Self::start`] with another deadline for each answer (and for the hello to be read).
    pub fn start_with_timeout(
        command: &str,
        meta: &db::Metadata,
        timeout: Duration,
    ) -> Result<ExternalSimulator, SubtaskError> {
        let failed = |what: String| SubtaskError::Failed(format!("simulator `{command}`: {what}"));
        let mut child = Command::new("sh")
            .arg("-c")
            .arg(command)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .process_group(0)
            .spawn()
            .map_err(|e| failed(format!("cannot start it: {e}")))?;
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = child.stdout.take().expect("piped stdout");
        for fd in [stdin.as_raw_fd(), stdout.as_raw_fd()] {
            set_nonblocking(fd);
        }
        let sim = ExternalSimulator {
            name: meta.subtask.clone(),
            parameters: meta.subtask_parameters.clone(),
            error_axes: meta.error_axes.clone(),
            output_axes: meta.output_axes.clone(),
            command: command.to_string(),
            timeout,
            io: Mutex::new(Pipes {
                child,
                stdin: Some(stdin),
                stdout,
                pending: Vec::new(),
                next_id: 0,
                broken: None,
            }),
        };
        let hello = SimulatorHello {
            protocol: SIMULATOR_PROTOCOL_VERSION,
            subtask: sim.name.clone(),
            subtask_parameters: sim.parameters.clone(),
            error_axes: sim.error_axes.clone(),
            output_axes: sim.output_axes.clone(),
        };
        let text = serde_json::to_string(&serde_json::json!({ "hello": hello }))
            .expect("a hello serialises");
        let deadline = Instant::now() + timeout;
        let mut io = sim.io.lock().unwrap_or_else(|e| e.into_inner());
        io.send(&text, deadline)
            .map_err(|e| failed(format!("it does not read its input: {e}")))?;
        drop(io);
        Ok(sim)
    }

    fn failed(&self, what: String) -> SubtaskError {
        SubtaskError::Failed(format!("simulator `{}`: {what}", self.command))
    }
}

/// Why a line could not be exchanged with the child.
#[derive(Debug)]
enum Exchange {
    /// The deadline passed.
    TimedOut,
    /// Its output ended.
    Closed,
    /// A line longer than [`MAX_LINE_BYTES`].
    TooLong,
    /// The pipe failed.
    Io(std::io::Error),
}

impl std::fmt::Display for Exchange {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Exchange::TimedOut => write!(f, "no answer in time"),
            Exchange::Closed => write!(f, "its output is closed"),
            Exchange::TooLong => write!(f, "a line longer than {MAX_LINE_BYTES} bytes"),
            Exchange::Io(e) => write!(f, "{e}"),
        }
    }
}

impl Pipes {
    /// Writes `text` and a newline to the child's input by `deadline`.
    fn send(&mut self, text: &str, deadline: Instant) -> Result<(), Exchange> {
        let stdin = self.stdin.as_mut().ok_or(Exchange::Closed)?;
        let mut bytes = text.as_bytes().to_vec();
        bytes.push(b'\n');
        let mut written = 0;
        while written < bytes.len() {
            match stdin.write(&bytes[written..]) {
                Ok(0) => return Err(Exchange::Closed),
                Ok(n) => written += n,
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    wait_for(stdin.as_raw_fd(), libc::POLLOUT, deadline)?
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Exchange::Io(e)),
            }
        }
        Ok(())
    }

    /// The next line of the child's output (without its `\n`) by `deadline`.
    fn receive(&mut self, deadline: Instant) -> Result<String, Exchange> {
        let mut chunk = [0u8; 64 * 1024];
        loop {
            if let Some(end) = self.pending.iter().position(|&b| b == b'\n') {
                let line: Vec<u8> = self.pending.drain(..=end).take(end).collect();
                return Ok(String::from_utf8_lossy(&line).into_owned());
            }
            if self.pending.len() > MAX_LINE_BYTES {
                return Err(Exchange::TooLong);
            }
            match self.stdout.read(&mut chunk) {
                Ok(0) => return Err(Exchange::Closed),
                Ok(n) => self.pending.extend_from_slice(&chunk[..n]),
                Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {
                    wait_for(self.stdout.as_raw_fd(), libc::POLLIN, deadline)?
                }
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(Exchange::Io(e)),
            }
        }
    }

    /// Ends the child and everything in its process group: its input closed first (the
    /// protocol's way to end), then SIGTERM, then SIGKILL, each after [`GRACE`].
    fn end(&mut self) {
        drop(self.stdin.take());
        let group = -(self.child.id() as libc::pid_t);
        if !self.exited_within(GRACE) {
            // SAFETY: kill(2) on the process group this child leads.
            unsafe { libc::kill(group, libc::SIGTERM) };
            if !self.exited_within(GRACE) {
                let _ = self.child.kill();
            }
        }
        // What the shell started may outlive it: whatever is left of the group goes too.
        // SAFETY: as above; ESRCH when nothing is left.
        unsafe { libc::kill(group, libc::SIGKILL) };
        let _ = self.child.wait();
    }

    fn exited_within(&mut self, wait: Duration) -> bool {
        let until = Instant::now() + wait;
        loop {
            if let Ok(Some(_)) = self.child.try_wait() {
                return true;
            }
            if Instant::now() >= until {
                return false;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

/// Sets `fd` non-blocking, so that reads and writes wait only in [`wait_for`].
fn set_nonblocking(fd: i32) {
    // SAFETY: fcntl(2) on a pipe descriptor this process owns.
    unsafe {
        let flags = libc::fcntl(fd, libc::F_GETFL);
        libc::fcntl(fd, libc::F_SETFL, flags | libc::O_NONBLOCK);
    }
}

/// Waits until `fd` is ready for `events` or `deadline` passes.
fn wait_for(fd: i32, events: libc::c_short, deadline: Instant) -> Result<(), Exchange> {
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        if left.is_zero() {
            return Err(Exchange::TimedOut);
        }
        let mut poll = libc::pollfd {
            fd,
            events,
            revents: 0,
        };
        let ms = left.as_millis().clamp(1, i32::MAX as u128) as i32;
        // SAFETY: poll(2) on one pollfd that lives on the stack.
        let ready = unsafe { libc::poll(&mut poll, 1, ms) };
        if ready > 0 {
            // Readable, writable, or hung up: the read or write says which.
            return Ok(());
        }
        if ready < 0 && std::io::Error::last_os_error().kind() != std::io::ErrorKind::Interrupted {
            return Err(Exchange::Io(std::io::Error::last_os_error()));
        }
    }
}

impl Drop for ExternalSimulator {
    fn drop(&mut self) {
        self.io.get_mut().unwrap_or_else(|e| e.into_inner()).end();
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
        if let Some(why) = &io.broken {
            return Err(SubtaskError::Failed(why.clone()));
        }
        let result = self.exchange(io, error_m_rad);
        if let Err(SubtaskError::Failed(why)) = &result {
            io.broken = Some(why.clone());
        }
        result
    }
}

impl ExternalSimulator {
    /// One request and its answer.
    fn exchange(&self, io: &mut Pipes, error_m_rad: &[f64]) -> Result<Outcome, SubtaskError> {
        let id = io.next_id;
        io.next_id += 1;
        let request = SimulatorRequest {
            id,
            e_x: error_m_rad.to_vec(),
        };
        let text = serde_json::to_string(&request).expect("a request serialises");
        let deadline = Instant::now() + self.timeout;
        io.send(&text, deadline)
            .map_err(|e| self.failed(format!("it stopped reading ({e})")))?;
        let line = io.receive(deadline).map_err(|e| {
            let status = io.child.try_wait().ok().flatten();
            self.failed(match (e, status) {
                (Exchange::Closed, Some(s)) => {
                    format!("it exited ({s}) without answering request {id}")
                }
                (Exchange::Closed, None) => {
                    format!("it closed its output without answering request {id}")
                }
                (Exchange::TimedOut, _) => format!(
                    "no answer to request {id} within {:.0} s (--simulator-timeout)",
                    self.timeout.as_secs_f64()
                ),
                (e, _) => format!("reading its answer to request {id}: {e}"),
            })
        })?;
        let response: SimulatorResponse = serde_json::from_str(line.trim()).map_err(|e| {
            self.failed(format!(
                "answer to request {id} is not a response line ({e}): {}",
                cut(line.trim(), 200)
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
