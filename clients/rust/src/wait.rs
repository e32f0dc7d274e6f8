//! How a client waits for an answer without taking the daemon's cores: [`wait`] spins, then
//! yields, then sleeps in pauses that grow with the wait ([`poll_pause`]); a batch request of
//! more than 64 errors is waited for in whichever of two ways ([`BatchWait`]) this client has
//! measured to be answered sooner on its host ([`WaitChoice`]), sleeping first for as long as
//! the daemon's recent pace suggests ([`BatchPace`]).

use std::cell::Cell;
use std::time::{Duration, Instant};

use crate::ClientError;

/// How long a waiting call busy-polls before it starts yielding its core.
pub const SPIN_FOR: Duration = Duration::from_micros(10);

/// How long a waiting call yields its core before it starts sleeping.
pub const YIELD_FOR: Duration = Duration::from_millis(2);

/// The pause between two polls of a waiting call once it sleeps.
const POLL_PAUSE: Duration = Duration::from_micros(20);

/// The longest pause between two polls: a call that has waited `w` pauses `w / 16` (so it
/// notices its answer within about 6 % of the time it took), between [`POLL_PAUSE`] and this.
const MAX_POLL_PAUSE: Duration = Duration::from_millis(1);

/// Waits for `poll` to yield: spins for up to [`SPIN_FOR`] (a predict is answered within that
/// on an idle machine), then yields the core to other threads (the daemon itself may be waiting
/// for it when many clients share few cores) up to `yield_for`, then sleeps in steps that grow
/// with the wait ([`poll_pause`]). `Timeout` after `timeout`.
pub(crate) fn wait<T, F>(
    timeout: Duration,
    yield_for: Duration,
    mut poll: F,
) -> Result<T, ClientError>
where
    F: FnMut() -> Result<Option<T>, ClientError>,
{
    let started = Instant::now();
    let mut polls = 0u32;
    loop {
        if let Some(v) = poll()? {
            return Ok(v);
        }
        polls = polls.wrapping_add(1);
        if polls % 16 != 0 {
            std::hint::spin_loop();
            continue;
        }
        let waited = started.elapsed();
        if waited > timeout {
            return Err(ClientError::Timeout(timeout));
        }
        if waited < SPIN_FOR {
            std::hint::spin_loop();
        } else if waited < yield_for {
            std::thread::yield_now();
        } else {
            std::thread::sleep(poll_pause(waited));
        }
    }
}

/// The pause after a poll of a call that has waited `waited` and sleeps: a sixteenth of that,
/// between [`POLL_PAUSE`] and [`MAX_POLL_PAUSE`].
///
/// Why it grows: every wake-up of a waiting client preempts one of the daemon's workers on a
/// host with as many cores as its pool, and a probability request computes for tens to
/// hundreds of milliseconds. A client that keeps waking at the shortest pause throughout
/// slows that compute down; one whose pause grows with its wait wakes far less often during a
/// long request, leaves the workers their cores, and still notices its answer within about
/// 6 % of the time it took.
fn poll_pause(waited: Duration) -> Duration {
    (waited / 16).clamp(POLL_PAUSE, MAX_POLL_PAUSE)
}

/// How a client waits for the answer to a batch request of more than 64 errors (smaller ones
/// are waited for as a single predict is: [`BatchWait::Yield`]).
///
/// Neither way is the faster on every host, so a client measures both ([`WaitChoice`]).
/// Sleeping first lets the daemon's workers compute undisturbed: on a host with as many cores
/// as the daemon's pool (a 2-core host), a client that yields returns to a core whenever the
/// scheduler lets it, and each return preempts one of the workers computing its batch.
/// Yielding is the faster way on a host whose short sleeps overrun (a sleep of tens of
/// microseconds that lasts a hundred or more, as on some virtual machines): there the sleeps
/// add more to each request than the preemptions cost.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum BatchWait {
    /// First sleep for half the time the daemon's recent answers suggest ([`BatchPace`],
    /// requests of at least [`PACED_BATCH`] errors), then poll, sleeping between polls.
    Sleep,
    /// Poll, yielding the core between polls for up to [`YIELD_FOR`], as a predict does.
    Yield,
}

impl BatchWait {
    /// How long a wait of this kind busy-polls and yields before it sleeps between polls.
    pub(crate) fn yield_for(self) -> Duration {
        match self {
            BatchWait::Sleep => SPIN_FOR,
            BatchWait::Yield => YIELD_FOR,
        }
    }
}

/// The fewest errors in a batch request whose wait [`WaitChoice`] chooses; smaller ones are
/// waited for as a predict is ([`BatchWait::Yield`]).
const CHOSEN_WAIT_BATCH: usize = 65;

