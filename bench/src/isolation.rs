//! `isolation`: single predictions at 1 kHz beside a loop of 512-error batches and a loop of
//! 2^22-sample success probabilities on the same daemon (the 6D/1004 star), against the same
//! prediction loop on the daemon idle, in one run: phases idle / loaded / idle. What it shows is
//! that no other request stalls a prediction (the targets: loaded p99 at most 2 ms, max at most
//! 10 ms), and what the loads themselves achieved meanwhile.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use serde_json::json;

use crate::report::{self, Summary, Target};
use crate::setup::{self, Server};
use crate::Wait;

/// Options of `isolation`.
#[derive(Debug, clap::Args)]
pub struct IsolationArgs {
    /// A short run (3 s phases instead of 15).
    #[arg(long)]
    pub quick: bool,
    /// Print JSON instead of the table.
    #[arg(long)]
    pub json: bool,
    /// The 6D database (default: the bench's 6D/1004 star, built once).
    #[arg(long)]
    pub db6: Option<PathBuf>,
    /// Points of each probability request.
    #[arg(long, default_value_t = 1 << 22)]
    pub samples: u32,
    /// How the daemon waits for requests.
    #[arg(long, value_enum, default_value = "events")]
    pub wait: Wait,
    /// Real-time priority N (SCHED_FIFO) for the daemon's prediction thread
    /// (`serve --realtime-priority N`) and for the bench's paced client and its host probes, as
    /// a robot's control loop would run (events mode; needs CAP_SYS_NICE).
    #[arg(long, value_name = "N")]
    pub realtime_priority: Option<u8>,
}

/// Runs `isolation`.
pub fn run(args: &IsolationArgs) -> Result<()> {
    let source = setup::database_6d(args.db6.as_deref())?;
    let db = setup::open_database(&source)?;
    let errors = setup::random_errors(&db, 4096, 17);
    let phase = Duration::from_secs(if args.quick { 3 } else { 15 });
    let dir = setup::TempDir::new("latticedb-bench-isolation")?;
    let name = format!("bench{}-isolation", std::process::id());
    let path = dir.path().join(format!("{name}.ldb"));
    std::fs::copy(&source, &path)?;
    let mut server_args = setup::server_args("serve-daemon", args.wait, None);
    if let Some(priority) = args.realtime_priority {
        server_args.extend(["--realtime-priority".into(), priority.to_string()]);
    }
    server_args.push(path.display().to_string());
    let _daemon = Server::start("daemon", &server_args)?;
    let client = setup::connect(&name)?;
    let rt = args.realtime_priority;
    let idle_before = Phase::run(&client, &errors, phase, rt)?;
    let loads = Loads::start(&name, &errors, args.samples)?;
    let loaded = Phase::run(&client, &errors, phase, rt)?;
    let (batches, probabilities) = loads.stop()?;
    let idle_after = Phase::run(&client, &errors, phase, rt)?;
    let (before, during, after) = (
        Summary::of(&idle_before.predictions),
        Summary::of(&loaded.predictions),
        Summary::of(&idle_after.predictions),
    );
    let targets = vec![
        Target::at_most("loaded p99 (ms)", during.p99_us / 1000.0, 2.0),
        Target::at_most("loaded max (ms)", during.max_us / 1000.0, 10.0),
    ];
    let out = json!({
        "command": "isolation",
        "database": source.display().to_string(),
        "seconds_per_phase": phase.as_secs(),
        "prediction_rate_hz": 1000,
        "wait": args.wait.name(),
        "realtime_priority": args.realtime_priority,
        "idle_before": before,
        "loaded": during,
        "idle_after": after,
        "host": {
            "idle_before": idle_before.host_json(),
            "loaded": loaded.host_json(),
            "idle_after": idle_after.host_json(),
        },
        "loads": {
            "batch_errors": 512,
            "batches_answered": batches,
            "probability_samples": args.samples,
            "probabilities_answered": probabilities,
        },
        "targets": targets,
        "unix_time_s": report::unix_time_s(),
    });
    report::emit(args.json, &out, || {
        print(
            &format!(
                "predictions at 1 kHz ({} s a phase; during the loaded phase {batches} batches \
                 of 512 and {probabilities} probabilities of {} points were answered)",
                phase.as_secs(),
                args.samples
            ),
            [&idle_before, &loaded, &idle_after],
        );
        report::print_targets(&targets);
    })
}

