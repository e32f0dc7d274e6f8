//! The cost of one simulated episode of each Rapier subtask (6D pose error, a small fixed
//! perturbation), on one thread and with rayon on all cores (episodes side by side, one world
//! each): what a database build or a `validate` run costs per sample.
//!
//! Run with `cargo bench --bench simulate`.

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use latticedb::subtask::rapier::grasp::Grasp;
use latticedb::subtask::rapier::place::Place;
use latticedb::subtask::rapier::ErrorSpace;
use latticedb::subtask::Subtask;
use rayon::prelude::*;

fn bench_simulate(c: &mut Criterion) {
    let tasks: Vec<(&str, Box<dyn Subtask>)> = vec![
        ("grasp", Box::new(Grasp::new(ErrorSpace::Pose))),
        ("place", Box::new(Place::new(ErrorSpace::Pose))),
    ];
    let error = [0.004, -0.003, 0.002, 0.05, -0.04, 0.03];
    let threads = rayon::current_num_threads();
    let mut group = c.benchmark_group("episode");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(10));
    for (name, task) in &tasks {
        task.simulate(&error).unwrap(); // the grasp's nominal run is cached outside the timing
        group.throughput(Throughput::Elements(1));
        group.bench_function(format!("{name}/1-thread"), |b| {
            b.iter(|| black_box(task.simulate(black_box(&error)).unwrap()))
        });
        // A batch of episodes spread over every core; throughput counts episodes.
        let batch = 4 * threads;
        group.throughput(Throughput::Elements(batch as u64));
        group.bench_function(format!("{name}/{threads}-threads-batch-{batch}"), |b| {
            b.iter(|| {
                (0..batch)
                    .into_par_iter()
                    .map(|_| task.simulate(black_box(&error)).unwrap())
                    .collect::<Vec<_>>()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_simulate);
criterion_main!(benches);
