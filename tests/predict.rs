//! Prediction on analytic subtasks: exactness where e_y is linear, the conservative verdict's
//! zero false positives on a convex region, unknown beyond D, bad input.

mod common;

use common::scales;
use latticedb::build::build;
use latticedb::db::Contents;
use latticedb::lattice::{self, DirectionSet};
use latticedb::predict::{PredictError, Predictor, Status};
use latticedb::radial::RadialSchedule;
use latticedb::subtask::analytic::{Ellipsoid, GroundTruth, Star};
use latticedb::subtask::Subtask;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A random scaled error: uniform direction, radius uniform in [0, max_r] (so that every radius
/// is tested as often in 6D as in 2D).
fn random_scaled(rng: &mut impl Rng, dims: usize, max_r: f64) -> Vec<f64> {
    let mut v: Vec<f64> = (0..dims)
        .map(|_| rng.sample::<f64, _>(rand_distr::StandardNormal))
        .collect();
    lattice::normalise(&mut v);
    let r = rng.gen_range(0.0..max_r);
    v.iter_mut().for_each(|x| *x *= r);
    v
}

fn to_physical(task: &dyn Subtask, scaled: &[f64]) -> Vec<f64> {
    task.error_axes()
        .iter()
        .zip(scaled)
        .map(|(a, s)| a.to_physical(*s))
        .collect()
}

#[test]
fn interpolation_is_exact_where_the_output_is_linear() {
    // The ellipsoid's e_y is linear in e_x, so the interpolant must reproduce it everywhere
    // inside the sampled region, up to the f32 rounding of the stored samples.
    for (task, set) in [
        (
            Ellipsoid::standard(2).unwrap(),
            lattice::circle(12).unwrap(),
        ),
        (
            Ellipsoid::standard(3).unwrap(),
            lattice::geodesic(1).unwrap(),
        ),
        (
            Ellipsoid::standard(6).unwrap(),
            lattice::lovisolo(6, 0.8).unwrap(),
        ),
    ] {
        let contents = build(
            &task,
            &set,
            RadialSchedule {
                epsilon: 0.1,
                max_radius: 2.0,
            },
        )
        .unwrap();
        let sc = scales(&contents);
        let predictor = Predictor::from_contents(&contents, &sc);
        // Exact up to the storage: each sample rounded to f32 (2^-24 relative), combined with
        // weights summing to 1; f32::EPSILON is twice that bound, plus f64's own rounding.
        let largest = contents
            .outputs
            .iter()
            .fold(0.0f64, |a, &y| a.max(f64::from(y).abs()));
        let tolerance = f64::from(f32::EPSILON) * largest + 1e-12;
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut checked = 0;
        for _ in 0..2000 {
            let s = random_scaled(&mut rng, task.error_dims(), 2.0);
            let x = to_physical(&task, &s);
            let (p, e_y) = predictor.predict(&x).unwrap();
            if p.status == Status::Unknown || p.e_y_extrapolated {
                continue;
            }
            let truth = task.simulate(&x).unwrap().output;
            for (a, b) in e_y.iter().zip(&truth) {
                assert!(
                    (a - b).abs() <= tolerance,
                    "{}: e_y {e_y:?} vs {truth:?} at {x:?} (tolerance {tolerance:e})",
                    task.name()
                );
            }
            checked += 1;
        }
        assert!(
            checked > 500,
            "{}: only {checked} points inside the sampled region",
            task.name()
        );
        // The origin and points on a lattice ray are exact too.
        let (_, e_y) = predictor.predict(&vec![0.0; task.error_dims()]).unwrap();
        assert!(e_y.iter().all(|y| y.abs() < 1e-15));
    }
}

fn conservative_false_positives(
    task: &dyn GroundTruth,
    set: &DirectionSet,
    samples: usize,
) -> (usize, usize, f64) {
    let contents = build(
        task,
        set,
        RadialSchedule {
            epsilon: 0.05,
            max_radius: 3.0,
        },
    )
    .unwrap();
    let sc = scales(&contents);
    let predictor = Predictor::from_contents(&contents, &sc);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut false_positives, mut inside, mut correct, mut known) = (0, 0, 0, 0);
    for _ in 0..samples {
        let s = random_scaled(&mut rng, task.error_dims(), 3.0);
        let x = to_physical(task, &s);
        let (p, _) = predictor.predict(&x).unwrap();
        let truth = task.simulate(&x).unwrap().success();
        if p.success_conservative {
            inside += 1;
            if !truth {
                false_positives += 1;
            }
        }
        if p.status == Status::Ok {
            known += 1;
            correct += usize::from(p.success == truth);
        }
    }
    (false_positives, inside, correct as f64 / known as f64)
}

