//! `locate` (guide + walk) against brute force, on the paper's 6D lattices and the 3D geodesic.
//!
//! Run with `cargo bench --bench locate`. Each iteration locates one direction out of a fixed
//! pool of 4096 uniformly random ones, so caches see a realistic mix of cells.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use latticedb::cells::Cells;
use latticedb::lattice::{self, DirectionSet};

/// Deterministic uniform directions (normalised Gaussians from a fixed LCG).
fn directions(dims: usize, count: usize) -> Vec<Vec<f64>> {
    let mut state: u64 = 0x2545_F491_4F6C_DD1D;
    let mut uniform = move || {
        state = state
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    };
    (0..count)
        .map(|_| {
            let mut u: Vec<f64> = (0..dims)
                .map(|_| {
                    (-2.0 * uniform().ln()).sqrt() * (2.0 * std::f64::consts::PI * uniform()).cos()
                })
                .collect();
            lattice::normalise(&mut u);
            u
        })
        .collect()
}

fn bench_locate(c: &mut Criterion) {
    let sets: Vec<(&str, DirectionSet)> = vec![
        ("3d-geodesic-42", lattice::geodesic(1).unwrap()),
        ("6d-lovisolo-98", lattice::lovisolo(6, 0.8).unwrap()),
        ("6d-lovisolo-1004", lattice::lovisolo(6, 0.5).unwrap()),
    ];
    let mut group = c.benchmark_group("locate");
    for (name, set) in &sets {
        let cells = Cells::build(set).unwrap();
        let view = cells.as_ref();
        let queries = directions(set.dims(), 4096);
        let mut i = 0;
        group.bench_function(BenchmarkId::new("walk", name), |b| {
            b.iter(|| {
                i = (i + 1) & 4095;
                black_box(view.locate(black_box(&queries[i])).unwrap())
            })
        });
        group.bench_function(BenchmarkId::new("brute", name), |b| {
            b.iter(|| {
                i = (i + 1) & 4095;
                black_box(view.locate_brute(black_box(&queries[i])))
            })
        });
    }
    group.finish();
}

criterion_group!(benches, bench_locate);
criterion_main!(benches);
