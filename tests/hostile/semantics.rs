//! Files whose checksums are right but whose sections disagree: boundaries that contradict
//! the samples they came from, a refinement record no refinement writes, old-format files whose
//! header and metadata disagree or whose neighbours do not fit 24 bits. Each is refused when it
//! is opened or upgraded, and `refine` on a crafted record stops at once, writing nothing.

use std::time::Duration;

use latticedb::db::refinement::{
    Phase, Refinement, RefinementRound, RoundState, Search, SearchStage,
};
use latticedb::db::{Contents, Database};
use latticedb::radial::{Boundary, Rays};

use crate::common::{self, bounded, s};

/// The 2D star built small, as contents to tamper with.
fn star() -> Contents {
    let task = latticedb::subtask::builtin("star", 2).unwrap();
    let set = latticedb::lattice::circle(6).unwrap();
    common::built(task.as_ref(), &set, common::schedule(0.25, 2.0))
}

fn refused(contents: &Contents, expected: &str) {
    let bytes = latticedb::db::encode(contents).unwrap();
    let e = Database::from_bytes("crafted.ldb", &bytes)
        .unwrap_err()
        .to_string();
    assert!(e.contains(expected), "expected {expected:?} in: {e}");
}

#[test]
fn boundaries_that_contradict_their_samples_are_refused() {
    let honest = star();
    Database::from_bytes("honest.ldb", &latticedb::db::encode(&honest).unwrap()).unwrap();
    // Every sample but the origin's failed, while the boundaries bracket successes.
    let mut failed = honest.clone();
    for f in failed.flags.iter_mut().skip(1) {
        *f = 0;
    }
    refused(&failed, "failed, but the ray's boundaries say it succeeds");
    // No boundary anywhere, while samples fail.
    let mut unbounded = honest.clone();
    unbounded.rays = Rays::from_lists(vec![Vec::<Boundary>::new(); 6]);
    refused(&unbounded, "but the ray's boundaries say it succeeds");
}

/// `contents` with a round in progress whose one search is `search`.
fn in_progress(contents: &Contents, tolerance: f64, search: Search) -> Contents {
    let mut c = contents.clone();
    let record = RefinementRound {
        round: 1,
        simulations: 0,
        directions_before: 6,
        directions_added: 0,
        directions_bisected: 0,
        samples_filled: 0,
        tolerance,
        sigma: None,
    };
    c.metadata.refinement = Some(Refinement {
        rounds: Vec::new(),
        simulations: 0,
        initial_simulations: c.simulations(),
        criterion: "recorded".into(),
        round: Some(RoundState {
            number: 1,
            phase: Phase::Search,
            tolerance,
            sigma: None,
            record,
            searches: vec![search],
        }),
        last_step: None,
    });
    c
}

#[test]
fn a_refinement_record_no_refinement_writes_is_refused_and_refine_stops_at_once() {
    let honest = star();
    let search = Search {
        direction: vec![0.6, 0.8],
        stage: SearchStage::Bisect,
        guess: 1.0,
        lo: 0.5,
        hi: Some(1.5),
        step: 0.1,
    };
    Database::from_bytes(
        "ok.ldb",
        &latticedb::db::encode(&in_progress(&honest, 0.1, search.clone())).unwrap(),
    )
    .unwrap();
    refused(
        &in_progress(&honest, -0.1, search.clone()),
        "positive tolerance",
    );
    let backwards = Search {
        lo: 1.5,
        hi: Some(0.5),
        ..search.clone()
    };
    refused(&in_progress(&honest, 0.1, backwards), "is not inside [0, D");
    let still = Search {
        step: 0.0,
        ..search.clone()
    };
    refused(&in_progress(&honest, 0.1, still), "the step positive");
    // And the command line: refused at open, in time, nothing written beside the file.
    let dir = tempfile::tempdir().unwrap();
    let bytes = latticedb::db::encode(&in_progress(&honest, -0.1, search)).unwrap();
    let path = dir.path().join("crafted.ldb");
    std::fs::write(&path, &bytes).unwrap();
    bounded(
        &["refine", s(&path), "--max-simulations", "100", "--quiet"],
        None,
        Duration::from_secs(20),
    )
    .refused("positive tolerance", 200);
    assert_eq!(
        std::fs::read_dir(dir.path()).unwrap().count(),
        1,
        "left files behind"
    );
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
}

