//! Files of older formats: format 1 is refused with the way to convert it, and `upgrade`
//! converts formats 1 to 4 into exactly the file a rebuild writes (answering as format 1's code
//! did), refusing damaged files and outputs that f32 cannot hold.

mod common;

use common::fixture_copy;
use latticedb::db::{self, Database};
use latticedb::lattice;
use latticedb::predict::Predictor;
use latticedb::subtask::analytic::Star;

#[test]
fn a_version_1_file_is_refused_with_the_way_to_convert_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = fixture_copy(dir.path(), "star3-v1.ldb");
    let message = Database::open(&path).unwrap_err().to_string();
    assert!(message.contains("format version 1"), "{message}");
    assert!(message.contains("latticedb upgrade"), "{message}");
}

#[test]
fn version_2_to_4_files_upgrade_to_exactly_the_file_a_rebuild_writes() {
    // The fixtures are the shipped databases as formats 2, 3 and 4 wrote them; data/ holds the
    // same builds written by this version (data/regenerate.sh): converting must give those
    // bytes.
    for (fixture, shipped, from) in [
        ("place-2d-6-v2.ldb", "place-2d-6.ldb", 2),
        ("place-3d-42-v2.ldb", "place-3d-42.ldb", 2),
        ("place-2d-6-v3.ldb", "place-2d-6.ldb", 3),
        ("place-3d-42-v3.ldb", "place-3d-42.ldb", 3),
        ("place-2d-6-v4.ldb", "place-2d-6.ldb", 4),
        ("place-3d-42-v4.ldb", "place-3d-42.ldb", 4),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let path = fixture_copy(dir.path(), fixture);
        let message = Database::open(&path).unwrap_err().to_string();
        assert!(
            message.contains(&format!("format version {from}")),
            "{message}"
        );
        assert!(message.contains("latticedb upgrade"), "{message}");
        assert_eq!(
            db::upgrade::upgrade_file(&path).unwrap(),
            db::upgrade::Upgrade::Converted { from }
        );
        let rebuilt = std::fs::read(common::shipped(shipped)).unwrap();
        assert!(
            std::fs::read(&path).unwrap() == rebuilt,
            "{fixture}: the upgrade differs from data/{shipped}"
        );
    }
}

#[test]
fn a_version_4_file_with_an_output_beyond_f32_is_not_converted() {
    // A format 4 file could hold any finite f64 output; one that f32 cannot hold must stop
    // the upgrade with the sample named, not become an infinity. The file is crafted with
    // valid checksums, so only the conversion can refuse it.
    let dir = tempfile::tempdir().unwrap();
    let path = fixture_copy(dir.path(), "place-2d-6-v4.ldb");
    let mut bytes = std::fs::read(&path).unwrap();
    let entry = |i: usize| 128 + 32 * i;
    let u64_at = |b: &[u8], at: usize| u64::from_le_bytes(b[at..at + 8].try_into().unwrap());
    // Section 6 holds the outputs; the sections are contiguous, so its checksum covers the
    // bytes up to section 7's offset.
    let (start, end) = (
        u64_at(&bytes, entry(6) + 8) as usize,
        u64_at(&bytes, entry(7) + 8) as usize,
    );
    bytes[start + 8..start + 16].copy_from_slice(&1e39f64.to_le_bytes());
    let crc = crc32fast::hash(&bytes[start..end]);
    bytes[entry(6) + 4..entry(6) + 8].copy_from_slice(&crc.to_le_bytes());
    // The header's checksum (at byte 44) covers the header with it zeroed and the table.
    bytes[44..48].fill(0);
    let crc = crc32fast::hash(&bytes[..128 + 32 * 10]);
    bytes[44..48].copy_from_slice(&crc.to_le_bytes());
    std::fs::write(&path, &bytes).unwrap();
    let message = db::upgrade::upgrade_file(&path).unwrap_err().to_string();
    assert!(
        message.contains("sample 0 output 1 is 1e39, not finite in f32"),
        "{message}"
    );
    assert_eq!(
        std::fs::read(&path).unwrap(),
        bytes,
        "a refused file is left alone"
    );
}

