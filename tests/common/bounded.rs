//! The binary run as an attacker's input would run it: in a process group of its own, under a
//! deadline (the whole group is killed at it, so a test that finds a hang fails instead of
//! hanging), with its peak memory read back from the kernel, and with a check that it left no
//! process behind.

use std::ffi::OsStr;
use std::os::unix::process::CommandExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use super::bin;

/// How a bounded run ended.
#[derive(Debug)]
pub struct Bounded {
    /// The exit code (`None`: killed by a signal, the deadline's or its own).
    pub code: Option<i32>,
    /// Its standard error.
    pub stderr: String,
    /// Its peak resident memory, kilobytes (the kernel's `ru_maxrss`, or the child's own
    /// `VmHWM` where that may be the test process's: see [`bounded`]).
    pub max_rss_kb: i64,
    /// How long it ran.
    pub elapsed: Duration,
    /// Whether the deadline killed it.
    pub timed_out: bool,
    /// Whether processes of its group were still alive after it exited.
    pub left_behind: bool,
}

impl Bounded {
    /// The run failed by itself, in time, with a message containing `expected`, no more than
    /// `max_rss_mb` of memory and nothing left running: what every refusal must look like.
    pub fn refused(&self, expected: &str, max_rss_mb: i64) -> &Self {
        assert!(!self.timed_out, "hung: {self:?}");
        assert!(
            matches!(self.code, Some(c) if c != 0),
            "not a clean failure: {self:?}"
        );
        assert!(
            self.stderr.contains(expected),
            "expected {expected:?} in: {}",
            self.stderr
        );
        assert!(
            self.max_rss_kb < max_rss_mb * 1024,
            "{} KB of memory: {self:?}",
            self.max_rss_kb
        );
        assert!(!self.left_behind, "left processes behind: {self:?}");
        self
    }
}

/// Runs `latticedb` with `args` and standard input from `stdin` (`None`: empty), killing its
/// whole process group at `limit`.
pub fn bounded<S: AsRef<OsStr>>(args: &[S], stdin: Option<Stdio>, limit: Duration) -> Bounded {
    let stderr_file = tempfile::NamedTempFile::new().unwrap();
    let child = Command::new(bin())
        .args(args)
        .stdin(stdin.unwrap_or_else(Stdio::null))
        .stdout(Stdio::null())
        .stderr(stderr_file.reopen().unwrap())
        .process_group(0)
        .spawn()
        .unwrap();
    let pid = child.id() as libc::pid_t;
    // The kernel's `ru_maxrss` counts the memory the child had before its exec, and a child
    // spawned with vfork or forked shares or copies this test process's: a parallel test that
    // needs a few hundred megabytes then shows in every child. So the child's own peak is
    // also read from /proc (after its exec), and used where `ru_maxrss` is no more than this
    // process's own peak.
    let inherited = high_water_kb(std::process::id() as libc::pid_t).unwrap_or(i64::MAX);
    let mut own_peak = 0;
    let started = Instant::now();
    let mut timed_out = false;
    // Reaped here with wait4(2), which gives this child's own resource use (its peak memory).
    let (mut status, mut usage) = (0, unsafe { std::mem::zeroed::<libc::rusage>() });
    loop {
        // SAFETY: wait4(2) on the test's own child, into values on the stack.
        let reaped = unsafe { libc::wait4(pid, &mut status, libc::WNOHANG, &mut usage) };
        if reaped == pid {
            break;
        }
        if let Some(kb) = high_water_kb(pid) {
            own_peak = own_peak.max(kb);
        }
        if started.elapsed() > limit && !timed_out {
            timed_out = true;
            // SAFETY: kill(2) on the test's own child's process group.
            unsafe { libc::kill(-pid, libc::SIGKILL) };
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    drop(child);
    let elapsed = started.elapsed();
    let code = libc::WIFEXITED(status).then(|| libc::WEXITSTATUS(status));
    let max_rss_kb = if usage.ru_maxrss <= inherited {
        own_peak
    } else {
        usage.ru_maxrss
    };
    std::thread::sleep(Duration::from_millis(100));
    // SAFETY: signal 0 only asks whether any process of the group is alive.
    let left_behind = unsafe { libc::kill(-pid, 0) } == 0;
    if left_behind {
        // SAFETY: as above; the test fails, but leaves nothing running either.
        unsafe { libc::kill(-pid, libc::SIGKILL) };
    }
    Bounded {
        code,
        stderr: std::fs::read_to_string(stderr_file.path()).unwrap_or_default(),
        max_rss_kb,
        elapsed,
        timed_out,
        left_behind,
    }
}

/// The peak resident memory of process `pid` (`VmHWM` of /proc/PID/status), kilobytes; `None`
/// once it has exited.
fn high_water_kb(pid: libc::pid_t) -> Option<i64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    line.split_whitespace().nth(1)?.parse().ok()
}
