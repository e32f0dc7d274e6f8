//! The shipped databases in data/: each matches the code that would regenerate it (subtask
//! parameters, engine settings, lattice, and re-simulated samples bit for bit), and a validation
//! against real simulations of the 2D grasp gives the paper's quality of prediction.

use std::path::{Path, PathBuf};
use std::process::Command;

use latticedb::cells::Cells;
use latticedb::db::Database;
use latticedb::lattice;
use latticedb::subtask;

fn shipped() -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("data");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "ldb"))
        .collect();
    files.sort();
    files
}

#[test]
fn the_paper_s_2d_and_a_3d_database_are_shipped() {
    let names: Vec<String> = shipped()
        .iter()
        .map(|p| p.file_stem().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "grasp-2d-6",
        "grasp-2d-12",
        "place-2d-6",
        "place-2d-12",
        "grasp-3d-42",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "data/{want}.ldb missing: {names:?}"
        );
    }
    let total: u64 = shipped().iter().map(|p| p.metadata().unwrap().len()).sum();
    assert!(total < 4 << 20, "shipped data is {total} bytes");
}

#[test]
fn shipped_databases_match_the_code_that_regenerates_them() {
    for path in shipped() {
        let db = Database::open(&path).unwrap();
        let meta = db.metadata();
        let task = subtask::builtin_for(&meta.subtask, &meta.subtask_parameters)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(meta.simulator, task.simulator(), "{}", path.display());
        assert_eq!(meta.error_axes, task.error_axes(), "{}", path.display());
        // The lattice rebuilds to the same (jittered) directions, bit for bit.
        let set = lattice::build(db.dims(), meta.lattice).unwrap();
        let cells = Cells::build(&set).unwrap();
        assert_eq!(
            cells.directions(),
            db.cells().directions,
            "{}",
            path.display()
        );
        // Re-simulating stored samples gives the stored outcomes bit for bit (as stored: the
        // simulated f64 rounded to f32).
        let schedule = db.schedule();
        let m = db.output_dims();
        let last = db.sample_count() - 1;
        for index in [0, 1 + db.radial_steps() / 2, last] {
            let scaled = db
                .layout()
                .point(db.cells().directions, db.dims(), &schedule, index);
            let physical: Vec<f64> = meta
                .error_axes
                .iter()
                .zip(&scaled)
                .map(|(a, s)| a.to_physical(*s))
                .collect();
            let o = task.simulate(&physical).unwrap();
            assert_eq!(
                o.flags.0,
                db.flags()[index],
                "{} sample {index}",
                path.display()
            );
            let stored: Vec<f32> = o
                .output
                .iter()
                .map(|&y| latticedb::db::store_output(y).unwrap())
                .collect();
            assert_eq!(
                stored,
                &db.outputs()[index * m..(index + 1) * m],
                "{} sample {index}",
                path.display()
            );
        }
    }
}

#[test]
fn validating_the_shipped_2d_grasp_reproduces_the_paper_s_quality() {
    // 400 of the paper's 4000 perturbations keep the test short; docs/validation.md has the
    // full run. The conservative region must be right at least as often as the paper's (96 %
    // with 12 directions) within the sampling error of 400 draws, and almost never optimistic.
    let dir = tempfile::tempdir().unwrap();
    let file = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/grasp-2d-12.ldb");
    let overlay = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/grasp-2d-6.ldb");
    let out = Command::new(env!("CARGO_BIN_EXE_latticedb"))
        .args(["validate", file.to_str().unwrap(), "--perturbations", "400"])
        .args(["--sigma", "0.02", "--seed", "3", "--quiet", "--json"])
        .args(["--overlay", overlay.to_str().unwrap()])
        .args(["--out", dir.path().to_str().unwrap()])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let c = &v["conservative"];
    let accuracy = c["accuracy"].as_f64().unwrap();
    let fp = c["false_positive_rate_among_failures"].as_f64().unwrap();
    eprintln!("grasp-2d-12, 400 perturbations: accuracy {accuracy}, FP among failures {fp}");
    assert!(accuracy >= 0.94, "accuracy {accuracy}");
    assert!(fp <= 0.02, "false positives among failures {fp}");
    let counts = &c["counts"];
    for key in ["true_positive", "true_negative"] {
        assert!(
            counts[key].as_u64().unwrap() > 50,
            "{key}: both classes represented"
        );
    }
    for name in [
        "histogram.png",
        "histogram.svg",
        "regions.png",
        "regions.svg",
        "report.json",
    ] {
        let p = dir.path().join(name);
        assert!(
            p.metadata().map(|m| m.len() > 1000).unwrap_or(false),
            "{name}"
        );
    }
    let png = std::fs::read(dir.path().join("regions.png")).unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n");
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("report.json")).unwrap()).unwrap();
    assert_eq!(report["perturbations"].as_array().unwrap().len(), 400);
}
