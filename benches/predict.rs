//! `predict` on a mapped database: the star subtask on the paper's 6D lattice of 1004
//! directions (eps 0.1, D 3: 30 121 samples) and on the 3D geodesic 42.
//!
//! Run with `cargo bench --bench predict`.

mod common;

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use latticedb::db::Database;
use latticedb::lattice;
use latticedb::predict::Predictor;
use latticedb::subtask::analytic::Star;
use latticedb::subtask::Subtask;

fn bench_predict(c: &mut Criterion) {
    let dir = std::env::temp_dir().join(format!("latticedb-bench-predict-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut group = c.benchmark_group("predict");
    for (name, set) in [
        ("3d-geodesic-42", lattice::geodesic(1).unwrap()),
        ("6d-lovisolo-1004", lattice::lovisolo(6, 0.5).unwrap()),
    ] {
        let task = Star::standard(set.dims()).unwrap();
        let path = common::star_file(&dir, name, &set);
        let database = Database::open(&path).unwrap();
        let predictor = Predictor::new(&database);
        // 4096 deterministic errors inside the sampled region, in physical units.
        let mut state: u64 = 0x9E37_79B9_7F4A_7C15;
        let queries: Vec<Vec<f64>> = (0..4096)
            .map(|_| {
                task.error_axes()
                    .iter()
                    .map(|a| {
                        state = state
                            .wrapping_mul(6_364_136_223_846_793_005)
                            .wrapping_add(1_442_695_040_888_963_407);
                        a.to_physical(((state >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 1.6)
                    })
                    .collect()
            })
            .collect();
        let mut e_y = vec![0.0; predictor.output_dims()];
        let mut i = 0;
        group.bench_function(BenchmarkId::new("mapped", name), |b| {
            b.iter(|| {
                i = (i + 1) & 4095;
                black_box(
                    predictor
                        .predict_into(black_box(&queries[i]), &mut e_y)
                        .unwrap(),
                )
            })
        });
    }
    group.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, bench_predict);
criterion_main!(benches);