/// Recomputes every section checksum and the header's of an old (version 2 to 4) file.
fn reseal_old(bytes: &mut [u8], sections: usize) {
    let pad = |n: usize| (64 - n % 64) % 64;
    for i in 0..sections {
        let at = 128 + 32 * i;
        let offset = u64::from_le_bytes(bytes[at + 8..at + 16].try_into().unwrap()) as usize;
        let length = u64::from_le_bytes(bytes[at + 16..at + 24].try_into().unwrap()) as usize;
        let end = offset + length;
        let crc = crc32fast::hash(&bytes[offset..end + pad(end)]);
        bytes[at + 4..at + 8].copy_from_slice(&crc.to_le_bytes());
    }
    let table_end = 128 + 32 * sections;
    let first = table_end + pad(table_end);
    let mut header = bytes[..128].to_vec();
    header[44..48].fill(0);
    let mut hasher = crc32fast::Hasher::new();
    hasher.update(&header);
    hasher.update(&bytes[128..first]);
    let crc = hasher.finalize();
    bytes[44..48].copy_from_slice(&crc.to_le_bytes());
}

/// `upgrade` of a copy of fixture `name` changed by `tamper` (then resealed) fails with
/// `expected`, leaving the file as it was.
fn upgrade_refuses(name: &str, sections: usize, tamper: impl Fn(&mut Vec<u8>), expected: &str) {
    let dir = tempfile::tempdir().unwrap();
    let mut bytes = std::fs::read(common::fixture(name)).unwrap();
    tamper(&mut bytes);
    reseal_old(&mut bytes, sections);
    let path = dir.path().join(name);
    std::fs::write(&path, &bytes).unwrap();
    bounded(&["upgrade", s(&path)], None, Duration::from_secs(20)).refused(expected, 200);
    assert_eq!(std::fs::read(&path).unwrap(), bytes, "{name} was changed");
}

/// The metadata section of a version-2 (10th of 11) or later (9th of 10) file.
fn metadata_range(bytes: &[u8], index: usize) -> std::ops::Range<usize> {
    let at = 128 + 32 * index;
    let offset = u64::from_le_bytes(bytes[at + 8..at + 16].try_into().unwrap()) as usize;
    let length = u64::from_le_bytes(bytes[at + 16..at + 24].try_into().unwrap()) as usize;
    offset..offset + length
}

fn set_f64(bytes: &mut [u8], at: usize, value: f64) {
    bytes[at..at + 8].copy_from_slice(&value.to_le_bytes());
}

#[test]
fn an_old_file_whose_header_and_metadata_disagree_is_not_converted() {
    const MAX_RADIUS: usize = 56;
    const EPSILON: usize = 64;
    for (name, sections) in [
        ("place-2d-6-v2.ldb", 11),
        ("place-2d-6-v3.ldb", 10),
        ("place-2d-6-v4.ldb", 10),
    ] {
        upgrade_refuses(name, sections, |b| set_f64(b, EPSILON, f64::NAN), "epsilon");
        upgrade_refuses(name, sections, |b| set_f64(b, MAX_RADIUS, -1.5), "D = -1.5");
        let doubled = |b: &mut Vec<u8>| {
            let e = f64::from_le_bytes(b[EPSILON..EPSILON + 8].try_into().unwrap());
            set_f64(b, EPSILON, 2.0 * e);
        };
        upgrade_refuses(name, sections, doubled, "steps");
        let generation = |b: &mut Vec<u8>| {
            let range = metadata_range(b, sections - 1);
            let text = String::from_utf8(b[range.clone()].to_vec()).unwrap();
            let changed = text.replace("\"generation\":1", "\"generation\":9");
            assert_ne!(changed, text);
            b[range].copy_from_slice(changed.as_bytes());
        };
        upgrade_refuses(
            name,
            sections,
            generation,
            "generation 9 is not the header's 1",
        );
    }
    // A neighbour index beyond 24 bits is refused, not cut to another cell's.
    let beyond = |b: &mut Vec<u8>| {
        let at = 128 + 32 * 2;
        let offset = u64::from_le_bytes(b[at + 8..at + 16].try_into().unwrap()) as usize;
        let n = u32::from_le_bytes(b[offset..offset + 4].try_into().unwrap());
        b[offset..offset + 4].copy_from_slice(&(n + (1 << 24)).to_le_bytes());
    };
    upgrade_refuses("place-2d-6-v2.ldb", 11, beyond, "neighbour index 1677");
}