#[test]
fn conservative_verdict_has_no_false_positives_on_a_convex_region() {
    for (task, set) in [
        (Ellipsoid::standard(2).unwrap(), lattice::circle(6).unwrap()),
        (
            Ellipsoid::standard(3).unwrap(),
            lattice::geodesic(1).unwrap(),
        ),
        (
            Ellipsoid::standard(6).unwrap(),
            lattice::lovisolo(6, 0.8).unwrap(),
        ),
    ] {
        let (fp, inside, accuracy) = conservative_false_positives(&task, &set, 100_000);
        println!(
            "{}: {inside} of 100000 conservatively inside, thresholded accuracy {accuracy:.4}",
            task.name()
        );
        assert!(
            inside > 1000,
            "{}: the conservative region is nearly empty ({inside})",
            task.name()
        );
        assert_eq!(fp, 0, "{}: {fp} conservative false positives", task.name());
    }
}

#[test]
fn thresholded_verdict_is_mostly_right_on_the_non_convex_region() {
    for (task, set) in [
        (Star::standard(2).unwrap(), lattice::circle(12).unwrap()),
        (Star::standard(3).unwrap(), lattice::geodesic(1).unwrap()),
    ] {
        let (_, _, accuracy) = conservative_false_positives(&task, &set, 20_000);
        println!("{}: thresholded accuracy {accuracy:.4}", task.name());
        assert!(accuracy > 0.9, "{}: accuracy {accuracy}", task.name());
    }
}

/// The star subtask on the icosahedron with coarse radial steps: a small database for the
/// edge cases.
fn coarse_star_3d() -> (Star, Contents) {
    let task = Star::standard(3).unwrap();
    let schedule = RadialSchedule {
        epsilon: 0.25,
        max_radius: 2.0,
    };
    let contents = build(&task, &lattice::icosahedron(), schedule).unwrap();
    (task, contents)
}

#[test]
fn beyond_the_sampled_radius_is_unknown() {
    let (task, contents) = coarse_star_3d();
    let sc = scales(&contents);
    let predictor = Predictor::from_contents(&contents, &sc);
    let (p, e_y) = predictor
        .predict(&to_physical(&task, &[2.5, 0.0, 0.0]))
        .unwrap();
    assert_eq!(p.status, Status::Unknown);
    assert!(!p.success_conservative);
    assert!(e_y.iter().all(|y| y.is_nan()));
    assert!((p.radius_lattice_units - 2.5).abs() < 1e-12);
}

#[test]
fn bad_input_is_an_error() {
    let (_, contents) = coarse_star_3d();
    let sc = scales(&contents);
    let predictor = Predictor::from_contents(&contents, &sc);
    assert_eq!(
        predictor.predict(&[0.0, 0.0]).unwrap_err(),
        PredictError::WrongDims {
            expected: 3,
            got: 2
        }
    );
    assert_eq!(
        predictor.predict(&[0.0, f64::NAN, 0.0]).unwrap_err(),
        PredictError::NonFinite { index: 1 }
    );
    // Finite, but the squared radius overflows: an error, not an answer with an infinite
    // radius (and not, as it once was, "coordinate 0 is not finite"). Just below, an answer.
    assert_eq!(
        predictor.predict(&[0.0, 1e300, 0.0]).unwrap_err(),
        PredictError::TooLarge
    );
    let (p, _) = predictor.predict(&[0.0, 1e150, 0.0]).unwrap();
    assert_eq!(p.status, Status::Unknown);
    let mut line = predictor.line(&[0.0; 3], &[1.0, 0.0, 0.0]).unwrap();
    assert_eq!(
        predictor.verdicts_on_line(&mut line, 1e300).unwrap_err(),
        PredictError::TooLarge
    );
    let mut short = [0.0; 2];
    assert!(matches!(
        predictor.predict_into(&[0.0; 3], &mut short),
        Err(PredictError::WrongOutputDims { .. })
    ));
}

