//! The daemon's compute pools, by cost, so that no request waits behind a more expensive one:
//! batches on a pool of their own at a lower scheduling priority than the serving threads,
//! success probabilities on a pool at a lower one still. The cheap serving thread (info,
//! predict) computes predictions itself, hands batches to their pool without waiting for them
//! ([`super::batches`]) and runs at normal priority, so whatever the pools compute, the
//! scheduler runs it at once when a prediction arrives. (The background refinement's threads
//! run at the lowest priority, below both.)

use std::sync::Arc;

use super::handoff::Handoff;
use super::DaemonError;

/// The nice value of the batch pool's threads: below the serving threads, so that a prediction
/// arriving while a batch computes is answered at once.
const BATCH_NICE: i32 = 10;

/// The nice value of the probability pool's threads: below every serving thread and batch,
/// above the background refinement (19).
const PROBABILITY_NICE: i32 = 15;

/// Lowers the calling thread's scheduling priority by `increment` (on Linux `nice(2)` applies
/// to the calling thread only).
pub(super) fn lower_priority(increment: i32) {
    // SAFETY: nice(2) has no memory effects; a failure leaves the priority as it was.
    unsafe {
        libc::nice(increment);
    }
}

/// Marks the calling thread as a compute thread (`SCHED_BATCH`, at `nice`): the scheduler
/// treats it as CPU-bound, so that when it wakes for a new task it never preempts the running
/// thread (a serving thread, say) but waits for its turn. On failure it keeps the normal
/// policy, at `nice` all the same.
fn become_compute_thread(nice: i32) {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler(0, ..) changes the calling thread's policy and reads only
    // `param`; a failure changes nothing.
    unsafe {
        libc::sched_setscheduler(0, libc::SCHED_BATCH, &param);
    }
    lower_priority(nice);
}

/// The two pools.
pub(crate) struct Pools {
    /// Batches of predictions, handed over through [`Handoff`] (never spawned on directly by
    /// a serving thread).
    pub(crate) batch: Handoff,
    /// Success probabilities.
    pub(crate) probability: rayon::ThreadPool,
}

impl Pools {
    /// Pools of one thread per core each.
    pub(super) fn new() -> Result<Arc<Pools>, DaemonError> {
        let threads = std::thread::available_parallelism().map_or(2, |n| n.get());
        let build = |name: &'static str, nice: i32| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .thread_name(move |i| format!("latticedb-{name}-{i}"))
                .start_handler(move |_| become_compute_thread(nice))
                .build()
                .map_err(|e| DaemonError::System {
                    context: "starting a compute pool",
                    source: std::io::Error::other(e),
                })
        };
        let batch = Arc::new(build("batch", BATCH_NICE)?);
        let batch =
            Handoff::new(batch, "latticedb-dispatch").map_err(|source| DaemonError::System {
                context: "starting the batch dispatcher",
                source,
            })?;
        Ok(Arc::new(Pools {
            batch,
            probability: build("probability", PROBABILITY_NICE)?,
        }))
    }
}
