//! The daemon's request handlers: arbitrary bytes as every request type, answered by a small
//! star database (`latticedb::fuzzing::requests`).
#![no_main]
use std::sync::OnceLock;

use latticedb::daemon::answers::Loaded;

fn loaded() -> &'static Loaded {
    static LOADED: OnceLock<Loaded> = OnceLock::new();
    LOADED.get_or_init(|| {
        let contents = latticedb::build::build(
            &latticedb::subtask::analytic::Star::standard(3).expect("a star"),
            &latticedb::lattice::icosahedron(),
            latticedb::radial::RadialSchedule {
                epsilon: 0.25,
                max_radius: 2.0,
            },
        )
        .expect("a build");
        let bytes = latticedb::db::encode(&contents).expect("an encoding");
        Loaded::new(latticedb::db::Database::from_bytes("star.ldb", &bytes).expect("a database"))
    })
}

libfuzzer_sys::fuzz_target!(|data: &[u8]| latticedb::fuzzing::requests(loaded(), data));
