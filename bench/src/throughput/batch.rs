//! Predictions per second through the daemon's batch service, and in process for reference.

use std::time::{Duration, Instant};

use anyhow::Result;
use latticedb::db::Database;
use latticedb::predict::{PredictError, Prediction, Predictor};
use rayon::prelude::*;
use serde_json::{json, Value};

use crate::setup;

/// The batch sizes sent to the daemon.
const BATCH_SIZES: [usize; 7] = [1, 4, 16, 64, 256, 1024, 4096];

/// Errors per `predict_batch` call in process.
const CHUNK: usize = 256;

/// The batch rates: `daemon` per batch size, and the three in-process rates.
pub fn rates(
    db: &Database,
    client: &latticedb_client::Client,
    local: &latticedb::local::LocalClient,
    quick: bool,
) -> Result<Value> {
    let window = Duration::from_millis(if quick { 150 } else { 1000 });
    let errors: Vec<f64> = setup::random_errors(db, 4096, 7)
        .into_iter()
        .flatten()
        .collect();
    let daemon = daemon_rates(client, &errors, db.dims(), window)?;
    let in_process = InProcessBatches::new(db, &errors);
    let one_thread = in_process.rate(InProcess::OneThread, window);
    let all_threads = in_process.rate(InProcess::AllThreads, window);
    let single_calls = in_process.rate(InProcess::SingleCalls, window);
    let local_batches = local_rate(local, &errors, db.output_dims(), db.dims(), window)?;
    Ok(json!({
        "daemon": daemon,
        "in_process_1_thread_per_s": one_thread,
        "in_process_all_threads_per_s": all_threads,
        "in_process_single_calls_1_thread_per_s": single_calls,
        "local_batch_1024_1_thread_per_s": local_batches,
    }))
}

/// For each batch size, the first rows of `errors` (`k` values each) sent as one batch again
/// and again for `window` (three times at least) after one untimed batch, which also grows the
/// shared-memory pools.
fn daemon_rates(
    client: &latticedb_client::Client,
    errors: &[f64],
    k: usize,
    window: Duration,
) -> Result<Vec<Value>> {
    let mut rows = Vec::new();
    for n in BATCH_SIZES {
        let slice = &errors[..n * k];
        client.predict_batch(slice)?;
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
    Ok(rows)
}

/// Predictions per second of a local client's batches of 1024 (its `predict_batch_into`, one
/// thread) over every row of `errors`, again and again for `window` (three times at least).
fn local_rate(
    local: &latticedb::local::LocalClient,
    errors: &[f64],
    m: usize,
    k: usize,
    window: Duration,
) -> Result<f64> {
    const LOCAL_BATCH: usize = 1024;
    let mut e_y = vec![0.0; LOCAL_BATCH * m];
    let mut out: Vec<Result<Prediction, PredictError>> = (0..LOCAL_BATCH)
        .map(|_| Err(PredictError::NonFinite { index: 0 }))
        .collect();
    let mut pass = |done: &mut usize| -> Result<()> {
        for batch in errors.chunks_exact(LOCAL_BATCH * k) {
            local.predict_batch_into(batch, &mut e_y, &mut out)?;
            std::hint::black_box(&out);
            *done += LOCAL_BATCH;
        }
        Ok(())
    };
    pass(&mut 0)?;
    let started = Instant::now();
    let mut done = 0usize;
    while done < 3 * errors.len() / k || started.elapsed() < window {
        pass(&mut done)?;
    }
    Ok(done as f64 / started.elapsed().as_secs_f64())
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

/// The errors' rows through `predict_batch` (the daemon's path: cell searches interleaved a
/// group at a time) in chunks of [`CHUNK`], and through one `predict_into` call each.
struct InProcessBatches<'a> {
    predictor: Predictor<'a>,
    errors: &'a [f64],
    /// Error dimensions.
    k: usize,
    /// Output dimensions.
    m: usize,
}

impl<'a> InProcessBatches<'a> {
    fn new(db: &'a Database, errors: &'a [f64]) -> InProcessBatches<'a> {
        InProcessBatches {
            predictor: Predictor::new(db),
            errors,
            k: db.dims(),
            m: db.output_dims(),
        }
    }

    /// One `predict_batch` call on `chunk`, into buffers sized for it.
    fn batch_chunk(
        &self,
        chunk: &[f64],
        e_y: &mut Vec<f64>,
        out: &mut Vec<Result<Prediction, PredictError>>,
    ) {
        let n = chunk.len() / self.k;
        e_y.resize(n * self.m, 0.0);
        out.resize_with(n, || Err(PredictError::NonFinite { index: 0 }));
        self.predictor
            .predict_batch(chunk, e_y, out)
            .expect("buffers sized for the chunk");
        std::hint::black_box(&out);
    }

    /// Predictions per second `how`, over every row again and again for `window` (three
    /// times at least).
    fn rate(&self, how: InProcess, window: Duration) -> f64 {
        let (errors, k) = (self.errors, self.k);
        let rows = errors.len() / k;
        let started = Instant::now();
        let mut done = 0usize;
        while done < 3 * rows || started.elapsed() < window {
            match how {
                InProcess::AllThreads => errors.par_chunks(CHUNK * k).for_each_init(
                    || (Vec::new(), Vec::new()),
                    |(e_y, out), chunk| self.batch_chunk(chunk, e_y, out),
                ),
                InProcess::OneThread => {
                    let (mut e_y, mut out) = (Vec::new(), Vec::new());
                    for chunk in errors.chunks(CHUNK * k) {
                        self.batch_chunk(chunk, &mut e_y, &mut out);
                    }
                }
                InProcess::SingleCalls => {
                    let mut e_y = vec![0.0; self.m];
                    for e in errors.chunks_exact(k) {
                        let _ = std::hint::black_box(self.predictor.predict_into(e, &mut e_y));
                    }
                }
            }
            done += rows;
        }
        done as f64 / started.elapsed().as_secs_f64()
    }
}
