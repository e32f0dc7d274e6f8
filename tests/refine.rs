//! Refinement against the analytic star, whose exact boundary is known: every
//! boundary stays bracketed by its simulations and within the tolerance, splitting adds
//! directions where the lattice is coarse and sharpens the predicted boundary, every step is a
//! valid new generation with the round's history, the budget is honoured across reruns, filling simulates what splitting skipped, an
//! error density steers splitting to where its mass meets the boundary, and a refinement killed with SIGKILL leaves the last generation intact (and served) and is
//! continued by a rerun.

mod common;

use std::path::Path;
use std::process::Stdio;
use std::time::{Duration, Instant};

use latticedb::db::{Contents, Database};
use latticedb::lattice;
use latticedb::predict::Predictor;
use latticedb::refine::{check_subtask, plan_step, refine_file, Planned, RefineParams};
use latticedb::subtask::analytic::{GroundTruth, Star};
use latticedb::subtask::{StatusFlags, Subtask};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const EPSILON: f64 = 0.2;
const MAX_RADIUS: f64 = 2.0;

/// The star of `set`'s dimension built on `set` (eps 0.2, D 2) into `dir/name`.
fn star_db(dir: &Path, name: &str, set: &lattice::DirectionSet) -> std::path::PathBuf {
    let star = Star::standard(set.dims()).unwrap();
    let schedule = common::schedule(EPSILON, MAX_RADIUS);
    common::database_in(dir, name, &star, set, schedule).0
}

/// Mean |predicted conservative boundary - true boundary| over random directions.
fn boundary_error(db: &Database, star: &Star) -> f64 {
    let p = Predictor::new(db);
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let n = 4000;
    let mut sum = 0.0;
    for _ in 0..n {
        let mut u: Vec<f64> = (0..db.dims()).map(|_| rng.gen_range(-1.0..1.0)).collect();
        let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
        u.iter_mut().for_each(|x| *x /= norm);
        let e: Vec<f64> = u.iter().map(|x| 0.5 * x).collect();
        let (pr, _) = p.predict(&e).unwrap();
        sum += (pr.boundary_radius_lattice_units.min(MAX_RADIUS)
            - star.boundary_radius(&u).min(MAX_RADIUS))
        .abs();
    }
    sum / n as f64
}

/// Refines `path` with `params` (a budget of 600): the budget is spent, and every round lands in
/// a later generation; returns the rounds landed.
fn refine_600(path: &Path, star: &Star, params: &RefineParams) -> usize {
    let mut generations = Vec::new();
    let summary = refine_file(
        path,
        star,
        params,
        &mut |round, next| generations.push((round.clone(), next.metadata.generation)),
        &|| {},
    )
    .unwrap();
    assert_eq!(summary.stopped, "budget spent");
    assert_eq!(summary.total_refinement_simulations, 600);
    assert!(!generations.is_empty());
    for (i, (round, _)) in generations.iter().enumerate() {
        assert_eq!(round.round, i as u64 + 1);
    }
    assert!(
        generations.windows(2).all(|w| w[0].1 < w[1].1),
        "every round lands in later generations"
    );
    generations.len()
}

/// The file's history accounts for the `rounds` landed and every simulation, and the refined
/// lattice (grown from `n0` directions) has every sample and ray.
fn check_history(db: &Database, rounds: usize, n0: usize) {
    let refinement = db.metadata().refinement.clone().unwrap();
    assert_eq!(refinement.rounds.len(), rounds);
    // The completed rounds and the one the budget cut short account for every simulation.
    assert_eq!(
        refinement.rounds.iter().map(|r| r.simulations).sum::<u64>()
            + refinement
                .round
                .as_ref()
                .map_or(0, |r| r.record.simulations),
        600
    );
    assert_eq!(refinement.initial_simulations, 1 + 12 * 10);
    let n = db.direction_count();
    assert!(n > n0, "splitting added directions ({n0} -> {n})");
    assert_eq!(db.sample_count(), 1 + n * db.radial_steps());
    assert_eq!(db.rays().len(), n);
}