/// Every this many requests of at least [`CHOSEN_WAIT_BATCH`] errors, a client waits the way it
/// currently finds slower ([`WaitChoice`]), so that it notices when that one becomes faster (a
/// host that got busier or quieter, another database). At most one request in this many waits
/// the slow way. A try costs more than its own request's time (where sleeps are slow, a sleep
/// slows the requests after it too), so it is rare enough that a loop of batches is as fast as
/// one that never tries, and frequent enough to follow a host whose load changes.
const TRY_OTHER_WAIT_EVERY: u32 = 256;

/// A client's first requests of at least [`CHOSEN_WAIT_BATCH`] errors wait one way and the
/// other in turn, so that neither way is judged by one request (a connection's first is slow).
const TRY_BOTH_WAITS_FIRST: u32 = 8;

/// Which [`BatchWait`] answers this client's batch requests sooner, as it has measured: the
/// time per error from the moment a request could start (it was sent, and the one before it
/// was answered) to its answer, averaged over recent requests of at least
/// [`CHOSEN_WAIT_BATCH`] errors for each way. Both ways are tried in turn first
/// ([`TRY_BOTH_WAITS_FIRST`]), then the faster one is used, and the other every
/// [`TRY_OTHER_WAIT_EVERY`] requests. Per error, so that requests of different sizes count
/// alike; a client mixing sizes compares ways on a mix, which is what it sends.
#[derive(Debug, Default)]
pub(crate) struct WaitChoice {
    /// Nanoseconds per error when sleeping and when yielding; 0 until that way was tried. Each
    /// answer moves it half the way down to a faster time, or an eighth of the way up to a
    /// slower one counted at most double, so it follows the way's faster answers: one slow
    /// request (the host busy for a moment) must not flip the choice for the
    /// [`TRY_OTHER_WAIT_EVERY`] requests until the other way is tried again.
    ns_per_error: [Cell<f64>; 2],
    /// Requests of at least [`CHOSEN_WAIT_BATCH`] errors answered.
    requests: Cell<u32>,
}

impl WaitChoice {
    fn index(wait: BatchWait) -> usize {
        match wait {
            BatchWait::Sleep => 0,
            BatchWait::Yield => 1,
        }
    }

    fn seen(&self, wait: BatchWait) -> f64 {
        self.ns_per_error[Self::index(wait)].get()
    }

    /// The faster way as measured so far: sleeping until both were tried.
    fn faster(&self) -> BatchWait {
        let (sleep, yielding) = (self.seen(BatchWait::Sleep), self.seen(BatchWait::Yield));
        if sleep > 0.0 && yielding > 0.0 && yielding < sleep {
            BatchWait::Yield
        } else {
            BatchWait::Sleep
        }
    }

    /// How to wait for a request of `n` errors without trying the slower way (a request sent
    /// again after a reconnect, which would teach nothing).
    pub(crate) fn faster_for(&self, n: usize) -> BatchWait {
        if n < CHOSEN_WAIT_BATCH {
            BatchWait::Yield
        } else {
            self.faster()
        }
    }

    /// How to wait for a request of `n` errors.
    pub(crate) fn choose(&self, n: usize) -> BatchWait {
        if n < CHOSEN_WAIT_BATCH {
            return BatchWait::Yield;
        }
        let requests = self.requests.get();
        if requests < TRY_BOTH_WAITS_FIRST {
            return if requests % 2 == 0 {
                BatchWait::Sleep
            } else {
                BatchWait::Yield
            };
        }
        let faster = self.faster();
        if requests % TRY_OTHER_WAIT_EVERY == TRY_OTHER_WAIT_EVERY - 1 {
            match faster {
                BatchWait::Sleep => BatchWait::Yield,
                BatchWait::Yield => BatchWait::Sleep,
            }
        } else {
            faster
        }
    }

    /// A request of `n` errors waited for `wait`'s way was answered `took` after it could
    /// start (requests of at least [`CHOSEN_WAIT_BATCH`] errors only).
    pub(crate) fn answered(&self, wait: BatchWait, n: usize, took: Duration) {
        if n < CHOSEN_WAIT_BATCH {
            return;
        }
        let seen = took.as_nanos() as f64 / n as f64;
        let average = &self.ns_per_error[Self::index(wait)];
        let before = average.get();
        // A request that took no time at all (a coarse clock) still marks the way as tried.
        let seen = seen.max(f64::MIN_POSITIVE);
        average.set(if before == 0.0 {
            seen
        } else if seen < before {
            before - (before - seen) / 2.0
        } else {
            before + (seen.min(2.0 * before) - before) / 8.0
        });
        self.requests.set(self.requests.get().wrapping_add(1));
    }
}