#[test]
fn a_mapped_database_predicts_like_the_contents_it_was_written_from() {
    let task = Star::standard(3).unwrap();
    let contents = common::built(&task, &lattice::geodesic(1).unwrap(), 0.1, 2.0);
    let dir = tempfile::tempdir().unwrap();
    let (_, database) = common::written(dir.path(), "star3.ldb", &contents);
    let mapped = Predictor::new(&database);
    let sc = scales(&contents);
    let owned = Predictor::from_contents(&contents, &sc);
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for _ in 0..1000 {
        let x = to_physical(&task, &random_scaled(&mut rng, 3, 2.2));
        let (a, ya) = mapped.predict(&x).unwrap();
        let (b, yb) = owned.predict(&x).unwrap();
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert_eq!(
            ya.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
            yb.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
        );
    }
}

#[test]
fn points_behind_a_hole_are_predicted_successes_and_integration_counts_them() {
    use latticedb::integrate::{integrate, Density, Gaussian, IntegrationParams};
    use latticedb::predict::Verdict;
    use latticedb::subtask::analytic::Holed;
    // A ball of radius 1.5 with a hole of radius 0.35 at 0.8 along x: rays near +x succeed up
    // to about 0.45, fail through the hole, and succeed again from about 1.15 to 1.5.
    let task = Holed::standard(3).unwrap();
    let set = lattice::geodesic(3).unwrap();
    let contents = build(
        &task,
        &set,
        RadialSchedule {
            epsilon: 0.05,
            max_radius: 2.0,
        },
    )
    .unwrap();
    // The rays through the hole keep all three boundaries.
    let holed_rays = (0..contents.rays.offsets.len() - 1)
        .filter(|&k| contents.rays.ray(k).len() == 3)
        .count();
    assert!(holed_rays >= 5, "{holed_rays} rays see the hole");
    let sc = scales(&contents);
    let predictor = Predictor::from_contents(&contents, &sc);
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let (mut behind, mut found, mut conservative) = (0, 0, 0);
    for _ in 0..200_000 {
        let x: Vec<f64> = (0..3).map(|_| rng.gen_range(-1.6..1.6)).collect();
        let r = x.iter().map(|v| v * v).sum::<f64>().sqrt();
        // Behind the hole: in the cone around +x that the hole shadows, beyond it, inside the
        // ball, with some room from every boundary.
        let cos = x[0] / r;
        if !(cos > 0.97 && r > 1.25 && r < 1.4 && task.inside(&x)) {
            continue;
        }
        behind += 1;
        let (p, _) = predictor.predict(&x).unwrap();
        found += p.verdict(Verdict::Boundary) as usize;
        conservative += p.success_conservative as usize;
    }
    assert!(behind > 200, "{behind} points behind the hole");
    let share = found as f64 / behind as f64;
    eprintln!("behind the hole: {behind} points, boundary verdict finds {share:.3}, conservative {conservative}");
    assert!(share > 0.95, "only {share} of the points behind the hole");
    // The paper's conservative test stops at the first failure along every ray.
    assert_eq!(conservative, 0);
    // Integration counts them: a Gaussian centred behind the hole, against a plain Monte Carlo
    // of the subtask itself, and far above what the first interval alone would give.
    let mean = [1.3, 0.0, 0.0];
    let sigma = [0.1, 0.1, 0.1];
    let density = Density::Gaussian(Gaussian::diagonal(&mean, &sigma).unwrap());
    let estimate = integrate(
        &predictor,
        &density,
        &IntegrationParams {
            samples: 1 << 16,
            ..Default::default()
        },
    )
    .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(18);
    let n = 200_000;
    let mut hits = 0;
    for _ in 0..n {
        let x: Vec<f64> = (0..3)
            .map(|i| mean[i] + sigma[i] * rng.sample::<f64, _>(rand_distr::StandardNormal))
            .collect();
        hits += task.simulate(&x).unwrap().success() as usize;
    }
    let truth = hits as f64 / n as f64;
    eprintln!(
        "behind the hole: probability {:.4} (bracket {:.4}..{:.4}), Monte Carlo {truth:.4}",
        estimate.probability, estimate.probability_conservative, estimate.probability_optimistic
    );
    assert!(truth > 0.3, "the density is behind the hole ({truth})");
    assert!((estimate.probability - truth).abs() < 0.05);
    assert!(estimate.probability_conservative < 0.01);
    assert!(estimate.probability_optimistic >= truth - 0.01);
}