/// The star is star-shaped: at most one boundary per ray, bracketed by a simulated success
/// inside and a simulated failure outside the true boundary; within `tolerance` but where the
/// budget ran out (at most the last round's searches and the boundaries still open).
fn check_brackets(db: &Database, star: &Star, tolerance: f64) {
    let mut wide = 0;
    for j in 0..db.direction_count() {
        let truth = star.boundary_radius(db.cells().direction(j));
        let ray = db.rays().ray(j);
        assert!(ray.len() <= 1, "direction {j}: {ray:?}");
        match ray.first() {
            None => assert!(truth >= MAX_RADIUS - EPSILON, "direction {j}: {truth}"),
            Some(b) => {
                assert!(
                    b.inner <= truth + 1e-12 && b.outer >= truth - 1e-12,
                    "direction {j}: bracket {b:?} misses the truth {truth}"
                );
                if b.outer - b.inner > tolerance + 1e-12 {
                    wide += 1;
                }
            }
        }
    }
    // Brackets stay wide only in a bisection the budget cut short; searched directions land
    // only once bracketed to the tolerance.
    let refinement = db.metadata().refinement.clone().unwrap();
    let bisecting = refinement
        .round
        .as_ref()
        .is_some_and(|r| r.phase == latticedb::db::refinement::Phase::Bisect);
    assert!(
        wide == 0 || bisecting,
        "{wide} brackets wider than the tolerance outside a bisection"
    );
}

/// The samples of the directions added after the first `n0` are unsimulated, their success
/// implied by the radius.
fn check_added_samples(db: &Database, n0: usize) {
    let steps = db.radial_steps();
    let radii = db.success_radii();
    for (j, radius) in radii.iter().enumerate().skip(n0) {
        for s in 1..=steps {
            let f = StatusFlags(db.flags()[1 + j * steps + s - 1]);
            assert!(f.contains(StatusFlags::UNSIMULATED));
            assert_eq!(
                f.contains(StatusFlags::SUCCESS),
                s as f64 * EPSILON <= *radius
            );
        }
    }
}

/// Predictions stay defined everywhere: unsimulated samples carry the previous generation's
/// interpolated outputs.
fn check_predictions_defined(db: &Database) {
    let p = Predictor::new(db);
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    for _ in 0..500 {
        let e: Vec<f64> = (0..3).map(|_| rng.gen_range(-0.8..0.8)).collect();
        let (pr, e_y) = p.predict(&e).unwrap();
        assert!(
            (0.0..=1.0).contains(&pr.success_interpolated) || pr.success_interpolated.is_nan(),
            "{pr:?}"
        );
        assert!(e_y.iter().all(|v| v.is_finite()), "{e:?}: {e_y:?}");
    }
}

/// The budget is the file's: a rerun with `params` does nothing, a larger one continues past
/// `generation`.
fn check_budget_is_the_file_s(path: &Path, star: &Star, params: &RefineParams, generation: u64) {
    let again = refine_file(path, star, params, &mut |_, _| {}, &|| {}).unwrap();
    assert_eq!(again.stopped, "budget spent");
    assert!(again.rounds.is_empty());
    let more = RefineParams {
        max_simulations: 700,
        ..params.clone()
    };
    let more = refine_file(path, star, &more, &mut |_, _| {}, &|| {}).unwrap();
    assert_eq!(more.total_refinement_simulations, 700);
    assert!(Database::open(path).unwrap().metadata().generation > generation);
}