/// The tables of the three phases: the predictions, then the host beside them.
fn print(title: &str, phases: [&Phase; 3]) {
    let names = ["idle before", "loaded", "idle after"];
    let rows: Vec<(String, Summary)> = names
        .iter()
        .zip(phases)
        .map(|(n, p)| (n.to_string(), Summary::of(&p.predictions)))
        .collect();
    report::print_table(title, &rows);
    let host: Vec<(String, Summary)> = names
        .iter()
        .zip(phases)
        .map(|(n, p)| {
            (
                format!("{n} (steal {:.1} %)", p.steal_percent),
                Summary::of(&p.host),
            )
        })
        .collect();
    report::print_table(
        "the host meanwhile: how late a bare thread of this process on each core wakes for its \
         1 kHz timer (no daemon, no client) beside each phase, and the share of CPU time the \
         hypervisor stole",
        &host,
    );
    for (n, p) in names.iter().zip(phases) {
        let stalls = p.stalls_json();
        println!(
            "  {n}: {} predictions over {} ms, {} of them while a bare thread was as late; {} \
             bare-thread wake-ups over {} ms",
            stalls["predictions"],
            STALL.as_millis(),
            stalls["predictions_during_a_host_stall"],
            stalls["host"],
            STALL.as_millis()
        );
    }
}

/// What one phase measured: the predictions, and the host beside them.
struct Phase {
    /// The latency of each prediction.
    predictions: hdrhistogram::Histogram<u64>,
    /// How late a bare sleeping thread on each core woke for each of its 1 kHz ticks
    /// meanwhile: the host's own scheduling tail, which no daemon can be faster than.
    host: hdrhistogram::Histogram<u64>,
    /// The predictions that took longer than [`STALL`].
    prediction_stalls: Vec<Stall>,
    /// The bare threads' wake-ups later than [`STALL`].
    host_stalls: Vec<Stall>,
    /// The share of the host's CPU time its hypervisor stole during the phase (`steal` of
    /// /proc/stat), in percent; NaN where it cannot be read.
    steal_percent: f64,
}