/// The star on the 3D geodesic 42 and on the 6D Lovisolo 98 lattice (eps 0.1, D 2): the
/// databases the group and line tests compare answers on.
fn star_3d_and_6d() -> Vec<(Star, Contents)> {
    [
        (Star::standard(3).unwrap(), lattice::geodesic(1).unwrap()),
        (
            Star::standard(6).unwrap(),
            lattice::lovisolo_with_count(6, 98).unwrap(),
        ),
    ]
    .into_iter()
    .map(|(task, set)| {
        let contents = common::built(&task, &set, 0.1, 2.0);
        (task, contents)
    })
    .collect()
}

#[test]
fn group_answers_are_the_single_answers_bit_for_bit() {
    // predict_group and verdicts_group interleave the cell searches of up to GROUP errors; the
    // answers must not depend on which errors share a group: random errors, the origin, NaN,
    // errors beyond D, and a partial last group.
    use latticedb::cells::GROUP;
    use latticedb::lattice::MAX_DIMS;
    for (task, contents) in star_3d_and_6d() {
        let dims = task.error_axes().len();
        let sc = scales(&contents);
        let predictor = Predictor::from_contents(&contents, &sc);
        let m = contents.metadata.output_axes.len();
        let mut rng = ChaCha8Rng::seed_from_u64(41);
        let mut rows: Vec<[f64; MAX_DIMS]> = (0..203)
            .map(|_| {
                let x = to_physical(&task, &random_scaled(&mut rng, dims, 2.4));
                let mut row = [0.0; MAX_DIMS];
                row[..dims].copy_from_slice(&x);
                row
            })
            .collect();
        rows[3] = [0.0; MAX_DIMS];
        rows[10][dims - 1] = f64::NAN;
        rows[17][0] = f64::INFINITY;
        for chunk in rows.chunks(GROUP) {
            let mut e_y = vec![0.0; GROUP * m];
            let mut out: Vec<_> = (0..GROUP)
                .map(|_| Err(PredictError::NonFinite { index: 99 }))
                .collect();
            predictor.predict_group(chunk, &mut e_y, &mut out);
            let mut verdicts: Vec<_> = (0..GROUP)
                .map(|_| Err(PredictError::NonFinite { index: 99 }))
                .collect();
            predictor.verdicts_group(chunk, &mut verdicts);
            for (i, row) in chunk.iter().enumerate() {
                let mut single = vec![0.0; m];
                let expected = predictor.predict_into(&row[..dims], &mut single);
                assert_eq!(format!("{:?}", out[i]), format!("{expected:?}"));
                if expected.is_ok() {
                    assert_eq!(
                        e_y[i * m..(i + 1) * m]
                            .iter()
                            .map(|v| v.to_bits())
                            .collect::<Vec<_>>(),
                        single.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
                    );
                }
                let expected = predictor.verdicts(&row[..dims], None);
                assert_eq!(format!("{:?}", verdicts[i]), format!("{expected:?}"));
            }
        }
        // predict_batch over flat rows, for batch lengths around multiples of GROUP: the same
        // answers again; buffers that do not fit the rows are refused before anything is
        // written.
        let flat: Vec<f64> = rows.iter().flat_map(|r| r[..dims].to_vec()).collect();
        let placeholder = || Err(PredictError::NonFinite { index: 99 });
        for n in [1, GROUP - 1, GROUP, GROUP + 1, 2 * GROUP + 3, rows.len()] {
            let mut e_y = vec![0.0; n * m];
            let mut out: Vec<_> = (0..n).map(|_| placeholder()).collect();
            predictor
                .predict_batch(&flat[..n * dims], &mut e_y, &mut out)
                .unwrap();
            for (i, row) in rows[..n].iter().enumerate() {
                let mut single = vec![0.0; m];
                let expected = predictor.predict_into(&row[..dims], &mut single);
                assert_eq!(
                    format!("{:?}", out[i]),
                    format!("{expected:?}"),
                    "row {i} of {n}"
                );
                if expected.is_ok() {
                    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                    assert_eq!(bits(&e_y[i * m..(i + 1) * m]), bits(&single), "row {i}");
                }
            }
        }
        for (values, answers, outputs) in [
            (3 * dims + 1, 3, 3 * m),
            (3 * dims, 2, 3 * m),
            (3 * dims, 4, 3 * m),
            (3 * dims, 3, 3 * m - 1),
            (3 * dims, 3, 3 * m + 1),
        ] {
            let mut e_y = vec![7.0; outputs];
            let mut out: Vec<_> = (0..answers).map(|_| placeholder()).collect();
            let refused = predictor.predict_batch(&flat[..values], &mut e_y, &mut out);
            assert!(
                matches!(refused, Err(PredictError::BatchShape { .. })),
                "{values} values, {answers} answers, {outputs} outputs: {refused:?}"
            );
            assert!(e_y.iter().all(|&v| v == 7.0));
            assert!(out.iter().all(|o| o == &placeholder()));
        }
        let mut none: Vec<Result<_, _>> = Vec::new();
        predictor.predict_batch(&[], &mut [], &mut none).unwrap();
        // Too small an output buffer is an error for every row, not a short write.
        let mut short = vec![0.0; m];
        let mut out: Vec<_> = (0..2)
            .map(|_| Err(PredictError::NonFinite { index: 99 }))
            .collect();
        predictor.predict_group(&rows[..2], &mut short, &mut out);
        assert!(out
            .iter()
            .all(|o| matches!(o, Err(PredictError::WrongOutputDims { .. }))));
    }
}

