//! The .ldb file: round trip, atomic replace, and refusal of every kind of damaged file.

use std::path::Path;

use latticedb::build::{build, RadialSchedule};
use latticedb::db::{self, Contents, Database, DbError};
use latticedb::lattice;
use latticedb::subtask::analytic::Star;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn small_contents() -> Contents {
    let star = Star::standard(3).unwrap();
    build(
        &star,
        &lattice::icosahedron(),
        RadialSchedule {
            epsilon: 0.5,
            max_radius: 2.0,
        },
    )
    .unwrap()
}

#[test]
fn a_written_database_reads_back_identically() {
    let contents = small_contents();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("star3.ldb");
    db::write_atomic(&path, &contents).unwrap();
    let read = Database::open(&path).unwrap();
    let (a, b) = (contents.cells.as_ref(), read.cells());
    assert_eq!(a.directions, b.directions);
    assert_eq!(a.corners, b.corners);
    assert_eq!(a.inverse, b.inverse);
    assert_eq!(a.neighbours, b.neighbours);
    assert_eq!(a.start, b.start);
    assert_eq!(a.guide, b.guide);
    assert_eq!(read.flags(), &contents.flags[..]);
    assert_eq!(read.outputs(), &contents.outputs[..]);
    assert_eq!(read.radii(), &contents.radii[..]);
    assert_eq!(read.metadata(), &contents.metadata);
    assert_eq!(
        (read.dims(), read.output_dims(), read.direction_count()),
        (3, 3, 12)
    );
    assert_eq!(read.radial_steps(), 4);
    assert_eq!(read.sample_count(), 1 + 12 * 4);
    assert_eq!(read.generation(), 1);
    // Location on the mapped arrays is the same as on the owned ones.
    let u = [0.3, -0.4, 0.2];
    assert_eq!(
        read.cells().locate(&u).unwrap(),
        contents.cells.locate(&u).unwrap()
    );
    // The mapped sections are aligned for their element types.
    assert_eq!(read.outputs().as_ptr() as usize % 64, 0);
    // No temporary file is left behind.
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
}

#[test]
fn replacing_a_database_leaves_open_readers_intact() {
    let contents = small_contents();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("db.ldb");
    db::write_atomic(&path, &contents).unwrap();
    let old = Database::open(&path).unwrap();
    let mut newer = contents.clone();
    newer.metadata.generation = 2;
    db::write_atomic(&path, &newer).unwrap();
    assert_eq!(old.generation(), 1);
    assert_eq!(old.flags(), &contents.flags[..]);
    assert_eq!(Database::open(&path).unwrap().generation(), 2);
}

fn open_bytes(dir: &Path, bytes: &[u8]) -> Result<Database, DbError> {
    let path = dir.join("damaged.ldb");
    std::fs::write(&path, bytes).unwrap();
    Database::open(&path)
}

#[test]
fn truncated_files_are_refused() {
    let bytes = db::encode(&small_contents()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut cuts: Vec<usize> = (0..bytes.len()).step_by(64).collect();
    cuts.extend([1, 7, 8, 127, 128, 129, bytes.len() - 1]);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    cuts.extend((0..200).map(|_| rng.gen_range(0..bytes.len())));
    for cut in cuts {
        let err = open_bytes(dir.path(), &bytes[..cut])
            .expect_err(&format!("a file cut at {cut} was accepted"));
        let message = err.to_string();
        assert!(message.contains("damaged.ldb"), "{message}");
        assert!(
            message.contains("truncated") || message.contains("corrupt"),
            "cut at {cut}: {message}"
        );
    }
}

#[test]
fn every_flipped_byte_is_detected() {
    let bytes = db::encode(&small_contents()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("flipped.ldb");
    for i in 0..bytes.len() {
        let mut damaged = bytes.clone();
        damaged[i] ^= 0x5a;
        std::fs::write(&path, &damaged).unwrap();
        let result = Database::open(&path);
        assert!(
            result.is_err(),
            "flipping byte {i} of {} went unnoticed",
            bytes.len()
        );
    }
}

#[test]
fn foreign_and_future_files_are_named_as_such() {
    let bytes = db::encode(&small_contents()).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut foreign = bytes.clone();
    foreign[..8].copy_from_slice(b"NOTADBAT");
    let message = open_bytes(dir.path(), &foreign).unwrap_err().to_string();
    assert!(message.contains("not a latticedb database"), "{message}");
    let mut future = bytes.clone();
    future[8..12].copy_from_slice(&(db::FORMAT_VERSION + 1).to_le_bytes());
    let message = open_bytes(dir.path(), &future).unwrap_err().to_string();
    assert!(
        message.contains("format version 2 is not supported"),
        "{message}"
    );
    let mut longer = bytes.clone();
    longer.extend_from_slice(&[0; 64]);
    let message = open_bytes(dir.path(), &longer).unwrap_err().to_string();
    assert!(message.contains("after the last section"), "{message}");
    let message = Database::open(dir.path().join("missing.ldb"))
        .unwrap_err()
        .to_string();
    assert!(message.contains("missing.ldb"), "{message}");
}
