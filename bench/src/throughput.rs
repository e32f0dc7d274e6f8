//! `throughput`: batch predict through the daemon at growing batch sizes, success-probability
//! integration (interpolant evaluations per second, QMC and directional), many concurrent
//! clients at a robot's control rate, and database build speed (Rapier episodes per second).

use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use latticedb::db::Database;
use latticedb::integrate::{self, Density, Estimator, Gaussian, IntegrationParams};
use latticedb::predict::{PredictError, Prediction, Predictor, Verdict};
use latticedb::subtask::rapier::grasp::Grasp;
use latticedb::subtask::rapier::place::Place;
use latticedb::subtask::rapier::ErrorSpace;
use latticedb::subtask::Subtask;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde_json::{json, Value};

use crate::report::{self, Summary, Target};
use crate::setup::{self, Server};

/// Options of `throughput`.
#[derive(Debug, clap::Args)]
pub struct ThroughputArgs {
    /// A short run (well under a minute).
    #[arg(long)]
    pub quick: bool,
    /// Print JSON instead of the tables.
    #[arg(long)]
    pub json: bool,
    /// The 6D database (default: a 6D/1004 star database built once into target/bench).
    #[arg(long)]
    pub db6: Option<PathBuf>,
    /// Control period of each concurrent client, microseconds (1000: a 1 kHz robot loop).
    #[arg(long, default_value_t = 1000)]
    pub client_period_us: u64,
}

/// Runs `throughput`.
pub fn run(args: &ThroughputArgs) -> Result<()> {
    let db6 = setup::database_6d(args.db6.as_deref())?;
    let db = Database::open(&db6).with_context(|| format!("opening {}", db6.display()))?;
    let threads = rayon::current_num_threads();

    // One daemon (events mode, not pinned: batches use both cores) for batches and clients.
    let dir = std::env::temp_dir().join(format!("latticedb-bench-tp-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let name = format!("bench{}-tp-6d", std::process::id());
    let link = dir.join(format!("{name}.ldb"));
    let _ = std::fs::remove_file(&link);
    std::os::unix::fs::symlink(std::fs::canonicalize(&db6)?, &link)?;
    let result = (|| -> Result<Value> {
        let mut daemon = Server::start(
            "daemon",
            &[
                "serve-daemon".into(),
                "--wait".into(),
                "events".into(),
                link.display().to_string(),
            ],
        )?;
        let client =
            latticedb_client::Client::connect_with_timeout(&name, Duration::from_secs(30))?;
        let batch = batch_rates(&db, &client, args.quick)?;
        let probability = probability_rates(&db, args.quick, threads)?;
        let concurrent = concurrent_clients(&db, &name, args.quick, args.client_period_us)?;
        daemon.check_alive()?;
        drop(client);
        drop(daemon);
        let build = build_rates(args.quick)?;
        let rate_at = |n: u64| {
            batch["daemon"]
                .as_array()
                .and_then(|rows| rows.iter().find(|r| r["batch"] == n))
                .and_then(|r| r["predictions_per_s"].as_f64())
                .unwrap_or(f64::NAN)
        };
        let level = |n: u64| {
            concurrent["levels"]
                .as_array()
                .and_then(|rows| rows.iter().find(|r| r["clients"] == n))
                .and_then(|r| r["p99_ratio_to_single"].as_f64())
                .unwrap_or(f64::NAN)
        };
        let per_core = |e: &str| {
            probability[e]["evaluations_per_s_per_core"]
                .as_f64()
                .unwrap_or(f64::NAN)
        };
        let targets = vec![
            Target::at_least(
                "batch predict of 1024 (6D), predictions/s",
                rate_at(1024),
                5e6,
            ),
            Target::at_least(
                "batch predict in process, all threads (6D), predictions/s",
                batch["in_process_all_threads_per_s"]
                    .as_f64()
                    .unwrap_or(f64::NAN),
                8e6,
            ),
            Target::at_least("QMC evaluations/s per core (6D)", per_core("qmc"), 4e6),
            Target::at_least(
                "directional evaluations/s per core (6D)",
                per_core("directional"),
                8e6,
            ),
            Target::at_most("32 clients: p99 / single-client p99", level(32), 10.0),
        ];
        Ok(json!({
            "command": "throughput",
            "unix_time_s": std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0),
            "quick": args.quick,
            "threads": threads,
            "database": {"path": db6.display().to_string(), "dims": db.dims(), "directions": db.direction_count()},
            "batch_predict": batch,
            "success_probability": probability,
            "concurrent_clients": concurrent,
            "build": build,
            "targets": targets,
        }))
    })();
    let _ = std::fs::remove_dir_all(&dir);
    let out = result?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_tables(&out);
    }
    Ok(())
}