#[test]
fn refinement_sharpens_the_boundary_and_keeps_every_invariant() {
    let dir = tempfile::tempdir().unwrap();
    let path = star_db(dir.path(), "star.ldb", &lattice::geodesic(0).unwrap());
    let star = Star::standard(3).unwrap();
    let before = Database::open(&path).unwrap();
    let error_before = boundary_error(&before, &star);
    let n0 = before.direction_count();
    drop(before);

    let tolerance = EPSILON / 4.0;
    let params = RefineParams {
        max_simulations: 600,
        tolerance: Some(tolerance),
        ..Default::default()
    };
    let rounds = refine_600(&path, &star, &params);
    let db = Database::open(&path).unwrap();
    check_history(&db, rounds, n0);
    check_brackets(&db, &star, tolerance);
    check_added_samples(&db, n0);
    let error_after = boundary_error(&db, &star);
    assert!(
        error_after < 0.7 * error_before,
        "mean boundary error {error_before} -> {error_after}"
    );
    check_predictions_defined(&db);
    let generation = db.metadata().generation;
    drop(db);
    check_budget_is_the_file_s(&path, &star, &params, generation);
}

#[test]
fn filling_simulates_what_splitting_skipped() {
    // 2D with a coarse tolerance: splitting converges, then the unsimulated samples are filled.
    let dir = tempfile::tempdir().unwrap();
    let set = lattice::build(2, lattice::Family::Circle { n: 6 }).unwrap();
    let path = star_db(dir.path(), "star2.ldb", &set);
    let star = Star::standard(2).unwrap();
    let params = RefineParams {
        max_simulations: 100_000,
        tolerance: Some(0.5),
        ..Default::default()
    };
    let summary = refine_file(&path, &star, &params, &mut |_, _| {}, &|| {}).unwrap();
    assert_eq!(summary.stopped, "converged");
    let db = Database::open(&path).unwrap();
    let refinement = db.metadata().refinement.clone().unwrap();
    assert!(refinement.rounds.iter().any(|r| r.directions_added > 0));
    assert!(refinement.rounds.iter().any(|r| r.samples_filled > 0));
    let steps = db.radial_steps();
    let m = db.output_dims();
    for j in 0..db.direction_count() {
        for s in 1..=steps {
            let i = 1 + j * steps + s - 1;
            let f = StatusFlags(db.flags()[i]);
            assert!(
                !f.contains(StatusFlags::UNSIMULATED),
                "sample {i} left unfilled"
            );
            if j >= 6 {
                // A filled sample is exactly what simulating its point gives.
                let r = s as f64 * EPSILON;
                let e: Vec<f64> = db.cells().direction(j).iter().map(|u| r * u).collect();
                let o = star.simulate(&e).unwrap();
                assert_eq!(f.0, o.flags.0);
                let stored: Vec<f32> = o.output.iter().map(|&y| y as f32).collect();
                assert_eq!(&db.outputs()[i * m..(i + 1) * m], &stored[..]);
            }
        }
    }
}

#[test]
fn a_round_on_the_wrong_subtask_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = star_db(dir.path(), "star.ldb", &lattice::geodesic(0).unwrap());
    let db = Database::open(&path).unwrap();
    let contents = Contents::from_database(&db);
    let other = Star::standard(2).unwrap();
    let err = check_subtask(&contents, &other).unwrap_err();
    assert!(err.to_string().contains("star-3d"), "{err}");
    assert!(matches!(
        plan_step(&contents, &RefineParams::default(), 0),
        Ok(Planned::BudgetSpent)
    ));
}

fn generation_on_disk(path: &Path) -> u64 {
    Database::open(path).unwrap().metadata().generation
}

