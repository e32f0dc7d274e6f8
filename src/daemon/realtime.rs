//! Real-time priority for the thread that answers predictions (`serve --realtime-priority`).
//!
//! Under the normal policy a woken thread waits for the scheduler to prefer it over whatever
//! runs on the core: the daemon's own pools are niced and `SCHED_BATCH`, but the clients that
//! keep them busy, and every other program of the host, are not. On a small machine that wait
//! is the tail of a prediction's latency (bench `isolation`). A `SCHED_FIFO` thread runs the
//! moment its doorbell rings, ahead of every normal thread. Only in events mode: a spinning
//! thread at real-time priority would never yield its core.

use super::ports::Role;
use super::{DaemonConfig, DaemonError, WaitMode};

/// Checks, before anything is opened, that `priority` can be had: a valid `SCHED_FIFO`
/// priority, events mode, and the permission (tried on a thread of its own, which ends at once).
pub(super) fn check(priority: u8, wait: WaitMode) -> Result<(), DaemonError> {
    let refuse = |detail: String| DaemonError::Realtime { priority, detail };
    // SAFETY: sched_get_priority_min/max read constants of the policy.
    let (min, max) = unsafe {
        (
            libc::sched_get_priority_min(libc::SCHED_FIFO),
            libc::sched_get_priority_max(libc::SCHED_FIFO),
        )
    };
    if !(min..=max).contains(&i32::from(priority)) {
        return Err(refuse(format!("priorities run from {min} to {max}")));
    }
    if wait == WaitMode::Spin {
        return Err(refuse(
            "only in events mode (--wait events): a spinning thread at real-time priority would \
             keep its core from every other thread"
                .into(),
        ));
    }
    std::thread::scope(|s| s.spawn(|| set_fifo(priority)).join())
        .unwrap_or_else(|_| Err("the trial thread panicked".into()))
        .map_err(refuse)
}

/// Gives the calling thread `config`'s real-time priority if it answers predictions.
pub(super) fn apply(role: Role, config: &DaemonConfig) -> Result<(), DaemonError> {
    match (role, config.realtime_priority) {
        (Role::Cheap, Some(priority)) => {
            set_fifo(priority).map_err(|detail| DaemonError::Realtime { priority, detail })
        }
        _ => Ok(()),
    }
}

/// `SCHED_FIFO` at `priority` for the calling thread, or why not (with a hint). Public for
/// the threads of a client that would run as the daemon's prediction thread does (the bench's
/// paced client).
pub fn set_fifo(priority: u8) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: sched_setscheduler(0, ..) changes the calling thread's policy and reads only
    // `param`; a failure changes nothing.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        return Ok(());
    }
    let error = std::io::Error::last_os_error();
    Err(match error.raw_os_error() {
        Some(libc::EPERM) => format!(
            "{error}; it needs CAP_SYS_NICE (e.g. `setcap cap_sys_nice+ep` on the binary, or \
             systemd's AmbientCapabilities) or a real-time limit of at least {priority} \
             (`ulimit -r`, LimitRTPRIO=)"
        ),
        _ => error.to_string(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn priorities_out_of_range_and_spin_mode_are_refused() {
        let e = check(0, WaitMode::Events).unwrap_err().to_string();
        assert!(e.contains("priorities run from 1 to 99"), "{e}");
        let e = check(100, WaitMode::Events).unwrap_err().to_string();
        assert!(e.contains("priorities run from"), "{e}");
        let e = check(10, WaitMode::Spin).unwrap_err().to_string();
        assert!(e.contains("only in events mode"), "{e}");
    }

    /// Either the priority is granted (the test runs as root or with CAP_SYS_NICE), and the
    /// trial thread had it, or the refusal says what is needed.
    #[test]
    fn the_permission_is_tried_and_a_refusal_names_what_is_needed() {
        match check(10, WaitMode::Events) {
            Ok(()) => {
                let policy = std::thread::spawn(|| {
                    set_fifo(10).unwrap();
                    // SAFETY: sched_getscheduler(0) reads the calling thread's policy.
                    unsafe { libc::sched_getscheduler(0) }
                })
                .join()
                .unwrap();
                assert_eq!(policy, libc::SCHED_FIFO);
            }
            Err(e) => assert!(e.to_string().contains("CAP_SYS_NICE"), "{e}"),
        }
    }
}