#[test]
fn a_damaged_version_2_file_is_not_converted() {
    let dir = tempfile::tempdir().unwrap();
    let path = fixture_copy(dir.path(), "place-2d-6-v2.ldb");
    let original = std::fs::read(&path).unwrap();
    let mut damaged = original.clone();
    let last = damaged.len() - 100;
    damaged[last] ^= 0x40;
    std::fs::write(&path, &damaged).unwrap();
    let message = db::upgrade::upgrade_file(&path).unwrap_err().to_string();
    assert!(message.contains("checksum"), "{message}");
    assert_eq!(
        std::fs::read(&path).unwrap(),
        damaged,
        "a refused file is left alone"
    );
    std::fs::write(&path, &original[..original.len() - 64]).unwrap();
    assert!(db::upgrade::upgrade_file(&path).is_err());
}

/// The predictions the version-1 code made on a fixture (written by that code).
fn v1_predictions(name: &str) -> Vec<serde_json::Value> {
    let text = std::fs::read_to_string(common::fixture(name)).unwrap();
    text.lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect()
}

fn close(a: f64, b: f64, tolerance: f64) -> bool {
    (a - b).abs() <= tolerance * a.abs().max(b.abs()).max(1e-300)
}

#[test]
fn upgraded_files_answer_as_version_1_did() {
    for (file, predictions) in [
        ("star3-v1.ldb", "star3-v1.predictions.jsonl"),
        ("star3-v1-refined.ldb", "star3-v1-refined.predictions.jsonl"),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let path = fixture_copy(dir.path(), file);
        assert_eq!(
            db::upgrade::upgrade_file(&path).unwrap(),
            db::upgrade::Upgrade::Converted { from: 1 }
        );
        assert_eq!(
            db::upgrade::upgrade_file(&path).unwrap(),
            db::upgrade::Upgrade::AlreadyCurrent
        );
        let database = Database::open(&path).unwrap();
        let predictor = Predictor::new(&database);
        // Format 5 stores the outputs rounded to f32 (relative error at most 2^-24 each); e_y
        // is a combination of them with weights summing to 1, so it can move by at most
        // 2^-24 of the largest output. f32::EPSILON (2^-23) allows twice that.
        let largest = database
            .outputs()
            .iter()
            .fold(0.0f64, |a, &y| a.max(f64::from(y).abs()));
        let rounding = f64::from(f32::EPSILON) * largest;
        let expected = v1_predictions(predictions);
        let mut compared = 0;
        for line in &expected {
            let e_x: Vec<f64> = serde_json::from_value(line["e_x"].clone()).unwrap();
            let (p, e_y) = predictor.predict(&e_x).unwrap();
            // The paper's conservative boundary and verdict are the same computation on the
            // same success radii.
            let boundary = line["boundary"].as_f64().unwrap();
            assert!(
                close(
                    p.conservative_boundary_radius_lattice_units,
                    boundary,
                    1e-12
                ),
                "{file} {e_x:?}: {} vs {boundary}",
                p.conservative_boundary_radius_lattice_units
            );
            assert_eq!(
                p.success_conservative,
                line["conservative"].as_bool().unwrap(),
                "{file} {e_x:?}"
            );
            if line["known"].as_bool().unwrap() {
                let old: Vec<f64> = serde_json::from_value(line["e_y"].clone()).unwrap();
                for (a, b) in e_y.iter().zip(&old) {
                    assert!(
                        (a - b).abs() <= rounding,
                        "{file} {e_x:?}: e_y {a} vs {b} (f32 rounding allows {rounding:e})"
                    );
                }
                let indicator = line["indicator"].as_f64().unwrap();
                assert!((p.success_interpolated - indicator).abs() < 1e-12);
                compared += 1;
            }
        }
        assert!(compared > 100, "{file}: only {compared} comparable");
    }
}

#[test]
fn an_upgraded_grid_file_equals_a_fresh_build() {
    let dir = tempfile::tempdir().unwrap();
    let path = fixture_copy(dir.path(), "star3-v1.ldb");
    db::upgrade::upgrade_file(&path).unwrap();
    let upgraded = std::fs::read(&path).unwrap();
    let mut fresh = common::built(
        &Star::standard(3).unwrap(),
        &lattice::geodesic(1).unwrap(),
        common::schedule(0.1, 2.0),
    );
    // The fixture was written at the pinned creation time.
    fresh.metadata.created_unix_s = common::PINNED_TIME.parse().unwrap();
    assert!(db::encode(&fresh).unwrap() == upgraded);
}