#[test]
fn a_refinement_killed_with_sigkill_leaves_the_last_generation_intact_and_a_rerun_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let name = common::unique("refine-kill");
    let path = star_db(
        dir.path(),
        &format!("{name}.ldb"),
        &lattice::geodesic(1).unwrap(),
    );
    // Killed when dropped, also when an assertion fails.
    let daemon = common::Daemon::serving(dir, path.clone(), &["--watch-interval-ms", "50"]);
    let refine = |budget: &str| {
        let mut c = common::command(&[
            "refine",
            common::s(&path),
            "--quiet",
            "--emulated-cost-ms",
            "4",
            "--max-simulations",
            budget,
            "--growth",
            "0.1",
        ]);
        c.stdout(Stdio::null()).stderr(Stdio::null());
        c
    };
    let mut child = refine("3000").spawn().unwrap();
    // Wait for two rounds to land, then kill in the middle of the next one.
    let started = Instant::now();
    while generation_on_disk(&path) < 3 {
        assert!(
            started.elapsed() < Duration::from_secs(120),
            "no rounds landed"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(150));
    child.kill().unwrap();
    child.wait().unwrap();
    let db = Database::open(&path).expect("the last generation on disk is intact");
    let killed_at = db.metadata().generation;
    let recorded = db.metadata().refinement.as_ref().unwrap().simulations;
    assert!(recorded < 3000, "killed before the end ({recorded})");
    drop(db);
    // The daemon serves that generation.
    let client = daemon.connect();
    common::wait_for_generation(&client, killed_at, Duration::from_secs(20));
    assert!(client.predict(&[0.3, 0.2, -0.1]).is_ok());
    // A rerun continues from it to the same total.
    let status = refine("3000").status().unwrap();
    assert!(status.success());
    let db = Database::open(&path).unwrap();
    assert!(db.metadata().generation > killed_at);
    assert_eq!(db.metadata().refinement.as_ref().unwrap().simulations, 3000);
}