fn print_tables(out: &Value) {
    print_rates(out);
    let targets: Vec<Target> = out["targets"]
        .as_array()
        .into_iter()
        .flatten()
        .map(|t| Target {
            name: t["name"].as_str().unwrap_or("").to_string(),
            target: t["target"].as_str().unwrap_or("").to_string(),
            value: t["value"].as_f64().unwrap_or(f64::NAN),
            met: t["met"].as_bool().unwrap_or(false),
        })
        .collect();
    report::print_targets(&targets);
}

fn print_rates(out: &Value) {
    println!(
        "batch predict through the daemon (6D, {} directions)",
        out["database"]["directions"]
    );
    println!(
        "  {:>6} {:>14} {:>12}",
        "batch", "predictions/s", "us/batch"
    );
    for row in out["batch_predict"]["daemon"]
        .as_array()
        .into_iter()
        .flatten()
    {
        println!(
            "  {:>6} {:>14.0} {:>12.1}",
            row["batch"],
            row["predictions_per_s"].as_f64().unwrap_or(0.0),
            row["us_per_batch"].as_f64().unwrap_or(0.0)
        );
    }
    let b = &out["batch_predict"];
    println!(
        "  in process (predict_batch): {:.0}/s on 1 thread, {:.0}/s on {} threads; one \
         predict_into per error: {:.0}/s on 1 thread",
        b["in_process_1_thread_per_s"].as_f64().unwrap_or(0.0),
        b["in_process_all_threads_per_s"].as_f64().unwrap_or(0.0),
        out["threads"],
        b["in_process_single_calls_1_thread_per_s"]
            .as_f64()
            .unwrap_or(0.0),
    );
    println!("\nsuccess probability (6D Gaussian, in process)");
    for (k, v) in out["success_probability"].as_object().into_iter().flatten() {
        println!(
            "  {:<12} {:>10} samples  {:>12.0} evaluations/s  {:>12.0} per core  {:.3} s",
            k,
            v["samples"],
            v["evaluations_per_s"].as_f64().unwrap_or(0.0),
            v["evaluations_per_s_per_core"].as_f64().unwrap_or(0.0),
            v["elapsed_s"].as_f64().unwrap_or(0.0)
        );
    }
    println!(
        "\nconcurrent clients (one thread each, a request every {} us)",
        out["concurrent_clients"]["period_us"]
    );
    println!(
        "  {:>7} {:>9} {:>9} {:>9} {:>10} {:>11}",
        "clients", "p50 us", "p99 us", "p99.9 us", "requests", "p99 ratio"
    );
    for row in out["concurrent_clients"]["levels"]
        .as_array()
        .into_iter()
        .flatten()
    {
        println!(
            "  {:>7} {:>9.1} {:>9.1} {:>9.1} {:>10} {:>11.2}",
            row["clients"],
            row["latency"]["p50_us"].as_f64().unwrap_or(0.0),
            row["latency"]["p99_us"].as_f64().unwrap_or(0.0),
            row["latency"]["p999_us"].as_f64().unwrap_or(0.0),
            row["latency"]["count"],
            row["p99_ratio_to_single"].as_f64().unwrap_or(0.0)
        );
    }
    println!("\ndatabase build (Rapier episodes, 6D pose errors)");
    for row in out["build"].as_array().into_iter().flatten() {
        println!(
            "  {:<6} {} thread(s): {:>7.1} episodes/s ({} episodes)",
            row["subtask"].as_str().unwrap_or(""),
            row["threads"],
            row["episodes_per_s"].as_f64().unwrap_or(0.0),
            row["episodes"]
        );
    }
}

