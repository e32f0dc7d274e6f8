//! Database build speed: Rapier episodes per second of each subtask.

use std::time::Instant;

use anyhow::Result;
use latticedb::subtask::rapier::grasp::Grasp;
use latticedb::subtask::rapier::place::Place;
use latticedb::subtask::rapier::ErrorSpace;
use latticedb::subtask::Subtask;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde_json::{json, Value};

/// Rapier episodes per second on 1 and 2 threads (6D pose errors of a few millimetres and
/// degrees, like a database build's inner samples).
pub fn rates(quick: bool) -> Result<Value> {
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
    // One generator for both subtasks: the place's errors follow the grasp's.
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut rows = Vec::new();
    for (name, task, episodes) in &tasks {
        let errors = pose_errors(&mut rng, *episodes);
        task.simulate(&errors[0])?; // the grasp caches its nominal run
        for threads in [1usize, 2] {
            rows.push(json!({
                "subtask": name,
                "threads": threads,
                "episodes": episodes,
                "episodes_per_s": *episodes as f64 / simulate_all(task.as_ref(), &errors, threads)?,
            }));
        }
    }
    Ok(Value::Array(rows))
}

/// `n` pose errors: up to 5 mm along each position axis, 0.05 rad about each rotation axis.
fn pose_errors(rng: &mut ChaCha8Rng, n: usize) -> Vec<Vec<f64>> {
    (0..n)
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
        .collect()
}

/// Seconds to simulate every error of `errors` on a pool of `threads`.
fn simulate_all(task: &dyn Subtask, errors: &[Vec<f64>], threads: usize) -> Result<f64> {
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
    Ok(started.elapsed().as_secs_f64())
}
