//! Entry points for fuzzing what latticedb reads from others: database files and the daemon's
//! requests. The cargo-fuzz targets in `fuzz/` feed them libFuzzer's inputs; `tests/fuzz.rs`
//! feeds them seeded mutations of valid inputs on every `cargo test`. Each entry point must
//! return normally for any input: a panic is the finding.
//!
//! What each checks beyond "no panic":
//! - [`file`](fn@file): the bytes as a file, and resealed (every checksum recomputed, so the content
//!   checks behind the checksums see the mutation); a database that opens answers a prediction
//!   for every one of its directions and the origin without error.
//! - [`requests`]: the bytes as each request type; every answer carries a known status, a batch
//!   answers exactly its count or one refusal, an answered probability lies in [0, 1].
//! - [`plan_text`]: the bytes as a plan header line and as outcome lines.

use latticedb_ipc_types as wire;

use crate::daemon::answers::{self, Loaded};
use crate::db::{format, Database};
use crate::predict::Predictor;

/// The bytes as a database file, as written and resealed.
pub fn file(bytes: &[u8]) {
    check_file(bytes);
    let mut sealed = bytes.to_vec();
    format::reseal(&mut sealed);
    check_file(&sealed);
}

fn check_file(bytes: &[u8]) {
    let Ok(db) = Database::from_bytes("fuzzed.ldb", bytes) else {
        return;
    };
    let predictor = Predictor::new(&db);
    let cells = db.cells();
    let scales = db.scales();
    let mut error = vec![0.0; db.dims()];
    predictor
        .predict(&error)
        .expect("a database that opens answers the origin");
    for k in 0..db.direction_count() {
        for (e, (u, s)) in error.iter_mut().zip(cells.direction(k).iter().zip(scales)) {
            *e = 0.5 * db.max_radius() * u * s;
        }
        predictor
            .predict(&error)
            .expect("a database that opens answers its own directions");
    }
}

/// A request type read from arbitrary bytes: every bit pattern of the wire types' fields
/// (integers, floats and arrays of them) is a value.
fn read<T: Copy>(bytes: &[u8]) -> T {
    let mut buffer = vec![0u8; std::mem::size_of::<T>()];
    let n = bytes.len().min(buffer.len());
    buffer[..n].copy_from_slice(&bytes[..n]);
    // SAFETY: T is a `#[repr(C)]` wire type of integers and floats, valid for any bytes; the
    // buffer holds size_of::<T>() of them; read_unaligned needs no alignment.
    unsafe { std::ptr::read_unaligned(buffer.as_ptr() as *const T) }
}

fn known(status: u32) {
    assert!(status <= wire::Status::Internal as u32, "status {status}");
    assert_ne!(status, wire::Status::Internal as u32, "an internal error");
}

/// The bytes as each request type, answered by `loaded` (with the daemon's default limits,
/// probability samples capped low so that a fuzzed request stays fast).
pub fn requests(loaded: &Loaded, bytes: &[u8]) {
    let db = &loaded.db;
    let info = answers::info(db, &read::<wire::InfoRequest>(bytes));
    known(info.header.status);
    let predict = answers::predict(loaded, &read::<wire::PredictRequest>(bytes));
    known(predict.header.status);
    let batch: wire::BatchRequest = read(bytes);
    let mut out = Vec::new();
    answers::batch(loaded, &batch, 65_536, &mut out);
    let count = batch.count as usize;
    if out.len() == 1 && out[0].header.status != 0 {
        known(out[0].header.status);
    } else {
        assert_eq!(
            out.len(),
            count,
            "a batch of {count} answered {}",
            out.len()
        );
        out.iter().for_each(|r| known(r.header.status));
    }
    for response in [
        answers::probability(loaded, &read::<wire::ProbabilityRequest>(bytes), 1 << 12),
        answers::empirical(loaded, &read::<wire::EmpiricalRequest>(bytes)),
    ] {
        known(response.header.status);
        if response.header.status == 0 {
            assert!(
                (0.0..=1.0).contains(&response.probability),
                "probability {}",
                response.probability
            );
        }
    }
}

/// The bytes as a plan header line and as a file of outcome lines for a small plan.
pub fn plan_text(bytes: &[u8]) {
    let text = String::from_utf8_lossy(bytes);
    if let Ok(header) = serde_json::from_str::<crate::plan::PlanHeader>(&text) {
        let _ = crate::plan::Plan::from_header(header);
    }
    let dir = std::env::temp_dir().join(format!("latticedb-fuzz-plan-{}", std::process::id()));
    let _ = std::fs::create_dir_all(&dir);
    let outcomes = dir.join(format!("{:x}.jsonl", crc32fast::hash(bytes)));
    if std::fs::write(&outcomes, bytes).is_ok() {
        if let Ok(plan) = small_plan() {
            let _ = plan.import(&outcomes, None);
        }
        let _ = std::fs::remove_file(&outcomes);
    }
}

fn small_plan() -> Result<crate::plan::Plan, crate::plan::PlanError> {
    crate::plan::Plan::new(
        "fuzzed",
        serde_json::Value::Null,
        crate::subtask::unit_axes(2),
        &crate::lattice::circle(6).expect("a circle"),
        crate::radial::RadialSchedule {
            epsilon: 0.5,
            max_radius: 1.0,
        },
    )
}