impl Phase {
    /// Paced predictions for `duration` beside the host probes (one per core), all at
    /// real-time priority `realtime` if given.
    fn run(
        client: &latticedb_client::Client,
        errors: &[Vec<f64>],
        duration: Duration,
        realtime: Option<u8>,
    ) -> Result<Phase> {
        let steal_before = steal_ticks();
        let origin = Instant::now();
        let probes: Vec<_> = core_affinity::get_core_ids()
            .unwrap_or_default()
            .into_iter()
            .map(|core| {
                std::thread::spawn(move || {
                    core_affinity::set_for_current(core);
                    set_fifo(realtime)?;
                    host_probe(origin, duration, core.id)
                })
            })
            .collect();
        set_fifo(realtime)?;
        let predictions = paced_predictions(client, errors, origin, duration);
        reset_policy(realtime);
        let (predictions, prediction_stalls) = predictions?;
        let mut host = report::histogram();
        let mut host_stalls = Vec::new();
        for probe in probes {
            let (h, stalls) = probe
                .join()
                .map_err(|_| anyhow::anyhow!("a host probe panicked"))??;
            host.add(&h)?;
            host_stalls.extend(stalls);
        }
        let steal_percent = match (steal_before, steal_ticks()) {
            (Some(a), Some(b)) => {
                // SAFETY: sysconf reads a constant.
                let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) } as f64;
                let cores = std::thread::available_parallelism().map_or(1, |n| n.get()) as f64;
                100.0 * (b - a) as f64 / (hz * cores * origin.elapsed().as_secs_f64())
            }
            _ => f64::NAN,
        };
        Ok(Phase {
            predictions,
            host,
            steal_percent,
            prediction_stalls,
            host_stalls,
        })
    }

    /// The predictions that took over [`STALL`], and how many of them overlap in time a
    /// bare thread's wake-up that was as late (the host stalled then, not the daemon).
    fn stalls_json(&self) -> serde_json::Value {
        let overlapping = |p: &Stall| {
            self.host_stalls
                .iter()
                .any(|h| h.start_ms < p.end_ms() && p.start_ms < h.end_ms())
        };
        json!({
            "over_ms": STALL.as_secs_f64() * 1e3,
            "predictions": self.prediction_stalls.len(),
            "predictions_during_a_host_stall": self.prediction_stalls.iter().filter(|p| overlapping(p)).count(),
            "host": self.host_stalls.len(),
            "prediction_stalls": self.prediction_stalls,
            "host_stalls": self.host_stalls,
        })
    }

    fn host_json(&self) -> serde_json::Value {
        json!({
            "timer_lateness": Summary::of(&self.host),
            "steal_percent": self.steal_percent,
            "stalls": self.stalls_json(),
        })
    }
}

/// Gives the calling thread real-time priority `priority` (`SCHED_FIFO`), if given.
fn set_fifo(priority: Option<u8>) -> Result<()> {
    match priority {
        Some(priority) => latticedb::daemon::set_fifo(priority).map_err(|why| {
            anyhow::anyhow!("real-time priority {priority} for the bench's client: {why}")
        }),
        None => Ok(()),
    }
}

/// Back to the normal policy after [`set_fifo`], so that the bench's bookkeeping between
/// phases runs as any thread.
fn reset_policy(priority: Option<u8>) {
    if priority.is_some() {
        let param = libc::sched_param { sched_priority: 0 };
        // SAFETY: sched_setscheduler(0, ..) changes the calling thread's policy, reading `param`.
        unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
    }
}

/// The `steal` ticks of every core so far (the eighth number of /proc/stat's `cpu` line).
fn steal_ticks() -> Option<u64> {
    let stat = std::fs::read_to_string("/proc/stat").ok()?;
    stat.lines().next()?.split_whitespace().nth(8)?.parse().ok()
}

/// How long a wait counts as a stall: half the 10 ms bound on a prediction.
const STALL: Duration = Duration::from_millis(5);

/// A wait over [`STALL`]: when it began and how long it lasted, milliseconds from the phase's
/// start; on which core for a host probe.
#[derive(Debug, Clone, serde::Serialize)]
struct Stall {
    #[serde(skip_serializing_if = "Option::is_none")]
    core: Option<usize>,
    start_ms: f64,
    ms: f64,
}

impl Stall {
    fn end_ms(&self) -> f64 {
        self.start_ms + self.ms
    }
}

/// A thread pinned to `core` that sleeps to 1 kHz ticks (half a millisecond after the
/// predictions' own) for `duration` from `origin` and records how late it woke for each, and
/// each wake-up later than [`STALL`].
fn host_probe(
    origin: Instant,
    duration: Duration,
    core: usize,
) -> Result<(hdrhistogram::Histogram<u64>, Vec<Stall>)> {
    let mut h = report::histogram();
    let mut stalls = Vec::new();
    let started = origin + Duration::from_micros(500);
    let mut tick = 0u64;
    while origin.elapsed() < duration {
        let due = started + Duration::from_millis(tick);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let late = Instant::now().saturating_duration_since(due);
        h.record((late.as_nanos() as u64).max(1))?;
        if late > STALL {
            stalls.push(Stall {
                core: Some(core),
                start_ms: (due - origin).as_secs_f64() * 1e3,
                ms: late.as_secs_f64() * 1e3,
            });
        }
        tick += 1;
    }
    Ok((h, stalls))
}

