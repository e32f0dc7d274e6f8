//! A new direction's boundary search: its next probe, how an outcome advances it, and landing
//! the finished searches as new directions of the lattice.

use super::RefineError;
use crate::cells::Cells;
use crate::db::refinement::{Search, SearchStage};
use crate::db::Contents;
use crate::lattice::DirectionSet;
use crate::radial::{Boundary, Rays};
use crate::subtask::StatusFlags;

/// The radius search `s` probes next (`None` when it is done).
pub(super) fn search_radius(s: &Search, max_radius: f64, tolerance: f64) -> Option<f64> {
    match s.stage {
        SearchStage::Probe => Some(s.guess),
        SearchStage::Out => Some((s.lo + s.step).min(max_radius)),
        SearchStage::In => Some((s.hi? - s.step).max(0.0)),
        SearchStage::Bisect => {
            let hi = s.hi?;
            (hi - s.lo > tolerance).then_some(0.5 * (s.lo + hi))
        }
        SearchStage::Done => None,
    }
}

/// Advances search `s` by the outcome `success` of its probe at `radius`.
pub(super) fn advance_search(
    s: &mut Search,
    radius: f64,
    success: bool,
    max_radius: f64,
    tolerance: f64,
) {
    let done_or_bisect = |s: &mut Search| {
        s.stage = match s.hi {
            Some(hi) if hi - s.lo > tolerance => SearchStage::Bisect,
            _ => SearchStage::Done,
        };
    };
    match (s.stage, success) {
        (SearchStage::Probe, true) | (SearchStage::Out, true) => {
            if s.stage == SearchStage::Out {
                s.step *= 2.0;
            }
            s.lo = radius;
            s.stage = if radius >= max_radius {
                SearchStage::Done
            } else {
                SearchStage::Out
            };
        }
        (SearchStage::Probe, false) | (SearchStage::In, false) => {
            if s.stage == SearchStage::In {
                s.step *= 2.0;
            }
            s.hi = Some(radius);
            if radius <= 0.0 {
                s.lo = 0.0;
                done_or_bisect(s);
            } else {
                s.stage = SearchStage::In;
            }
        }
        (SearchStage::Out, false) => {
            s.hi = Some(radius);
            done_or_bisect(s);
        }
        (SearchStage::In, true) => {
            s.lo = radius;
            done_or_bisect(s);
        }
        (SearchStage::Bisect, true) => {
            s.lo = radius;
            done_or_bisect(s);
        }
        (SearchStage::Bisect, false) => {
            s.hi = Some(radius);
            done_or_bisect(s);
        }
        (SearchStage::Done, _) => {}
    }
    // Inward steps that reach the origin: the origin is known to succeed.
    if s.stage == SearchStage::In && s.hi.is_some_and(|hi| hi - s.step <= 0.0) {
        s.lo = 0.0;
        done_or_bisect(s);
    }
}

/// Appends the searched directions to `next`: the refined triangulation (old directions
/// first, unmoved), each new ray's boundary, its samples (success implied by the search,
/// outputs estimated by the previous generation's interpolation, the last known value beyond
/// its reach).
pub(super) fn land_searches(
    contents: &Contents,
    searches: &[Search],
    next: &mut Contents,
) -> Result<(), RefineError> {
    let meta = &contents.metadata;
    let view = contents.cells.as_ref();
    let k = view.dims;
    let m = meta.output_axes.len();
    let mut coords = view.directions.to_vec();
    for s in searches {
        coords.extend_from_slice(&s.direction);
    }
    let set = DirectionSet::from_rows(k, meta.lattice, coords)?;
    next.cells = Cells::build_in_place(&set)?;
    let scales = contents.scales();
    let previous = crate::predict::Predictor::from_contents(contents, &scales);
    let layout = contents.layout();
    let schedule = contents.schedule();
    let mut lists: Vec<Vec<Boundary>> = (0..layout.directions)
        .map(|j| contents.rays.ray(j).to_vec())
        .collect();
    let mut y = vec![0.0; m];
    for s in searches {
        lists.push(match s.hi {
            Some(hi) => vec![Boundary {
                inner: s.lo,
                outer: hi,
            }],
            None => Vec::new(),
        });
        let mut last = contents.outputs[..m].to_vec();
        for step in 1..=layout.steps {
            let r = schedule.radius(step);
            let mut f = StatusFlags::UNSIMULATED.0;
            if r <= s.lo {
                f |= StatusFlags::SUCCESS.0;
            }
            next.flags.push(f);
            let e: Vec<f64> = s
                .direction
                .iter()
                .zip(&scales)
                .map(|(x, sc)| r * x * sc)
                .collect();
            // An interpolation that cannot be stored leaves the previous step's in `last`.
            if previous.predict_into(&e, &mut y).is_ok() {
                let _ = crate::db::store_outputs(&y, &mut last);
            }
            next.outputs.extend_from_slice(&last);
        }
    }
    next.rays = Rays::from_lists(lists);
    Ok(())
}
