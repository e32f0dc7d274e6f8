//! Latency of many clients at once, each a robot's control loop: a thread with its own
//! connection sending one predict request per control period.

use std::sync::{Arc, Barrier};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use anyhow::Result;
use hdrhistogram::Histogram;
use latticedb::db::Database;
use serde_json::{json, Value};

use crate::report::{self, Summary};
use crate::setup;

/// The numbers of clients measured, one level after the other.
const LEVELS: [usize; 4] = [1, 4, 16, 32];

/// How long each client waits for the daemon, to connect and for each answer (all 32 connect at
/// once).
const TIMEOUT: Duration = Duration::from_secs(60);

/// How each client sends during a level.
#[derive(Clone, Copy)]
struct Pace {
    /// Timed, after the warm-up.
    duration: Duration,
    /// Untimed, at the start of the level.
    warm: Duration,
    /// Between one request's start and the next's.
    period: Duration,
}

/// Latency of 1, 4, 16 and 32 clients. All 32 connect first and stay connected; each level
/// runs the first N of them. Connecting and disconnecting is not what is measured: a
/// disconnecting client costs the daemon CPU time on each of its services (docs/method.md,
/// "iceoryx2"), which would land in the next level's figures.
pub fn concurrent(db: &Database, name: &str, quick: bool, period_us: u64) -> Result<Value> {
    let pace = Pace {
        duration: Duration::from_millis(if quick { 600 } else { 4000 }),
        warm: Duration::from_millis(100),
        period: Duration::from_micros(period_us.max(1)),
    };
    let errors = Arc::new(setup::random_errors(db, 4096, 9));
    let total = LEVELS[LEVELS.len() - 1];
    let barrier = Arc::new(Barrier::new(total));
    let handles: Vec<_> = (0..total)
        .map(|c| spawn_client(c, name, &errors, &barrier, pace))
        .collect();
    let merged = merge(handles)?;
    let single_p99 = Summary::of(&merged[0]).p99_us;
    let levels: Vec<Value> = LEVELS
        .iter()
        .zip(&merged)
        .map(|(clients, h)| {
            let summary = Summary::of(h);
            json!({
                "clients": clients,
                "latency": summary,
                "requests_per_s": summary.count as f64 / pace.duration.as_secs_f64(),
                "p99_ratio_to_single": summary.p99_us / single_p99,
            })
        })
        .collect();
    Ok(json!({"period_us": period_us, "levels": levels}))
}

/// Client `c`'s thread: connects, then at every level meets the others at a barrier, sends if
/// it is among the level's clients, and meets them again; its histogram per level.
fn spawn_client(
    c: usize,
    name: &str,
    errors: &Arc<Vec<Vec<f64>>>,
    barrier: &Arc<Barrier>,
    pace: Pace,
) -> JoinHandle<Result<Vec<Histogram<u64>>>> {
    let (name, errors, barrier) = (name.to_string(), Arc::clone(errors), Arc::clone(barrier));
    std::thread::spawn(move || {
        let client = latticedb_client::Client::connect_with_timeout(&name, TIMEOUT);
        // Everyone reaches every barrier, even after a failed connection or request.
        let mut histograms = Vec::new();
        let mut failure = None;
        for clients in LEVELS {
            barrier.wait();
            let mut h = report::histogram();
            if let (Ok(client), true, None) = (&client, c < clients, &failure) {
                failure = paced_requests(client, &errors, c, pace, &mut h)?;
            }
            histograms.push(h);
            barrier.wait();
        }
        client?;
        match failure {
            Some(e) => Err(e),
            None => Ok(histograms),
        }
    })
}

/// Client `c`'s requests of one level, one per period (at once when it is late), starting at
/// its own place among the errors, timed into `h` after the warm-up. `Ok(Some(e))`: a request
/// failed and the client stops sending; `Err`: a time did not fit the histogram.
fn paced_requests(
    client: &latticedb_client::Client,
    errors: &[Vec<f64>],
    c: usize,
    pace: Pace,
    h: &mut Histogram<u64>,
) -> Result<Option<anyhow::Error>> {
    let began = Instant::now();
    let mut next = began;
    let mut j = c * 97;
    while began.elapsed() < pace.duration + pace.warm {
        let t = Instant::now();
        match client.predict(&errors[j % errors.len()]) {
            Ok(p) => {
                std::hint::black_box(p);
            }
            Err(e) => return Ok(Some(anyhow::anyhow!("client {c}: {e}"))),
        }
        let ns = t.elapsed().as_nanos() as u64;
        if began.elapsed() > pace.warm {
            h.record(ns.max(1))?;
        }
        j += 1;
        next += pace.period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        } else {
            next = now;
        }
    }
    Ok(None)
}

/// Every client's histograms merged per level; a failed client's error (the first in client
/// order) is the error.
fn merge(handles: Vec<JoinHandle<Result<Vec<Histogram<u64>>>>>) -> Result<Vec<Histogram<u64>>> {
    let mut merged: Vec<_> = LEVELS.iter().map(|_| report::histogram()).collect();
    for h in handles {
        let per_level = h
            .join()
            .map_err(|_| anyhow::anyhow!("a client thread panicked"))??;
        for (m, h) in merged.iter_mut().zip(&per_level) {
            m.add(h)?;
        }
    }
    Ok(merged)
}
