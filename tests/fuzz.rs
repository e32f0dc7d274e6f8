//! A bounded, seeded run of the fuzz harness (`latticedb::fuzzing`, also driven by cargo-fuzz in
//! `fuzz/`) on every `cargo test`: mutated database files (raw, and resealed so that the content
//! checks see the mutation), arbitrary and forged requests to every handler, mutated plan and
//! outcome lines. A panic anywhere is a failure.

mod common;

use latticedb::daemon::answers::Loaded;
use latticedb::db::{self, Database};
use latticedb::fuzzing;
use latticedb::lattice;
use latticedb::subtask::analytic::Holed;
use latticedb_ipc_types as wire;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// One random mutation of `base`: flipped bits, bytes set to extremes, a little-endian u32 or
/// u64 count forged, a cut, an extension, or a chunk copied over another.
fn mutate(rng: &mut impl Rng, base: &[u8]) -> Vec<u8> {
    let mut b = base.to_vec();
    let len = b.len().max(1);
    for _ in 0..rng.gen_range(1..4) {
        match rng.gen_range(0..7) {
            0 => {
                let i = rng.gen_range(0..len).min(b.len().saturating_sub(1));
                if let Some(x) = b.get_mut(i) {
                    *x ^= 1 << rng.gen_range(0..8);
                }
            }
            1 => {
                let i = rng.gen_range(0..len).min(b.len().saturating_sub(1));
                if let Some(x) = b.get_mut(i) {
                    *x = [0, 0xff, 0x7f, 0x80][rng.gen_range(0..4)];
                }
            }
            2 | 3 => {
                // A count or length field: the header and table hold them at 4- and 8-byte
                // offsets.
                let wide = rng.gen_bool(0.5);
                let width = if wide { 8 } else { 4 };
                let i = rng.gen_range(0..len / width + 1) * width;
                let value: u64 = [
                    0,
                    1,
                    2,
                    7,
                    255,
                    65_535,
                    1 << 31,
                    u32::MAX as u64,
                    u64::MAX,
                    1 << 63,
                ][rng.gen_range(0..10)];
                let bytes = value.to_le_bytes();
                if i + width <= b.len() {
                    b[i..i + width].copy_from_slice(&bytes[..width]);
                }
            }
            4 => {
                let cut = rng.gen_range(0..len);
                b.truncate(cut);
            }
            5 => {
                let n = rng.gen_range(1..200);
                b.extend((0..n).map(|_| rng.gen::<u8>()));
            }
            _ => {
                if b.len() > 16 {
                    let n = rng.gen_range(1..b.len().min(256));
                    let from = rng.gen_range(0..b.len() - n);
                    let to = rng.gen_range(0..b.len() - n);
                    let chunk = b[from..from + n].to_vec();
                    b[to..to + n].copy_from_slice(&chunk);
                }
            }
        }
    }
    b
}

fn bases() -> Vec<Vec<u8>> {
    let star = common::coarse_star_3d().contents;
    let holed = common::built(
        &Holed::standard(3).unwrap(),
        &lattice::geodesic(1).unwrap(),
        common::schedule(0.1, 2.0),
    );
    let dir = tempfile::tempdir().unwrap();
    let refined = common::fixture_copy(dir.path(), "star3-v1-refined.ldb");
    db::upgrade::upgrade_file(&refined).unwrap();
    vec![
        db::encode(&star).unwrap(),
        db::encode(&holed).unwrap(),
        std::fs::read(&refined).unwrap(),
    ]
}

#[test]
fn the_reader_holds_against_mutated_files() {
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let (mut cases, mut opened) = (0, 0);
    for base in bases() {
        fuzzing::file(&base);
        for _ in 0..3000 {
            let m = mutate(&mut rng, &base);
            fuzzing::file(&m);
            let mut sealed = m.clone();
            db::format::reseal(&mut sealed);
            opened += Database::from_bytes("m.ldb", &sealed).is_ok() as usize;
            cases += 1;
        }
    }
    eprintln!("reader: {cases} mutated files, {opened} opened after resealing");
    assert_eq!(cases, 9000);
    // The resealed mutations reach the content checks: most are refused there, some (a
    // mutated output value, a flag) are still valid databases.
    assert!(opened > 0 && opened < cases, "{opened} of {cases}");
}