/// The shortest first sleep worth taking while a batch is computed: a sleep overruns by the
/// kernel's timer slack (50 microseconds by default), so a shorter one would not keep to its
/// time.
const MIN_BATCH_SLEEP: Duration = Duration::from_micros(50);

/// The longest first sleep while a batch is computed. A request holds at most
/// [`BATCH_CAPACITY`](latticedb_ipc_types::BATCH_CAPACITY) errors, a fraction of a millisecond
/// of the daemon's compute even in 6D on a small host, so the cap never shortens the sleep of
/// a request answered at the daemon's usual pace. It bounds what one answer that came late (a
/// daemon busy with other clients, or stalled) costs: the next request would otherwise sleep
/// half of that late time however fast the daemon is again, and the pace only halves per
/// answer from there.
const MAX_BATCH_SLEEP: Duration = Duration::from_millis(1);

/// The fewest errors in a batch request that [`BatchPace`] learns from and sleeps for. Below
/// it the daemon's fixed cost per request (its wake-up, tens of microseconds) outweighs the
/// cost per error, so a pace learned there would overstate the time of a larger batch: one
/// learned from 16 errors makes a client sleep about twice as long as a batch of 64 takes.
const PACED_BATCH: usize = 256;

/// How fast the daemon answers batches, as one client sees it: the shortest recent time per
/// error from the moment a batch could start (it was sent, and the one before it was
/// answered) to its answer.
///
/// Why: a client that waits for a batch of hundreds of errors by polling wakes every few tens
/// of microseconds, and on a host with as many cores as the daemon's pool each wake-up
/// preempts one of the daemon's workers, which slows the compute the client waits for. A
/// client that sleeps through most of that compute leaves the workers their cores, and a sleep
/// that follows the daemon's pace fits batches of every size where a fixed one does not. So
/// `predict_batch` first sleeps half the time it expects, then polls (requests of at least
/// [`PACED_BATCH`] errors). Half, and the shortest recent time: a client that overslept sees
/// a slower daemon than there is, and a pace that followed it would make it oversleep more.
#[derive(Debug, Default)]
pub(crate) struct BatchPace {
    /// Nanoseconds per error; 0 until a batch was answered.
    ns_per_error: Cell<f64>,
}

impl BatchPace {
    /// How long to sleep before polling for the answer to a batch of `n` errors that could
    /// start `waited` ago: half the expected time less `waited`, at most [`MAX_BATCH_SLEEP`],
    /// if that is worth a sleep and the batch has at least [`PACED_BATCH`] errors.
    pub(crate) fn first_sleep(&self, n: usize, waited: Duration) -> Option<Duration> {
        if n < PACED_BATCH {
            return None;
        }
        let expected = Duration::from_nanos((self.ns_per_error.get() * n as f64) as u64);
        let sleep = (expected / 2).checked_sub(waited)?.min(MAX_BATCH_SLEEP);
        (sleep >= MIN_BATCH_SLEEP).then_some(sleep)
    }

