//! Subtasks: the analytic ones' exact boundaries, non-convexity, units and input checks; a
//! Rapier episode's outcome bit-identical on any thread.

mod common;

use std::sync::Arc;

use common::physical_at;
use latticedb::lattice;
use latticedb::subtask::analytic::{Ellipsoid, GroundTruth, Star};
use latticedb::subtask::{self, pose_axes, Outcome, Subtask, SubtaskError, Unit};
use proptest::prelude::*;
use rayon::prelude::*;

fn subtasks(dims: usize) -> Vec<Box<dyn GroundTruthTask>> {
    vec![
        Box::new(Ellipsoid::standard(dims).unwrap()),
        Box::new(Star::standard(dims).unwrap()),
    ]
}

trait GroundTruthTask: GroundTruth {}
impl<T: GroundTruth> GroundTruthTask for T {}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(300))]

    /// Just inside the stated boundary radius succeeds, just outside fails, in K = 2, 3 and 6.
    #[test]
    fn boundary_radius_is_exact(dims in prop::sample::select(vec![2usize, 3, 6]), raw in prop::collection::vec(-1.0f64..1.0, 6)) {
        let mut u = raw[..dims].to_vec();
        prop_assume!(lattice::normalise(&mut u) > 1e-3);
        for task in subtasks(dims) {
            let r = task.boundary_radius(&u);
            prop_assert!(r > 0.0 && r.is_finite());
            prop_assert!(task.simulate(&physical_at(&*task, &u, r * (1.0 - 1e-9))).unwrap().success());
            prop_assert!(!task.simulate(&physical_at(&*task, &u, r * (1.0 + 1e-9))).unwrap().success());
            // Star-shaped: everything closer along the ray succeeds too.
            prop_assert!(task.simulate(&physical_at(&*task, &u, r * 0.5)).unwrap().success());
        }
    }
}

#[test]
fn origin_succeeds_and_outputs_have_the_right_shape() {
    for dims in [2, 3, 6] {
        for task in subtasks(dims) {
            assert_eq!(task.error_dims(), dims);
            assert_eq!(task.output_dims(), dims);
            let o = task.simulate(&vec![0.0; dims]).unwrap();
            assert!(o.success());
            assert_eq!(o.output.len(), dims);
            assert!(o.output.iter().all(|y| *y == 0.0));
        }
    }
}

#[test]
fn star_region_is_not_convex() {
    // Two successful errors on neighbouring lobes whose midpoint lies in the notch between them.
    let star = Star::standard(2).unwrap();
    let at = |angle: f64, r: f64| physical_at(&star, &[angle.cos(), angle.sin()], r);
    let (a, b) = (
        at(0.0, 1.3 * 1.5),
        at(2.0 * std::f64::consts::PI / 3.0, 1.3 * 1.5),
    );
    assert!(star.simulate(&a).unwrap().success());
    assert!(star.simulate(&b).unwrap().success());
    let mid: Vec<f64> = a.iter().zip(&b).map(|(x, y)| 0.5 * (x + y)).collect();
    assert!(!star.simulate(&mid).unwrap().success());
    // The ellipsoid is convex: the same construction stays inside.
    let ell = Ellipsoid::standard(2).unwrap();
    let u = [[1.0, 0.0], [-0.5, 0.75f64.sqrt()]];
    let p: Vec<Vec<f64>> = u
        .iter()
        .map(|d| physical_at(&ell, d, 0.999 * ell.boundary_radius(d)))
        .collect();
    let mid: Vec<f64> = p[0].iter().zip(&p[1]).map(|(x, y)| 0.5 * (x + y)).collect();
    assert!(ell.simulate(&mid).unwrap().success());
}

#[test]
fn output_error_is_smooth_and_nonlinear() {
    let star = Star::standard(3).unwrap();
    let e = |x: f64| star.simulate(&[x, 0.0, 0.0]).unwrap().output[0];
    // Not linear: the midpoint value differs from the mean of the ends.
    let (a, b) = (e(0.0), e(2.0));
    assert!((e(1.0) - 0.5 * (a + b)).abs() > 0.1);
    // Smooth: a small step changes the output a little.
    assert!((e(1.000001) - e(1.0)).abs() < 1e-5);
}

/// An outcome's flags and the bits of its outputs (`==` on f64 would call -0.0 and 0.0 equal).
fn bits(o: &Outcome) -> (u32, Vec<u64>) {
    (o.flags.0, o.output.iter().map(|v| v.to_bits()).collect())
}

#[test]
fn a_rapier_episode_is_bit_identical_on_another_thread_and_on_a_pool() {
    // A closed form is deterministic by construction; a physics episode is where determinism
    // can fail (state kept between episodes or per thread, a solver whose order depends on the
    // pool). One 2D grasp episode (about 50 ms) 12 mm across the fingers, where the part slides
    // in its pocket: contacts decide the outcome.
    let task: Arc<dyn Subtask> = Arc::from(subtask::builtin("grasp", 2).unwrap());
    let error = [0.012, 0.006];
    let main = bits(&task.simulate(&error).unwrap());
    let on_thread = {
        let task = Arc::clone(&task);
        std::thread::spawn(move || bits(&task.simulate(&error).unwrap()))
            .join()
            .unwrap()
    };
    assert_eq!(main, on_thread, "on another thread");
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(2)
        .build()
        .unwrap();
    let pooled: Vec<(u32, Vec<u64>)> = pool.install(|| {
        (0..2)
            .into_par_iter()
            .map(|_| bits(&task.simulate(&error).unwrap()))
            .collect()
    });
    for (run, got) in pooled.iter().enumerate() {
        assert_eq!(&main, got, "run {run} on a rayon pool");
    }
    // Not a degenerate comparison: the part moved, and a micrometre more error changes the
    // bits (the scene is in f32 centimetres: a nanometre would not).
    assert!(main.1.iter().any(|&b| f64::from_bits(b) != 0.0), "{main:?}");
    let nearby = bits(&task.simulate(&[error[0] + 1e-6, error[1]]).unwrap());
    assert_ne!(main, nearby, "the outputs do not depend on the error");
}

#[test]
fn bad_inputs_are_clear_errors() {
    let task = Ellipsoid::standard(3).unwrap();
    assert_eq!(
        task.simulate(&[0.0, 0.0]),
        Err(SubtaskError::WrongDims {
            expected: 3,
            got: 2
        })
    );
    assert!(matches!(
        task.simulate(&[0.0, f64::NAN, 0.0]),
        Err(SubtaskError::NonFinite { index: 1, .. })
    ));
    assert!(Star::standard(1).is_err());
    assert!(Star::new(pose_axes(2), -1.0, 0.4).is_err());
    assert!(Star::new(pose_axes(2), 1.0, 1.0).is_err());
    assert!(Ellipsoid::new(pose_axes(2), vec![1.0]).is_err());
}

#[test]
fn pose_axes_follow_the_papers_unit_equivalence() {
    let axes = pose_axes(6);
    let names: Vec<&str> = axes.iter().map(|a| a.name.as_str()).collect();
    assert_eq!(names, ["x", "y", "z", "roll", "pitch", "yaw"]);
    assert_eq!(axes[0].unit, Unit::Metre);
    assert_eq!(axes[5].unit, Unit::Radian);
    // 1 cm and 0.3 rad are both one lattice unit.
    assert!((axes[0].to_scaled(0.01) - 1.0).abs() < 1e-15);
    assert!((axes[3].to_scaled(0.3) - 1.0).abs() < 1e-15);
    assert!((axes[4].to_physical(axes[4].to_scaled(0.123)) - 0.123).abs() < 1e-15);
}