/// Predictions per second through the daemon's batch service, and in process for reference.
fn batch_rates(db: &Database, client: &latticedb_client::Client, quick: bool) -> Result<Value> {
    let window = Duration::from_millis(if quick { 150 } else { 1000 });
    let errors: Vec<f64> = setup::random_errors(db, 4096, 7)
        .into_iter()
        .flatten()
        .collect();
    let k = db.dims();
    let mut rows = Vec::new();
    for n in [1usize, 4, 16, 64, 256, 1024, 4096] {
        let slice = &errors[..n * k];
        client.predict_batch(slice)?; // warm-up (also grows the shared-memory pools)
        let started = Instant::now();
        let mut reps = 0usize;
        while reps < 3 || started.elapsed() < window {
            std::hint::black_box(client.predict_batch(slice)?);
            reps += 1;
        }
        let s = started.elapsed().as_secs_f64();
        rows.push(json!({
            "batch": n,
            "predictions_per_s": (n * reps) as f64 / s,
            "us_per_batch": s * 1e6 / reps as f64,
        }));
    }
    let predictor = Predictor::new(db);
    let m = db.output_dims();
    // In process, the rows of the 4096 errors through `predict_batch` (the daemon's path: cell
    // searches interleaved a group at a time) in chunks of 256, on one thread or on all; and
    // one `predict_into` call per error on one thread, for comparison.
    const CHUNK: usize = 256;
    let batch_chunk =
        |chunk: &[f64], e_y: &mut Vec<f64>, out: &mut Vec<Result<Prediction, PredictError>>| {
            let n = chunk.len() / k;
            e_y.resize(n * m, 0.0);
            out.resize_with(n, || Err(PredictError::NonFinite { index: 0 }));
            predictor
                .predict_batch(chunk, e_y, out)
                .expect("buffers sized for the chunk");
            std::hint::black_box(&out);
        };
    let rows_in = errors.len() / k;
    let timed = |how: InProcess| -> f64 {
        let started = Instant::now();
        let mut done = 0usize;
        while done < 3 * rows_in || started.elapsed() < window {
            match how {
                InProcess::AllThreads => errors.par_chunks(CHUNK * k).for_each_init(
                    || (Vec::new(), Vec::new()),
                    |(e_y, out), chunk| batch_chunk(chunk, e_y, out),
                ),
                InProcess::OneThread => {
                    let (mut e_y, mut out) = (Vec::new(), Vec::new());
                    for chunk in errors.chunks(CHUNK * k) {
                        batch_chunk(chunk, &mut e_y, &mut out);
                    }
                }
                InProcess::SingleCalls => {
                    let mut e_y = vec![0.0; m];
                    for e in errors.chunks_exact(k) {
                        let _ = std::hint::black_box(predictor.predict_into(e, &mut e_y));
                    }
                }
            }
            done += rows_in;
        }
        done as f64 / started.elapsed().as_secs_f64()
    };
    Ok(json!({
        "daemon": rows,
        "in_process_1_thread_per_s": timed(InProcess::OneThread),
        "in_process_all_threads_per_s": timed(InProcess::AllThreads),
        "in_process_single_calls_1_thread_per_s": timed(InProcess::SingleCalls),
    }))
}

/// How the in-process batch rate is measured.
#[derive(Clone, Copy)]
enum InProcess {
    /// `predict_batch` on one thread.
    OneThread,
    /// `predict_batch` on chunks spread over the rayon pool.
    AllThreads,
    /// One `predict_into` per error, one thread.
    SingleCalls,
}