#[test]
fn a_daemon_refining_in_the_background_serves_each_new_generation() {
    let dir = tempfile::tempdir().unwrap();
    let name = common::unique("refine-serve");
    let path = star_db(
        dir.path(),
        &format!("{name}.ldb"),
        &lattice::geodesic(0).unwrap(),
    );
    let initial = Database::open(&path).unwrap().sample_count() as u64;
    let daemon = common::Daemon::serving(
        dir,
        path.clone(),
        &[
            "--watch-interval-ms",
            "50",
            "--refine",
            "--refine-max-simulations",
            "300",
        ],
    );
    let client = daemon.connect();
    let started = Instant::now();
    let mut generations = Vec::new();
    loop {
        let info = client.info().unwrap();
        // Answers keep coming, from the current generation (never an older one).
        let p = client.predict(&[0.2, -0.1, 0.3]).unwrap();
        assert!(p.generation >= info.generation, "{p:?} after {info:?}");
        if generations.last() != Some(&info.generation) {
            generations.push(info.generation);
        }
        if info.simulations == initial + 300 {
            assert!(info.directions > 12, "{info:?}");
            break;
        }
        assert!(
            started.elapsed() < Duration::from_secs(60),
            "refinement did not finish: {info:?}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        generations.len() >= 2 && generations[0] == 1,
        "{generations:?}"
    );
    assert!(
        generations.windows(2).all(|w| w[0] < w[1]),
        "{generations:?}"
    );
    let on_disk = Database::open(&path).unwrap();
    assert_eq!(
        on_disk.metadata().refinement.as_ref().unwrap().simulations,
        300
    );
}

/// Probability, under the zero-mean Gaussian `sigma`, that the conservative verdict of `db`
/// disagrees with the star (Monte Carlo with a fixed seed).
fn misclassified(db: &Database, star: &Star, sigma: &[f64]) -> f64 {
    let p = Predictor::new(db);
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let n = 40_000;
    let mut wrong = 0usize;
    for _ in 0..n {
        let e: Vec<f64> = sigma.iter().map(|s| s * common::normal(&mut rng)).collect();
        let r = e.iter().map(|x| x * x).sum::<f64>().sqrt();
        let u: Vec<f64> = e.iter().map(|x| x / r).collect();
        let truth = r <= star.boundary_radius(&u);
        let (prediction, _) = p.predict(&e).unwrap();
        if prediction.success_conservative != truth {
            wrong += 1;
        }
    }
    wrong as f64 / n as f64
}

#[test]
fn a_density_steers_splitting_to_where_its_mass_meets_the_boundary() {
    // Wide along x, narrow across: the density's mass meets the boundary only near -x (the
    // star's dent there is at 0.9; along +x the region reaches beyond D).
    let sigma = [0.6, 0.12, 0.12];
    let star = Star::standard(3).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let mut rates = Vec::new();
    let mut alignment = Vec::new();
    for (name, density) in [("plain.ldb", None), ("density.ldb", Some(sigma.to_vec()))] {
        let path = star_db(dir.path(), name, &lattice::geodesic(0).unwrap());
        let n0 = Database::open(&path).unwrap().direction_count();
        let params = RefineParams {
            max_simulations: 300,
            tolerance: Some(EPSILON / 4.0),
            sigma: density.clone(),
            ..Default::default()
        };
        refine_file(&path, &star, &params, &mut |_, _| {}, &|| {}).unwrap();
        let db = Database::open(&path).unwrap();
        let rounds = &db.metadata().refinement.as_ref().unwrap().rounds;
        assert!(
            rounds.iter().all(|r| r.sigma == density),
            "the history names the density"
        );
        let added = db.direction_count() - n0;
        assert!(added > 10, "{name}: only {added} directions added");
        let x: f64 = (n0..db.direction_count())
            .map(|j| db.cells().direction(j)[0].abs())
            .sum::<f64>()
            / added as f64;
        alignment.push(x);
        rates.push(misclassified(&db, &star, &sigma));
    }
    assert!(
        alignment[1] > alignment[0] + 0.2,
        "mean |u_x| of the added directions: plain {:.3}, for the density {:.3}",
        alignment[0],
        alignment[1]
    );
    assert!(
        rates[1] < 0.5 * rates[0],
        "misclassified under the density: plain {:.4}, for the density {:.4}",
        rates[0],
        rates[1]
    );
}

#[test]
fn a_density_of_the_wrong_dimension_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = star_db(dir.path(), "star.ldb", &lattice::geodesic(0).unwrap());
    let db = Database::open(&path).unwrap();
    let contents = Contents::from_database(&db);
    for sigma in [vec![0.1, 0.2], vec![0.1, f64::NAN, 0.1], vec![0.0]] {
        let params = RefineParams {
            sigma: Some(sigma.clone()),
            ..Default::default()
        };
        let err = plan_step(&contents, &params, 10).unwrap_err();
        assert!(
            err.to_string().contains("standard deviations"),
            "{sigma:?}: {err}"
        );
    }
    // One value is every coordinate's, and the history records it per coordinate.
    let params = RefineParams {
        sigma: Some(vec![0.5]),
        ..Default::default()
    };
    match plan_step(&contents, &params, 10).unwrap() {
        Planned::Step(step) => assert_eq!(step.round.sigma, Some(vec![0.5; 3])),
        other => panic!("no step: {other:?}"),
    }
    drop(db);
    // The command line: a wrong count is refused before anything is simulated, one value is
    // every coordinate's and lands in the history.
    let refine = |sigma: &str| {
        common::run(&[
            "refine",
            common::s(&path),
            "--quiet",
            "--sigma",
            sigma,
            "--max-simulations",
            "40",
        ])
    };
    let stderr = common::failed(refine("0.5,0.5"));
    assert!(stderr.contains("--sigma has 2 values"), "{stderr}");
    assert!(Database::open(&path)
        .unwrap()
        .metadata()
        .refinement
        .is_none());
    common::ok(refine("0.5"));
    let db = Database::open(&path).unwrap();
    let rounds = &db.metadata().refinement.as_ref().unwrap().rounds;
    assert!(!rounds.is_empty());
    assert!(rounds.iter().all(|r| r.sigma == Some(vec![0.5; 3])));
    let info = common::json(common::run(&["info", common::s(&path), "--json"]));
    assert_eq!(info["refinement_sigma"], serde_json::json!([0.5, 0.5, 0.5]));
}
