//! Every path of prediction answers as the single, owned one, bit for bit: groups of 8
//! (`predict_group`, `verdicts_group`), batches of any length (`predict_batch`), many errors
//! along one line (`verdicts_on_line`), more than 8 outputs, and a mapped database.

mod common;

use common::{random_in_ball, to_physical};
use latticedb::cells::GROUP;
use latticedb::lattice::{self, MAX_DIMS};
use latticedb::predict::{PredictError, Predictor};
use latticedb::subtask::analytic::Star;
use latticedb::subtask::Subtask;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The star on the 3D geodesic 42 and on the 6D Lovisolo 98 lattice (eps 0.1, D 2): the
/// databases the group and line tests compare answers on.
fn star_3d_and_6d() -> Vec<(Star, common::Model)> {
    [
        (Star::standard(3).unwrap(), lattice::geodesic(1).unwrap()),
        (
            Star::standard(6).unwrap(),
            lattice::lovisolo_with_count(6, 98).unwrap(),
        ),
    ]
    .into_iter()
    .map(|(task, set)| {
        let model = common::model(&task, &set, common::schedule(0.1, 2.0));
        (task, model)
    })
    .collect()
}

/// 203 rows of errors (random, to 2.4 > D), with the origin, a NaN and an infinity among them.
fn rows(task: &Star, dims: usize) -> Vec<[f64; MAX_DIMS]> {
    let mut rng = ChaCha8Rng::seed_from_u64(41);
    let mut rows: Vec<[f64; MAX_DIMS]> = (0..203)
        .map(|_| {
            let x = to_physical(task, &random_in_ball(&mut rng, dims, 2.4));
            let mut row = [0.0; MAX_DIMS];
            row[..dims].copy_from_slice(&x);
            row
        })
        .collect();
    rows[3] = [0.0; MAX_DIMS];
    rows[10][dims - 1] = f64::NAN;
    rows[17][0] = f64::INFINITY;
    rows
}

/// The bits of `v` (`==` on f64 would call -0.0 and 0.0 equal).
fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// What an output slot holds before a path writes it: an error no path returns.
fn placeholder<T>() -> Result<T, PredictError> {
    Err(PredictError::NonFinite { index: 99 })
}

#[test]
fn group_answers_are_the_single_answers_bit_for_bit() {
    // predict_group and verdicts_group interleave the cell searches of up to GROUP errors; the
    // answers must not depend on which errors share a group: random errors, the origin, NaN,
    // errors beyond D, and a partial last group.
    for (task, model) in star_3d_and_6d() {
        let dims = task.error_axes().len();
        let predictor = model.predictor();
        let m = model.contents.metadata.output_axes.len();
        let rows = rows(&task, dims);
        for chunk in rows.chunks(GROUP) {
            let mut e_y = vec![0.0; GROUP * m];
            let mut out: Vec<_> = (0..GROUP).map(|_| placeholder()).collect();
            predictor.predict_group(chunk, &mut e_y, &mut out);
            let mut verdicts: Vec<_> = (0..GROUP).map(|_| placeholder()).collect();
            predictor.verdicts_group(chunk, &mut verdicts);
            for (i, row) in chunk.iter().enumerate() {
                let mut single = vec![0.0; m];
                let expected = predictor.predict_into(&row[..dims], &mut single);
                assert_eq!(format!("{:?}", out[i]), format!("{expected:?}"));
                if expected.is_ok() {
                    assert_eq!(bits(&e_y[i * m..(i + 1) * m]), bits(&single));
                }
                let expected = predictor.verdicts(&row[..dims], None);
                assert_eq!(format!("{:?}", verdicts[i]), format!("{expected:?}"));
            }
        }
        // Too small an output buffer is an error for every row, not a short write.
        let mut short = vec![0.0; m];
        let mut out: Vec<_> = (0..2).map(|_| placeholder()).collect();
        predictor.predict_group(&rows[..2], &mut short, &mut out);
        assert!(out
            .iter()
            .all(|o| matches!(o, Err(PredictError::WrongOutputDims { .. }))));
    }
}

