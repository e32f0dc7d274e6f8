//! Many errors along one line (the directional estimator's rays): the weights of a point of the
//! line in a cell are linear along it, so the line keeps them for the cell of its last point.

use super::{PredictError, Predictor, Verdicts};
use crate::cells::WEIGHT_TOLERANCE;
use crate::lattice::MAX_DIMS;

impl Predictor<'_> {
    /// A line of errors `start + t * velocity` (physical units) for [`Self::verdicts_on_line`].
    pub fn line(&self, start: &[f64], velocity: &[f64]) -> Result<Line, PredictError> {
        let (start, _) = self.scale(start)?;
        let (velocity, _) = self.scale(velocity)?;
        Ok(Line {
            start,
            velocity,
            cell: None,
        })
    }

    /// [`Self::verdicts`] of the error at `t` on `line`, and its cell. The weights of a point of
    /// the line in a cell are linear in `t`, so the line keeps those of its start and its
    /// velocity in the cell of its last point: a point in the same cell costs K multiply-adds
    /// instead of a cell search (the directional estimator's bisections stay in one cell for
    /// dozens of evaluations). Its answers are those of [`Self::verdicts`] but for rounding
    /// (the weights are summed differently) and, for a point on a face shared by two cells,
    /// which of the two judges it.
    pub fn verdicts_on_line(
        &self,
        line: &mut Line,
        t: f64,
    ) -> Result<(Verdicts, u32), PredictError> {
        let k = self.cells.dims;
        if !t.is_finite() {
            return Err(PredictError::NonFinite { index: 0 });
        }
        let mut s = [0.0f64; MAX_DIMS];
        let mut r2 = 0.0;
        for ((si, start), velocity) in s[..k].iter_mut().zip(&line.start).zip(&line.velocity) {
            *si = start + t * velocity;
            r2 += *si * *si;
        }
        let r = r2.sqrt();
        if !r.is_finite() {
            return Err(PredictError::TooLarge);
        }
        if r == 0.0 {
            return Ok((self.origin_verdicts(), 0));
        }
        if let Some(cached) = &line.cell {
            let mut w = [0.0f64; MAX_DIMS];
            let mut inside = true;
            let mut sum = 0.0;
            let along = cached.start.iter().zip(&cached.velocity);
            for (wj, (start, velocity)) in w[..k].iter_mut().zip(along) {
                *wj = start + t * velocity;
                inside &= *wj >= -WEIGHT_TOLERANCE;
                sum += *wj;
            }
            let location = (inside && sum > 0.0)
                .then(|| {
                    self.cells
                        .location_from_weights(cached.cell as usize, &w[..k])
                })
                .flatten();
            if let Some(location) = location {
                return Ok((self.verdicts_at(&location, r), cached.cell));
            }
        }
        let location = self.locate(&s[..k], line.cell.map(|c| c.cell));
        let cell = location.cell as usize;
        line.cell = match (
            self.cells.cell_weights(cell, &line.start[..k]),
            self.cells.cell_weights(cell, &line.velocity[..k]),
        ) {
            (Some(start), Some(velocity)) => Some(LineCell {
                cell: location.cell,
                start,
                velocity,
            }),
            _ => None,
        };
        Ok((self.verdicts_at(&location, r), location.cell))
    }
}

/// A line of errors for [`Predictor::verdicts_on_line`]: its start and velocity in scaled
/// units, and the raw weights of both in the cell of its last point. It belongs to the
/// predictor that made it ([`Predictor::line`]); with another database's predictor its answers
/// are wrong (never a panic).
#[derive(Debug, Clone, Copy)]
pub struct Line {
    start: [f64; MAX_DIMS],
    velocity: [f64; MAX_DIMS],
    cell: Option<LineCell>,
}

/// A cell of a [`Line`] and the raw weights of the line's start and velocity in it.
#[derive(Debug, Clone, Copy)]
struct LineCell {
    cell: u32,
    start: [f64; MAX_DIMS],
    velocity: [f64; MAX_DIMS],
}
