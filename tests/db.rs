//! The .ldb file: round trip, atomic replace, outputs in f32, and refusal of every kind of
//! damaged, crafted or non-regular file; a reader's snapshot survives the file changing. (Older
//! formats: tests/upgrade.rs.)

mod common;

use std::path::Path;

use latticedb::db::{self, Contents, Database, DbError};
use latticedb::lattice;
use latticedb::subtask::analytic::Star;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The 3D star on the icosahedron (eps 0.5, D 2): 1 + 12 * 4 samples.
fn small_contents() -> Contents {
    let star = Star::standard(3).unwrap();
    common::built(&star, &lattice::icosahedron(), common::schedule(0.5, 2.0))
}

#[test]
fn a_written_database_reads_back_identically() {
    let contents = small_contents();
    let dir = tempfile::tempdir().unwrap();
    let (_, read) = common::written(dir.path(), "star3.ldb", &contents);
    let (a, b) = (contents.cells.as_ref(), read.cells());
    assert_eq!(a.directions, b.directions);
    assert_eq!(a.records, b.records);
    assert_eq!(a.start, b.start);
    assert_eq!(a.guide, b.guide);
    assert_eq!(read.flags(), &contents.flags[..]);
    assert_eq!(read.outputs(), &contents.outputs[..]);
    assert_eq!(read.rays().offsets, &contents.rays.offsets[..]);
    assert_eq!(read.rays().boundaries, &contents.rays.boundaries[..]);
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
    let (path, old) = common::written(dir.path(), "db.ldb", &contents);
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
        message.contains(&format!(
            "format version {} is not supported",
            db::FORMAT_VERSION + 1
        )),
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

#[test]
fn outputs_are_stored_in_f32_and_what_f32_cannot_hold_is_refused() {
    assert_eq!(db::store_output(0.1), Some(0.1f32));
    assert_eq!(
        db::store_output(-0.0).map(f32::to_bits),
        Some((-0.0f32).to_bits())
    );
    assert_eq!(db::store_output(f64::from(f32::MAX)), Some(f32::MAX));
    for bad in [
        f64::NAN,
        f64::INFINITY,
        f64::NEG_INFINITY,
        1e39,
        -1e39,
        f64::MAX,
    ] {
        assert_eq!(db::store_output(bad), None, "{bad}");
    }
}

#[test]
fn non_regular_files_are_refused_at_once_with_what_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let fifo = dir.path().join("pipe.ldb");
    let status = std::process::Command::new("mkfifo")
        .arg(&fifo)
        .status()
        .unwrap();
    assert!(status.success());
    let socket_path = dir.path().join("socket.ldb");
    let _socket = std::os::unix::net::UnixListener::bind(&socket_path).unwrap();
    for (path, kind) in [
        (fifo.as_path(), "a FIFO"),
        (dir.path(), "a directory"),
        (Path::new("/dev/null"), "a character device"),
        (socket_path.as_path(), "a socket"),
    ] {
        let started = std::time::Instant::now();
        let err = Database::open(path).unwrap_err();
        assert!(started.elapsed() < std::time::Duration::from_secs(1));
        let message = err.to_string();
        assert!(message.contains(kind), "{}: {message}", path.display());
        assert!(message.contains(&path.display().to_string()), "{message}");
    }
    // An I/O error is said once.
    let message = Database::open(dir.path().join("missing.ldb"))
        .unwrap_err()
        .to_string();
    assert_eq!(message.matches("No such file").count(), 1, "{message}");
}

#[test]
fn a_snapshot_is_unchanged_by_writes_truncation_and_deletion_of_its_file() {
    let contents = small_contents();
    let dir = tempfile::tempdir().unwrap();
    let (path, database) = common::written(dir.path(), "served.ldb", &contents);
    let predictor = latticedb::predict::Predictor::new(&database);
    let query = [0.4, -0.3, 0.2];
    let before = predictor.predict(&query).unwrap();
    // Overwritten in place (what `cp` does), with other bytes of the same length.
    let mut other = db::encode(&small_contents()).unwrap();
    for b in other.iter_mut().skip(600) {
        *b = 0xff;
    }
    std::fs::write(&path, &other).unwrap();
    assert_eq!(predictor.predict(&query).unwrap(), before);
    // Truncated: no SIGBUS, same answers.
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(100)
        .unwrap();
    assert_eq!(predictor.predict(&query).unwrap(), before);
    std::fs::remove_file(&path).unwrap();
    assert_eq!(predictor.predict(&query).unwrap(), before);
    assert_eq!(database.flags(), &contents.flags[..]);
}