/// Timed runs of each success-probability estimate; the median is reported.
const PROBABILITY_RUNS: usize = 5;

/// Interpolant evaluations per second of both estimators, for a Gaussian that keeps most of
/// its mass inside the sampled region.
fn probability_rates(db: &Database, quick: bool, threads: usize) -> Result<Value> {
    let k = db.dims();
    let predictor = Predictor::new(db);
    let sigma: Vec<f64> = db
        .scales()
        .iter()
        .map(|s| 0.3 * db.max_radius() * s)
        .collect();
    let cov: Vec<f64> = (0..k * k)
        .map(|ij| {
            if ij / k == ij % k {
                sigma[ij / k].powi(2)
            } else {
                0.0
            }
        })
        .collect();
    let density = Density::Gaussian(Gaussian::new(&vec![0.0; k], &cov)?);
    let mut out = serde_json::Map::new();
    // The corner interpolation (`boundary`) measures the interpolant itself; `smooth`, the
    // default of probabilities, adds the smooth model's kernel sums.
    for (name, estimator, samples, verdict) in [
        (
            "qmc",
            Estimator::QuasiMonteCarlo,
            if quick { 1 << 16 } else { 1 << 20 },
            Verdict::Boundary,
        ),
        (
            "directional",
            Estimator::Directional,
            if quick { 1 << 10 } else { 1 << 13 },
            Verdict::Boundary,
        ),
        (
            "qmc_smooth",
            Estimator::QuasiMonteCarlo,
            if quick { 1 << 16 } else { 1 << 20 },
            Verdict::Smooth,
        ),
        (
            "directional_smooth",
            Estimator::Directional,
            if quick { 1 << 10 } else { 1 << 13 },
            Verdict::Smooth,
        ),
    ] {
        let params = IntegrationParams {
            samples,
            estimator,
            verdict,
            ..Default::default()
        };
        integrate::integrate(
            &predictor,
            &density,
            &IntegrationParams {
                samples: samples.min(4096),
                ..params
            },
        )?;
        // The median of a few timed runs: one run of the boundary verdict takes a tenth of a
        // second, short enough for a host's hiccup to halve its rate.
        let mut runs = Vec::with_capacity(PROBABILITY_RUNS);
        let mut r = None;
        for _ in 0..PROBABILITY_RUNS {
            let started = Instant::now();
            r = Some(integrate::integrate(&predictor, &density, &params)?);
            runs.push(started.elapsed().as_secs_f64());
        }
        let r = r.expect("at least one run");
        runs.sort_by(f64::total_cmp);
        let s = runs[runs.len() / 2];
        out.insert(
            name.into(),
            json!({
                "samples": r.samples,
                "evaluations": r.evaluations,
                "elapsed_s": s,
                "elapsed_s_runs": runs,
                "evaluations_per_s": r.evaluations as f64 / s,
                "evaluations_per_s_per_core": r.evaluations as f64 / s / threads as f64,
                "probability": r.probability,
                "standard_error": r.standard_error,
            }),
        );
    }
    Ok(Value::Object(out))
}