/// One prediction every millisecond for `duration` (each request sent on its tick, so a stall
/// delays the requests behind it as a robot's control loop would see it), timed.
fn paced_predictions(
    client: &latticedb_client::Client,
    errors: &[Vec<f64>],
    started: Instant,
    duration: Duration,
) -> Result<(hdrhistogram::Histogram<u64>, Vec<Stall>)> {
    let mut h = report::histogram();
    let mut stalls = Vec::new();
    let mut tick = 0u64;
    while started.elapsed() < duration {
        let due = started + Duration::from_millis(tick);
        if let Some(wait) = due.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let t = Instant::now();
        std::hint::black_box(client.predict(&errors[tick as usize % errors.len()])?);
        let took = t.elapsed();
        h.record((took.as_nanos() as u64).max(1))?;
        if took > STALL {
            stalls.push(Stall {
                core: None,
                start_ms: (t - started).as_secs_f64() * 1e3,
                ms: took.as_secs_f64() * 1e3,
            });
        }
        tick += 1;
    }
    Ok((h, stalls))
}

/// One request of a load's loop.
type Ask = Box<dyn Fn(&latticedb_client::Client) -> Result<()> + Send>;

/// The loops of batches and probabilities, each a client of its own on a thread of its own.
struct Loads {
    stop: Arc<AtomicBool>,
    threads: Vec<std::thread::JoinHandle<Result<()>>>,
    batches: Arc<AtomicU64>,
    probabilities: Arc<AtomicU64>,
}

impl Loads {
    fn start(name: &str, errors: &[Vec<f64>], samples: u32) -> Result<Loads> {
        let stop = Arc::new(AtomicBool::new(false));
        let batches = Arc::new(AtomicU64::new(0));
        let probabilities = Arc::new(AtomicU64::new(0));
        let flat: Vec<f64> = errors.iter().take(512).flatten().copied().collect();
        let dims = errors[0].len();
        let mut covariance = vec![0.0; dims * dims];
        for i in 0..dims {
            covariance[i * dims + i] = 0.25;
        }
        let request = latticedb_client::gaussian(&vec![0.0; dims], &covariance, samples.into())?;
        // Each loop connects on its own thread (a client's ports belong to the thread that
        // opened them) and counts what it was answered.
        let spawn = |count: &Arc<AtomicU64>, ask: Ask| {
            let (stop, count, name) = (Arc::clone(&stop), Arc::clone(count), name.to_string());
            std::thread::spawn(move || {
                let client = setup::connect(&name)?;
                while !stop.load(Ordering::Relaxed) {
                    ask(&client)?;
                    count.fetch_add(1, Ordering::Relaxed);
                }
                Ok(())
            })
        };
        let threads = vec![
            spawn(
                &batches,
                Box::new(move |c| {
                    std::hint::black_box(c.predict_batch(&flat)?);
                    Ok(())
                }),
            ),
            spawn(
                &probabilities,
                Box::new(move |c| {
                    std::hint::black_box(c.success_probability(&request)?);
                    Ok(())
                }),
            ),
        ];
        Ok(Loads {
            stop,
            threads,
            batches,
            probabilities,
        })
    }

    /// Stops both loops (each finishes its request in flight) and returns what they answered.
    fn stop(self) -> Result<(u64, u64)> {
        let counts = (
            self.batches.load(Ordering::Relaxed),
            self.probabilities.load(Ordering::Relaxed),
        );
        self.stop.store(true, Ordering::Relaxed);
        for t in self.threads {
            t.join()
                .map_err(|_| anyhow::anyhow!("a load thread panicked"))??;
        }
        Ok(counts)
    }
}