#[test]
fn verdicts_along_a_line_are_the_single_answers() {
    // verdicts_on_line keeps the weights of the line's start and velocity in the cell of its
    // last point instead of searching again; its verdicts must be those of `verdicts` at the
    // same error (up to rounding, which random points do not meet), on lines through the
    // origin and off it, marched forwards, bisected back and forth, and jumping across D.
    for (task, contents) in star_3d_and_6d() {
        let dims = task.error_axes().len();
        let sc = scales(&contents);
        let predictor = Predictor::from_contents(&contents, &sc);
        let mut rng = ChaCha8Rng::seed_from_u64(43);
        let (mut cached, mut searched) = (0usize, 0usize);
        for line_index in 0..60 {
            let start = if line_index % 3 == 0 {
                vec![0.0; dims]
            } else {
                to_physical(&task, &random_scaled(&mut rng, dims, 1.0))
            };
            let velocity = to_physical(&task, &random_scaled(&mut rng, dims, 0.5));
            let mut line = predictor.line(&start, &velocity).unwrap();
            let mut ts: Vec<f64> = (0..=40).map(|i| i as f64 * 0.15 - 1.0).collect();
            let (mut lo, mut hi) = (0.3, 0.9);
            for _ in 0..20 {
                let mid = 0.5 * (lo + hi);
                ts.push(mid);
                if rng.gen_bool(0.5) {
                    lo = mid
                } else {
                    hi = mid
                }
            }
            ts.extend([0.0, 9.0, -9.0, 0.31]);
            for t in ts {
                let x: Vec<f64> = start
                    .iter()
                    .zip(&velocity)
                    .map(|(s, v)| s + t * v)
                    .collect();
                let previous = line;
                let (on_line, cell) = predictor.verdicts_on_line(&mut line, t).unwrap();
                let (expected, _) = predictor.verdicts(&x, None).unwrap();
                assert_eq!(on_line, expected, "line {line_index}, t = {t}");
                if x.iter().any(|&v| v != 0.0) {
                    // The cell answered contains the error.
                    let s: Vec<f64> = x.iter().zip(&sc).map(|(v, s)| v / s).collect();
                    let w = predictor.cells().cell_weights(cell as usize, &s).unwrap();
                    assert!(w[..dims].iter().all(|&w| w >= -1e-9), "{w:?}");
                }
                if format!("{previous:?}") == format!("{line:?}") {
                    cached += 1;
                } else {
                    searched += 1;
                }
            }
        }
        // Most points of a line reuse its cell (what the line is for).
        assert!(
            cached > 2 * searched,
            "{cached} cached, {searched} searched"
        );
    }
    // Bad input is an error, not a panic.
    let (_, contents) = coarse_star_3d();
    let sc = scales(&contents);
    let predictor = Predictor::from_contents(&contents, &sc);
    assert!(matches!(
        predictor.line(&[0.0, 0.0], &[1.0, 0.0]),
        Err(PredictError::WrongDims { .. })
    ));
    assert!(predictor
        .line(&[0.0, f64::NAN, 0.0], &[1.0, 0.0, 0.0])
        .is_err());
    let mut line = predictor.line(&[0.0; 3], &[0.01, 0.0, 0.0]).unwrap();
    assert!(predictor.verdicts_on_line(&mut line, f64::NAN).is_err());
    assert!(predictor
        .verdicts_on_line(&mut line, f64::INFINITY)
        .is_err());
    assert!(predictor.verdicts_on_line(&mut line, 1e308).is_err());
}