#[test]
fn batch_answers_are_the_single_answers_bit_for_bit() {
    // predict_batch over flat rows, for batch lengths around multiples of GROUP: the same
    // answers as the single path; an empty batch is answered with nothing.
    for (task, model) in star_3d_and_6d() {
        let dims = task.error_axes().len();
        let predictor = model.predictor();
        let m = model.contents.metadata.output_axes.len();
        let rows = rows(&task, dims);
        let flat: Vec<f64> = rows.iter().flat_map(|r| r[..dims].to_vec()).collect();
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
                    assert_eq!(bits(&e_y[i * m..(i + 1) * m]), bits(&single), "row {i}");
                }
            }
        }
        let mut none: Vec<Result<_, _>> = Vec::new();
        predictor.predict_batch(&[], &mut [], &mut none).unwrap();
    }
}

#[test]
fn a_batch_whose_buffers_do_not_fit_its_rows_is_refused_before_anything_is_written() {
    for (task, model) in star_3d_and_6d() {
        let dims = task.error_axes().len();
        let predictor = model.predictor();
        let m = model.contents.metadata.output_axes.len();
        let flat: Vec<f64> = rows(&task, dims)
            .iter()
            .flat_map(|r| r[..dims].to_vec())
            .collect();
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
    }
}

#[test]
fn verdicts_along_a_line_are_the_single_answers() {
    // verdicts_on_line keeps the weights of the line's start and velocity in the cell of its
    // last point instead of searching again; its verdicts must be those of `verdicts` at the
    // same error (up to rounding, which random points do not meet), on lines through the
    // origin and off it, marched forwards, bisected back and forth, and jumping across D.
    for (task, model) in star_3d_and_6d() {
        let dims = task.error_axes().len();
        let sc = &model.scales;
        let predictor = model.predictor();
        let mut rng = ChaCha8Rng::seed_from_u64(43);
        let (mut cached, mut searched) = (0usize, 0usize);
        for line_index in 0..60 {
            let start = if line_index % 3 == 0 {
                vec![0.0; dims]
            } else {
                to_physical(&task, &random_in_ball(&mut rng, dims, 1.0))
            };
            let velocity = to_physical(&task, &random_in_ball(&mut rng, dims, 0.5));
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
                    let s: Vec<f64> = x.iter().zip(sc).map(|(v, s)| v / s).collect();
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
}

#[test]
fn a_line_with_bad_input_is_an_error_not_a_panic() {
    let model = common::coarse_star_3d();
    let predictor = model.predictor();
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
fn a_mapped_database_predicts_like_the_contents_it_was_written_from() {
    let task = Star::standard(3).unwrap();
    let model = common::model(
        &task,
        &lattice::geodesic(1).unwrap(),
        common::schedule(0.1, 2.0),
    );
    let dir = tempfile::tempdir().unwrap();
    let (_, database) = common::written(dir.path(), "star3.ldb", &model.contents);
    let mapped = Predictor::new(&database);
    let owned = model.predictor();
    let mut rng = ChaCha8Rng::seed_from_u64(23);
    for _ in 0..1000 {
        let x = to_physical(&task, &random_in_ball(&mut rng, 3, 2.2));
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
fn outputs_beyond_eight_are_interpolated_like_the_first_eight() {
    // Up to 8 outputs are summed by code specialised for their count, more by a general loop:
    // both must give the same bits. A star database's outputs widened to 3M columns (each
    // column, its double and its negation: exact in floating point), written and mapped.
    use latticedb::subtask::OutputAxis;
    let task = Star::standard(3).unwrap();
    let model = common::model(
        &task,
        &lattice::geodesic(1).unwrap(),
        common::schedule(0.1, 2.0),
    );
    let narrow = &model.contents;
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
    let reference = model.predictor();
    let mut rng = ChaCha8Rng::seed_from_u64(31);
    let mut known = 0;
    for _ in 0..2000 {
        let x = to_physical(&task, &random_in_ball(&mut rng, 3, 2.2));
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
