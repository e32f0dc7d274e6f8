//! Shared by the benchmarks: the database they measure on.

use std::path::{Path, PathBuf};

use latticedb::build::build;
use latticedb::db;
use latticedb::lattice::DirectionSet;
use latticedb::radial::RadialSchedule;
use latticedb::subtask::analytic::Star;

/// The star subtask on `set` (epsilon 0.1, D 3: 30 121 samples on the 6D lattice of 1004
/// directions), written to `dir/NAME.ldb`.
pub fn star_file(dir: &Path, name: &str, set: &DirectionSet) -> PathBuf {
    let task = Star::standard(set.dims()).unwrap();
    let schedule = RadialSchedule {
        epsilon: 0.1,
        max_radius: 3.0,
    };
    let path = dir.join(format!("{name}.ldb"));
    db::write_atomic(&path, &build(&task, set, schedule).unwrap()).unwrap();
    path
}