#[test]
fn a_huge_sparse_file_is_refused_without_reading_it() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("sparse.ldb");
    let mut bytes = db::encode(&small_contents()).unwrap();
    bytes.truncate(4096);
    std::fs::write(&path, &bytes).unwrap();
    // 4 GB, almost all of it a hole.
    std::fs::OpenOptions::new()
        .write(true)
        .open(&path)
        .unwrap()
        .set_len(4 << 30)
        .unwrap();
    let started = std::time::Instant::now();
    let message = Database::open(&path).unwrap_err().to_string();
    assert!(
        started.elapsed() < std::time::Duration::from_secs(1),
        "{message}"
    );
    assert!(
        message.contains("bytes after the last section"),
        "{message}"
    );
}

/// `contents` changed by `edit`, encoded with valid checksums, opened: what a crafted file or a
/// writer's bug looks like.
fn open_crafted(edit: impl FnOnce(&mut Contents)) -> Result<Database, DbError> {
    let mut contents = small_contents();
    edit(&mut contents);
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("crafted.ldb");
    std::fs::write(&path, db::encode(&contents)?).unwrap();
    Database::open(&path)
}

/// Asserts that a crafted file (`what`) was refused with a message containing `needle`.
fn refused(what: &str, r: Result<Database, DbError>, needle: &str) {
    match r {
        Ok(_) => panic!("{what}: accepted"),
        Err(e) => {
            let m = e.to_string();
            assert!(m.contains(needle), "{what}: {m}");
        }
    }
}

#[test]
fn a_crafted_radial_grid_with_valid_checksums_is_refused() {
    // D far beyond the radial grid: 1e300 with 4 steps of 0.5.
    refused(
        "D of 1e300",
        open_crafted(|c| c.metadata.max_radius = 1e300),
        "steps",
    );
}

#[test]
fn crafted_adjacency_with_valid_checksums_is_refused() {
    // A neighbour that does not share the face.
    refused(
        "wrong neighbour",
        open_crafted(|c| {
            let view = c.cells.as_ref();
            let mut records = view.records.to_vec();
            let wrong = (1..view.len())
                .find(|&x| !view.cell_neighbours(0).contains(&(x as u32)))
                .unwrap();
            // Cell 0's first neighbour: the 24 bits after its K normal coordinates.
            set_neighbour(&mut records, view.dims, 0, 0, wrong as u32);
            c.cells = crafted_cells(&c.cells, Some(records), None);
        }),
        "do not share the face",
    );
    // A neighbour that shares the face but names another cell in its place (cell 0 is checked
    // first, so its complaint is the one reported).
    refused(
        "neighbour not named back",
        open_crafted(|c| {
            let view = c.cells.as_ref();
            let mut records = view.records.to_vec();
            let other = view.cell_neighbours(0)[0] as usize;
            let slot = view
                .cell_neighbours(other)
                .iter()
                .position(|&x| x == 0)
                .unwrap();
            let elsewhere = (1..view.len())
                .find(|&x| x != other && !view.cell_neighbours(other).contains(&(x as u32)))
                .unwrap();
            set_neighbour(&mut records, view.dims, other, slot, elsewhere as u32);
            c.cells = crafted_cells(&c.cells, Some(records), None);
        }),
        "does not name its neighbour 0 back",
    );
}

