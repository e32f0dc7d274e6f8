//! Success-probability integration through a mapped database: QMC with 10^6 samples (16
//! scramblings of 2^16 Sobol points) and the directional estimator with 4096 directions, on the
//! star subtask over the paper's 6D lattice of 1004 directions (eps 0.1, D 3), on all cores.
//!
//! Run with `cargo bench --bench integrate`.

mod common;

use std::hint::black_box;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use latticedb::db::Database;
use latticedb::integrate::{integrate, Density, Estimator, Gaussian, IntegrationParams};
use latticedb::lattice;
use latticedb::predict::{Predictor, Verdict};

fn bench_integrate(c: &mut Criterion) {
    let dir =
        std::env::temp_dir().join(format!("latticedb-bench-integrate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let set = lattice::lovisolo(6, 0.5).unwrap();
    let path = common::star_file(&dir, "star-6d-1004", &set);
    let database = Database::open(&path).unwrap();
    let predictor = Predictor::new(&database);
    let density = Density::Gaussian(Gaussian::diagonal(&[0.1; 6], &[0.5; 6]).unwrap());

    let mut group = c.benchmark_group("integrate-6d-1004");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(25));
    for (name, estimator, samples, verdict) in [
        (
            "qmc-1e6",
            Estimator::QuasiMonteCarlo,
            1_000_000,
            Verdict::Boundary,
        ),
        (
            "directional-4096",
            Estimator::Directional,
            4096,
            Verdict::Boundary,
        ),
        (
            "qmc-1e6-smooth",
            Estimator::QuasiMonteCarlo,
            1_000_000,
            Verdict::Smooth,
        ),
        (
            "directional-4096-smooth",
            Estimator::Directional,
            4096,
            Verdict::Smooth,
        ),
    ] {
        let params = IntegrationParams {
            samples,
            estimator,
            verdict,
            ..Default::default()
        };
        let once = integrate(&predictor, &density, &params).unwrap();
        eprintln!(
            "{name}: p = {:.5} +- {:.1e}, beyond D {:.1e}, {} samples",
            once.probability, once.standard_error, once.mass_beyond, once.samples
        );
        group.bench_function(name, |b| {
            b.iter(|| black_box(integrate(&predictor, black_box(&density), &params).unwrap()))
        });
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench_integrate);
criterion_main!(benches);
