//! Work handed from the prediction thread to the batch pool through no lock the two share.
//!
//! Handing a job to a rayon pool from outside it wakes a sleeping worker under that worker's
//! own mutex, which the worker holds while it goes to sleep. A worker runs at a low priority
//! (`SCHED_BATCH`, nice 10), so on a busy host it can be preempted holding that mutex, and
//! the serving thread that wakes it then waits until the scheduler returns to the worker: tens
//! of milliseconds for a prediction that costs microseconds, and whatever priority the serving
//! thread has (`serve --realtime-priority`: a priority inversion). So the serving thread only
//! pushes the job on a channel (lock-free for a sender while nobody waits on it) and writes a
//! byte to a socket; a dispatcher thread of its own, which sleeps in the kernel on that socket,
//! drains the channel into the pool.

use std::io::{Read, Write};
use std::os::unix::net::UnixStream;
use std::sync::mpsc::{channel, Receiver, Sender};
use std::sync::Arc;

/// A job for the pool.
type Job = Box<dyn FnOnce() + Send>;

/// The serving threads' side of the handoff; the dispatcher ends when every clone is dropped.
pub(crate) struct Handoff {
    jobs: Sender<Job>,
    bell: UnixStream,
}

impl Handoff {
    /// A handoff into `pool`, its dispatcher thread named `name`.
    pub(super) fn new(pool: Arc<rayon::ThreadPool>, name: &str) -> std::io::Result<Handoff> {
        let (bell, rung) = UnixStream::pair()?;
        bell.set_nonblocking(true)?;
        let (jobs, queue) = channel();
        std::thread::Builder::new()
            .name(name.into())
            .spawn(move || dispatch(&pool, rung, &queue))?;
        Ok(Handoff { jobs, bell })
    }

    /// Hands `job` to the pool without waiting for anything.
    pub(crate) fn spawn(&self, job: impl FnOnce() + Send + 'static) {
        if self.jobs.send(Box::new(job)).is_ok() {
            // A full socket means the dispatcher has bytes to read still: it will drain the
            // channel, this job with it.
            let _ = (&self.bell).write(&[1]);
        }
    }
}

/// The dispatcher: sleeps on the socket; at each byte, moves every job on the channel into the
/// pool (each job is on the channel before its byte is written, so none is left behind).
fn dispatch(pool: &rayon::ThreadPool, mut rung: UnixStream, queue: &Receiver<Job>) {
    let mut bytes = [0u8; 64];
    loop {
        match rung.read(&mut bytes) {
            Ok(0) => break,
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(_) => break,
        }
        while let Ok(job) = queue.try_recv() {
            pool.spawn(job);
        }
    }
    while let Ok(job) = queue.try_recv() {
        pool.spawn(job);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};

    /// Every job handed over runs, from several threads at once and faster than the dispatcher
    /// reads (the socket fills), and the dispatcher ends with its handoff.
    #[test]
    fn every_job_handed_over_runs() {
        let pool = Arc::new(
            rayon::ThreadPoolBuilder::new()
                .num_threads(2)
                .build()
                .unwrap(),
        );
        let handoff = Arc::new(Handoff::new(Arc::clone(&pool), "test-dispatch").unwrap());
        let done = Arc::new(AtomicUsize::new(0));
        std::thread::scope(|s| {
            for _ in 0..4 {
                let (handoff, done) = (Arc::clone(&handoff), Arc::clone(&done));
                s.spawn(move || {
                    for _ in 0..50_000 {
                        let done = Arc::clone(&done);
                        handoff.spawn(move || {
                            done.fetch_add(1, Ordering::Relaxed);
                        });
                    }
                });
            }
        });
        let started = std::time::Instant::now();
        while done.load(Ordering::Relaxed) < 200_000 {
            assert!(
                started.elapsed().as_secs() < 60,
                "{} ran",
                done.load(Ordering::Relaxed)
            );
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        drop(handoff);
    }
}