#[test]
fn crafted_geometry_with_valid_checksums_is_refused() {
    // Cells whose corners are other directions than they were built on (two swapped): the
    // structure holds, the geometry does not (the stored normals no longer fit the corners).
    refused(
        "directions swapped",
        open_crafted(|c| {
            let view = c.cells.as_ref();
            let mut directions = view.directions.to_vec();
            for i in 0..3 {
                directions.swap(i, 3 * 5 + i);
            }
            c.cells = crafted_cells(&c.cells, None, Some(directions));
        }),
        "stored normal is not its facet's",
    );
    // A normal that would send walks astray: one coordinate of cell 3's off by 1 %.
    refused(
        "normal tampered",
        open_crafted(|c| {
            let view = c.cells.as_ref();
            let mut records = view.records.to_vec();
            let at = 3 * latticedb::cells::record_bytes(view.dims);
            let y = f32::from_le_bytes(records[at..at + 4].try_into().unwrap());
            records[at..at + 4].copy_from_slice(&(y * 1.01 + 0.01).to_le_bytes());
            c.cells = crafted_cells(&c.cells, Some(records), None);
        }),
        "stored normal is not its facet's",
    );
}

#[test]
fn crafted_ray_boundaries_with_valid_checksums_are_refused() {
    // A boundary beyond D, and brackets out of order.
    refused(
        "boundary beyond D",
        open_crafted(|c| c.rays.boundaries[0].outer = 3.0),
        "ray boundaries",
    );
    refused(
        "brackets reversed",
        open_crafted(|c| {
            let b = &mut c.rays.boundaries[0];
            std::mem::swap(&mut b.inner, &mut b.outer);
        }),
        "ray boundaries",
    );
    // An offset past the boundaries that a later one comes back from (found by tests/fuzz.rs:
    // it once made validation itself read out of bounds).
    refused(
        "ray offset past the end",
        open_crafted(|c| {
            let count = c.rays.boundaries.len() as u32;
            c.rays.offsets[1] = count + 5;
        }),
        "ray 0 has offsets",
    );
    // Rays that do not cover the boundaries.
    refused(
        "ray offsets",
        open_crafted(|c| {
            let n = c.rays.offsets.len();
            c.rays.offsets[n - 1] = 0;
        }),
        "ray",
    );
}

/// Sets neighbour `j` of `cell` in records of `dims` dimensions (format 4: 24 bits, little
/// endian, after the K f32 normal coordinates).
fn set_neighbour(records: &mut [u8], dims: usize, cell: usize, j: usize, to: u32) {
    let at = cell * latticedb::cells::record_bytes(dims) + 4 * dims + 3 * j;
    records[at..at + 3].copy_from_slice(&to.to_le_bytes()[..3]);
}

/// Cells with other records or other directions (bypassing every check, as a crafted file
/// would).
fn crafted_cells(
    cells: &latticedb::cells::Cells,
    records: Option<Vec<u8>>,
    directions: Option<Vec<f64>>,
) -> latticedb::cells::Cells {
    let view = cells.as_ref();
    let records = records.unwrap_or_else(|| view.records.to_vec());
    let directions = directions.unwrap_or_else(|| view.directions.to_vec());
    let crafted = latticedb::cells::CellsRef {
        records: &records,
        directions: &directions,
        ..view
    };
    latticedb::cells::Cells::from_ref(&crafted, cells.jitter())
}

#[test]
fn a_6d_database_of_1004_directions_fits_in_8_mb() {
    // The size the daemon maps for the paper's main case: 54-byte cell records and a guide
    // held to 4 buckets per cell once it outgrows 1 MB (8 below that, as on small lattices).
    let contents = common::built(
        &Star::standard(6).unwrap(),
        &lattice::lovisolo_with_count(6, 1004).unwrap(),
        common::schedule(0.1, 2.0),
    );
    let dir = tempfile::tempdir().unwrap();
    let (path, database) = common::written(dir.path(), "star-6d-1004.ldb", &contents);
    let cells = database.cells().len() as u64;
    let sections = database.section_bytes();
    let bytes = |section| {
        sections
            .iter()
            .find(|(s, _)| *s == section)
            .map(|&(_, b)| b)
    };
    assert_eq!(bytes(db::Section::Cells), Some(54 * cells));
    let guide = bytes(db::Section::Guide).unwrap() / 4;
    assert!(
        guide <= 4 * cells && guide > (1 << 18) / 2,
        "{guide} guide buckets for {cells} cells"
    );
    let file = std::fs::metadata(&path).unwrap().len();
    assert_eq!(file, database.file_bytes() as u64);
    assert!(file <= 8_000_000, "{file} bytes");
}