    /// A batch of `n` errors was answered `took` after it could start: the pace follows a
    /// faster answer at once and a slower one an eighth of the way (batches of at least
    /// [`PACED_BATCH`] only).
    pub(crate) fn answered(&self, n: usize, took: Duration) {
        if n < PACED_BATCH {
            return;
        }
        let seen = took.as_nanos() as f64 / n as f64;
        let pace = self.ns_per_error.get();
        self.ns_per_error.set(if pace == 0.0 || seen < pace {
            seen
        } else {
            pace + (seen - pace) / 8.0
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_pause_between_polls_grows_with_the_wait_between_its_bounds() {
        let us = Duration::from_micros;
        assert_eq!(poll_pause(Duration::ZERO), POLL_PAUSE);
        assert_eq!(poll_pause(us(200)), POLL_PAUSE);
        assert_eq!(poll_pause(us(3_200)), us(200));
        assert_eq!(poll_pause(Duration::from_millis(16)), MAX_POLL_PAUSE);
        assert_eq!(poll_pause(Duration::from_secs(5)), MAX_POLL_PAUSE);
    }

    #[test]
    fn a_client_waits_for_batches_the_way_it_measured_faster_and_tries_the_other_now_and_then() {
        let choice = WaitChoice::default();
        // Small batches yield, as a predict does; larger ones try sleeping first.
        assert_eq!(choice.choose(64), BatchWait::Yield);
        assert_eq!(choice.faster_for(65), BatchWait::Sleep);
        assert_eq!(choice.choose(65), BatchWait::Sleep);
        // One request of 512 errors with the way `choose` picks, answered in the time per error
        // that way takes (ns); returns the way.
        let request = |sleep_ns: u64, yield_ns: u64| {
            let wait = choice.choose(512);
            let ns = match wait {
                BatchWait::Sleep => sleep_ns,
                BatchWait::Yield => yield_ns,
            };
            choice.answered(wait, 512, Duration::from_nanos(512 * ns));
            wait
        };
        // The first requests alternate, starting with sleeping.
        let first: Vec<BatchWait> = (0..TRY_BOTH_WAITS_FIRST)
            .map(|_| request(1000, 500))
            .collect();
        let turns = [BatchWait::Sleep, BatchWait::Yield];
        assert!(first.iter().zip(turns.iter().cycle()).all(|(a, b)| a == b));
        // Then the faster way, and the other once in TRY_OTHER_WAIT_EVERY requests.
        let rest = TRY_OTHER_WAIT_EVERY - TRY_BOTH_WAITS_FIRST;
        let ways: Vec<BatchWait> = (0..rest).map(|_| request(1000, 500)).collect();
        assert!(ways[..rest as usize - 1]
            .iter()
            .all(|&w| w == BatchWait::Yield));
        assert_eq!(ways.last(), Some(&BatchWait::Sleep));
        assert_eq!(choice.faster_for(100), BatchWait::Yield);
        assert_eq!(choice.faster_for(16), BatchWait::Yield);
        // One slow answer (the host busy for a moment) does not flip the choice.
        assert_eq!(request(1000, 20_000), BatchWait::Yield);
        assert_eq!(request(1000, 500), BatchWait::Yield);
        // Small batches teach nothing, however slow.
        choice.answered(BatchWait::Yield, 64, Duration::from_secs(1));
        assert_eq!(request(1000, 500), BatchWait::Yield);
        // Yielding that stays slow (a host where it steals the daemon's cores) flips it, within
        // a few dozen requests; sleeping is then used, and yielding tried now and then.
        let flipped = (0..64).position(|_| request(1000, 3000) == BatchWait::Sleep);
        assert!(flipped.is_some_and(|i| i > 4), "{flipped:?}");
        let ways: Vec<BatchWait> = (0..TRY_OTHER_WAIT_EVERY)
            .map(|_| request(1000, 3000))
            .collect();
        let yields = ways.iter().filter(|&&w| w == BatchWait::Yield).count();
        assert_eq!(yields, 1);
        assert_eq!(choice.faster_for(100), BatchWait::Sleep);
    }

    #[test]
    fn a_batch_pace_sleeps_half_the_expected_time_and_follows_faster_answers_at_once() {
        let pace = BatchPace::default();
        let ms = Duration::from_millis;
        // Nothing seen yet: no sleep.
        assert_eq!(pace.first_sleep(512, Duration::ZERO), None);
        // 512 errors in 1 ms: a batch of 512 sleeps 0.5 ms less what has passed.
        pace.answered(512, ms(1));
        let sleep = |n, waited| pace.first_sleep(n, waited).map(|d| d.as_micros());
        assert_eq!(sleep(512, Duration::ZERO), Some(500));
        assert_eq!(sleep(512, Duration::from_micros(300)), Some(200));
        assert_eq!(sleep(1024, Duration::ZERO), Some(1000));
        // Not worth a sleep: past half the expected time, or shorter than the timer slack.
        assert_eq!(sleep(512, Duration::from_micros(600)), None);
        assert_eq!(sleep(512, Duration::from_micros(460)), None);
        assert_eq!(sleep(255, Duration::ZERO), None);
        // Small batches neither sleep nor teach the pace (their fixed cost dominates).
        pace.answered(16, ms(10));
        assert_eq!(sleep(512, Duration::ZERO), Some(500));
        // A slower answer (9 ms) moves the pace an eighth of the way: 2 ms per 512.
        pace.answered(512, ms(9));
        assert_eq!(sleep(512, Duration::ZERO), Some(1000));
        // A faster one is taken at once.
        pace.answered(512, Duration::from_micros(200));
        assert_eq!(sleep(512, Duration::ZERO), Some(100));
        // One answer that came late (a stalled daemon) sleeps no longer than the cap.
        let late = BatchPace::default();
        late.answered(512, Duration::from_secs(1));
        assert_eq!(late.first_sleep(512, Duration::ZERO), Some(MAX_BATCH_SLEEP));
    }
}