/// Latency of 1, 4, 16 and 32 clients, each a thread with its own connection sending one
/// predict request per control period. All 32 connect first and stay connected; each level
/// runs the first N of them. (Connecting and disconnecting is not what is measured: iceoryx2
/// 0.10 makes the daemon pay ~10 ms per service for each disconnecting client, see
/// docs/method.md, "iceoryx2", which would land in the next level's figures.)
fn concurrent_clients(db: &Database, name: &str, quick: bool, period_us: u64) -> Result<Value> {
    const LEVELS: [usize; 4] = [1, 4, 16, 32];
    let duration = Duration::from_millis(if quick { 600 } else { 4000 });
    let warm = Duration::from_millis(100);
    let period = Duration::from_micros(period_us.max(1));
    let errors = Arc::new(setup::random_errors(db, 4096, 9));
    let total = LEVELS[LEVELS.len() - 1];
    let barrier = Arc::new(std::sync::Barrier::new(total));
    let handles: Vec<_> = (0..total)
        .map(|c| {
            let (name, errors, barrier) =
                (name.to_string(), Arc::clone(&errors), Arc::clone(&barrier));
            std::thread::spawn(move || -> Result<Vec<hdrhistogram::Histogram<u64>>> {
                let client =
                    latticedb_client::Client::connect_with_timeout(&name, Duration::from_secs(60));
                // Everyone reaches every barrier, even after a failed connection.
                let mut histograms = Vec::new();
                let mut failure = None;
                for clients in LEVELS {
                    barrier.wait();
                    let mut h = report::histogram();
                    if let (Ok(client), true, None) = (&client, c < clients, &failure) {
                        let began = Instant::now();
                        let mut next = began;
                        let mut j = c * 97;
                        while began.elapsed() < duration + warm {
                            let t = Instant::now();
                            match client.predict(&errors[j % errors.len()]) {
                                Ok(p) => {
                                    std::hint::black_box(p);
                                }
                                Err(e) => {
                                    failure = Some(anyhow::anyhow!("client {c}: {e}"));
                                    break;
                                }
                            }
                            let ns = t.elapsed().as_nanos() as u64;
                            if began.elapsed() > warm {
                                h.record(ns.max(1))?;
                            }
                            j += 1;
                            next += period;
                            let now = Instant::now();
                            if next > now {
                                std::thread::sleep(next - now);
                            } else {
                                next = now;
                            }
                        }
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
        })
        .collect();
    let mut merged: Vec<_> = LEVELS.iter().map(|_| report::histogram()).collect();
    for h in handles {
        let per_level = h
            .join()
            .map_err(|_| anyhow::anyhow!("a client thread panicked"))??;
        for (m, h) in merged.iter_mut().zip(&per_level) {
            m.add(h)?;
        }
    }
    let single_p99 = Summary::of(&merged[0]).p99_us;
    let levels: Vec<Value> = LEVELS
        .iter()
        .zip(&merged)
        .map(|(clients, h)| {
            let summary = Summary::of(h);
            json!({
                "clients": clients,
                "latency": summary,
                "requests_per_s": summary.count as f64 / duration.as_secs_f64(),
                "p99_ratio_to_single": summary.p99_us / single_p99,
            })
        })
        .collect();
    Ok(json!({"period_us": period_us, "levels": levels}))
}

/// Rapier episodes per second on 1 and 2 threads (6D pose errors of a few millimetres and
/// degrees, like a database build's inner samples).
fn build_rates(quick: bool) -> Result<Value> {
    let tasks: Vec<(&str, Box<dyn Subtask>, usize)> = vec![
        (
            "grasp",
            Box::new(Grasp::new(ErrorSpace::Pose)),
            if quick { 6 } else { 40 },
        ),
        (
            "place",
            Box::new(Place::new(ErrorSpace::Pose)),
            if quick { 16 } else { 120 },
        ),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut rows = Vec::new();
    for (name, task, episodes) in &tasks {
        let errors: Vec<Vec<f64>> = (0..*episodes)
            .map(|_| {
                (0..6)
                    .map(|i| {
                        if i < 3 {
                            rng.gen_range(-0.005..0.005)
                        } else {
                            rng.gen_range(-0.05..0.05)
                        }
                    })
                    .collect()
            })
            .collect();
        task.simulate(&errors[0])?; // the grasp caches its nominal run
        for threads in [1usize, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()?;
            let started = Instant::now();
            pool.install(|| -> Result<()> {
                errors
                    .par_iter()
                    .map(|e| task.simulate(e).map(|_| ()))
                    .collect::<Result<Vec<()>, _>>()?;
                Ok(())
            })?;
            let s = started.elapsed().as_secs_f64();
            rows.push(json!({
                "subtask": name,
                "threads": threads,
                "episodes": episodes,
                "episodes_per_s": *episodes as f64 / s,
            }));
        }
    }
    Ok(Value::Array(rows))
}