#[test]
fn outputs_beyond_eight_are_interpolated_like_the_first_eight() {
    // Up to 8 outputs are summed by code specialised for their count, more by a general loop:
    // both must give the same bits. A star database's outputs widened to 3M columns (each
    // column, its double and its negation: exact in floating point), written and mapped.
    use latticedb::subtask::OutputAxis;
    let task = Star::standard(3).unwrap();
    let narrow = common::built(&task, &lattice::geodesic(1).unwrap(), 0.1, 2.0);
    let m = narrow.metadata.output_axes.len();
    let wide_m = 3 * m;
    assert!(
        m <= 8 && wide_m > 8,
        "the test needs the narrow database on the specialised path and the wide one beyond \
         it: M = {m}"
    );
    let mut wide = narrow.clone();
    wide.metadata.output_axes = (0..3)
        .flat_map(|copy| {
            narrow
                .metadata
                .output_axes
                .iter()
                .map(move |axis| OutputAxis::new(&format!("{}-{copy}", axis.name), axis.unit))
        })
        .collect();
    wide.outputs = narrow
        .outputs
        .chunks(m)
        .flat_map(|y| {
            let doubled = y.iter().map(|v| 2.0 * v);
            let negated = y.iter().map(|v| -v);
            y.iter()
                .copied()
                .chain(doubled)
                .chain(negated)
                .collect::<Vec<_>>()
        })
        .collect();
    let dir = tempfile::tempdir().unwrap();
    let (_, database) = common::written(dir.path(), "wide.ldb", &wide);
    assert_eq!(database.output_dims(), wide_m);
    let mapped = Predictor::new(&database);
    let sc = scales(&narrow);
    let reference = Predictor::from_contents(&narrow, &sc);
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut known = 0;
    for _ in 0..2000 {
        let x = to_physical(&task, &random_scaled(&mut rng, 3, 2.2));
        let (a, ya) = reference.predict(&x).unwrap();
        let (b, yb) = mapped.predict(&x).unwrap();
        assert_eq!(format!("{a:?}"), format!("{b:?}"));
        assert_eq!(yb.len(), wide_m);
        // Bits of finite values; every NaN alike (an unknown output is NaN, negated or not).
        let bits = |v: &[f64]| {
            v.iter()
                .map(|x| if x.is_nan() { u64::MAX } else { x.to_bits() })
                .collect::<Vec<_>>()
        };
        let doubled: Vec<f64> = ya.iter().map(|v| 2.0 * v).collect();
        let negated: Vec<f64> = ya.iter().map(|v| -v).collect();
        assert_eq!(bits(&yb[..m]), bits(&ya), "at {x:?}");
        assert_eq!(bits(&yb[m..2 * m]), bits(&doubled), "at {x:?}");
        assert_eq!(bits(&yb[2 * m..]), bits(&negated), "at {x:?}");
        if ya.iter().all(|v| v.is_finite()) {
            known += 1;
        }
    }
    assert!(known > 1000, "only {known} errors with known outputs");
}
