//! Databases built from a subtask for a test: in memory with their scales (for a predictor), or
//! written to a file and opened.

use std::path::{Path, PathBuf};

use latticedb::build::build;
use latticedb::db::{Contents, Database};
use latticedb::lattice::DirectionSet;
use latticedb::predict::Predictor;
use latticedb::radial::RadialSchedule;
use latticedb::subtask::Subtask;
use tempfile::TempDir;

/// The radial schedule: samples every `epsilon` up to `max_radius` (lattice units).
pub fn schedule(epsilon: f64, max_radius: f64) -> RadialSchedule {
    RadialSchedule {
        epsilon,
        max_radius,
    }
}

/// Builds `task` on `set` with `schedule` (every sample simulated).
pub fn built(task: &dyn Subtask, set: &DirectionSet, schedule: RadialSchedule) -> Contents {
    build(task, set, schedule).unwrap()
}

/// Writes `contents` to `dir/name` and opens it.
pub fn written(dir: &Path, name: &str, contents: &Contents) -> (PathBuf, Database) {
    let path = dir.join(name);
    latticedb::db::write_atomic(&path, contents).unwrap();
    let db = Database::open(&path).unwrap();
    (path, db)
}

/// Builds `task` on `set` with `schedule`, writes it to `dir/name` and opens it.
pub fn database_in(
    dir: &Path,
    name: &str,
    task: &dyn Subtask,
    set: &DirectionSet,
    schedule: RadialSchedule,
) -> (PathBuf, Database) {
    written(dir, name, &built(task, set, schedule))
}

/// Builds `task` on `set` with `schedule` into a file of its own (named after the subtask, in
/// a temporary directory that lives as long as the returned guard) and opens it.
pub fn database(
    task: &dyn Subtask,
    set: &DirectionSet,
    schedule: RadialSchedule,
) -> (TempDir, Database) {
    let dir = tempfile::tempdir().unwrap();
    let name = format!("{}.ldb", task.name());
    let (_, db) = database_in(dir.path(), &name, task, set, schedule);
    (dir, db)
}

/// Built contents and their unit scales: what an in-memory predictor borrows.
pub struct Model {
    /// The built contents.
    pub contents: Contents,
    /// Physical units per lattice unit, one per error coordinate.
    pub scales: Vec<f64>,
}

impl Model {
    /// A predictor over the contents.
    pub fn predictor(&self) -> Predictor<'_> {
        Predictor::from_contents(&self.contents, &self.scales)
    }
}

/// Builds `task` on `set` with `schedule`, kept in memory for [`Model::predictor`].
pub fn model(task: &dyn Subtask, set: &DirectionSet, schedule: RadialSchedule) -> Model {
    let contents = built(task, set, schedule);
    let scales = contents.scales();
    Model { contents, scales }
}

/// The 3D star on the icosahedron with coarse radial steps (0.25 up to D = 2): a small database
/// for edge cases and fuzzing.
pub fn coarse_star_3d() -> Model {
    let star = latticedb::subtask::analytic::Star::standard(3).unwrap();
    model(
        &star,
        &latticedb::lattice::icosahedron(),
        schedule(0.25, 2.0),
    )
}
