//! Opening a database: what a reader (the daemon at start and on every replacement) pays before
//! the first answer. The star subtask on the paper's 6D lattice of 1004 directions (eps 0.1,
//! D 3) and the 3D geodesic 42, written once to a temporary file.
//!
//! - `open`: [`Database::open`], everything: the private snapshot (read and copy), the section
//!   checksums and every content check;
//! - `read`: `std::fs::read` of the same file, the floor of any reader that copies it;
//! - `check-cells`: the cell checks alone ([`latticedb::cells::check::validate`]: structure,
//!   adjacency, the stored normals against the corners, pivots and local convexity), the part
//!   of `open` that guards against a crafted or miswritten triangulation.
//!
//! Run with `cargo bench --bench open`.

mod common;

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion};
use latticedb::cells::check;
use latticedb::db::Database;
use latticedb::lattice;

fn bench_open(c: &mut Criterion) {
    let dir = tempfile::tempdir().unwrap();
    let mut group = c.benchmark_group("open");
    group.sample_size(20);
    for (name, set) in [
        ("3d-geodesic-42", lattice::geodesic(1).unwrap()),
        ("6d-lovisolo-1004", lattice::lovisolo(6, 0.5).unwrap()),
    ] {
        let path = common::star_file(dir.path(), name, &set);
        let bytes = std::fs::metadata(&path).unwrap().len();
        eprintln!("{name}: {bytes} bytes");
        group.bench_function(BenchmarkId::new("open", name), |b| {
            b.iter(|| black_box(Database::open(black_box(&path)).unwrap()))
        });
        group.bench_function(BenchmarkId::new("read", name), |b| {
            b.iter(|| black_box(std::fs::read(black_box(&path)).unwrap()))
        });
        let database = Database::open(&path).unwrap();
        group.bench_function(BenchmarkId::new("check-cells", name), |b| {
            b.iter(|| check::validate(black_box(&database.cells())).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench_open);
criterion_main!(benches);