#[test]
fn every_request_handler_holds_against_arbitrary_and_forged_requests() {
    let dir = tempfile::tempdir().unwrap();
    let (_, db) = common::written(dir.path(), "star.ldb", &common::coarse_star_3d().contents);
    let loaded = Loaded::new(db);
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let valid = valid_requests();
    let mut cases = 0;
    for _ in 0..40_000 {
        // Pure noise, and valid requests with forged fields.
        let noise: Vec<u8> = (0..rng.gen_range(0..2048)).map(|_| rng.gen()).collect();
        fuzzing::requests(&loaded, &noise);
        let base = &valid[rng.gen_range(0..valid.len())];
        fuzzing::requests(&loaded, &mutate(&mut rng, &base[..base.len().min(4096)]));
        cases += 2;
    }
    eprintln!("requests: {cases} inputs to every handler");
}

/// Valid requests of every kind, as bytes, to mutate.
fn valid_requests() -> Vec<Vec<u8>> {
    let mut predict = wire::PredictRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: 3,
        verdict: wire::verdict::CAUTIOUS,
        reserved: 0,
        error: [0.0; wire::MAX_DIMS],
    };
    predict.error[..3].copy_from_slice(&[0.2, -0.1, 0.3]);
    let as_bytes = |p: *const u8, n: usize| -> Vec<u8> {
        // SAFETY: reads n bytes of a live wire value.
        unsafe { std::slice::from_raw_parts(p, n) }.to_vec()
    };
    let batch = Box::new(wire::BatchRequest {
        layout_version: wire::LAYOUT_VERSION,
        count: 16,
        requests: [predict; wire::BATCH_CAPACITY],
    });
    let mut empirical = Box::new(wire::EmpiricalRequest {
        layout_version: wire::LAYOUT_VERSION,
        dims: 3,
        verdict: wire::verdict::BOUNDARY,
        samples: 10,
        weighted: 0,
        reserved: 0,
        criterion: wire::Criterion::RECORDED,
        values: [0.1; wire::EMPIRICAL_CAPACITY],
    });
    empirical.values[3] = 5.0;
    // The same chunk as a weighted particle set (rows of 3 coordinates and a weight).
    let mut weighted = empirical.clone();
    weighted.weighted = 1;
    weighted.samples = 8;
    // A two-component mixture (the probability handler's densest request).
    let mixture = latticedb_client::mixture(
        &[2.0, 1.0],
        &[0.1, 0.0, 0.0, -0.2, 0.1, 0.0],
        &[
            0.04, 0.0, 0.0, 0.0, 0.04, 0.0, 0.0, 0.0, 0.04, 0.09, 0.0, 0.0, 0.0, 0.09, 0.0, 0.0,
            0.0, 0.09,
        ],
        1 << 12,
    )
    .unwrap();
    vec![
        as_bytes(
            &predict as *const _ as *const u8,
            std::mem::size_of_val(&predict),
        ),
        as_bytes(
            &*batch as *const _ as *const u8,
            std::mem::size_of::<wire::BatchRequest>(),
        ),
        as_bytes(
            &*empirical as *const _ as *const u8,
            std::mem::size_of::<wire::EmpiricalRequest>(),
        ),
        as_bytes(
            &*weighted as *const _ as *const u8,
            std::mem::size_of::<wire::EmpiricalRequest>(),
        ),
        as_bytes(
            &mixture as *const _ as *const u8,
            std::mem::size_of::<wire::ProbabilityRequest>(),
        ),
    ]
}

#[test]
fn plans_and_outcome_lines_hold_against_mutations() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let header = r#"{"format":"latticedb-plan","version":1,"subtask":"x","subtask_parameters":null,"error_axes":[{"name":"e1","unit":"dimensionless","physical_per_lattice_unit":1.0},{"name":"e2","unit":"dimensionless","physical_per_lattice_unit":1.0}],"lattice":{"family":"circle","n":6},"directions_crc":0,"directions":6,"epsilon":0.5,"max_radius":1.0,"samples":13}"#;
    let mut outcomes = String::new();
    for id in 0..13 {
        outcomes.push_str(&format!(
            "{{\"id\": {id}, \"success\": true, \"e_y\": [0.5, 0.25]}}\n"
        ));
    }
    for _ in 0..300 {
        fuzzing::plan_text(&mutate(&mut rng, header.as_bytes()));
        fuzzing::plan_text(&mutate(&mut rng, outcomes.as_bytes()));
    }
}
