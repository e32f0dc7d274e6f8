//! Making a predictor (over a mapped database, owned contents or a user's criterion), its
//! accessors, and the single prediction: scale, locate, judge, read the outputs.

use super::{PredictError, Prediction, Predictor, Status, Verdict, Verdicts};
use crate::cells::{CellsRef, Location};
use crate::criterion::SuccessTable;
use crate::db::{Contents, Database};
use crate::lattice::MAX_DIMS;
use crate::radial::{min_success_radius, origin_success, RadialSchedule, RaysRef, SampleLayout};
use crate::smooth::{SmoothBoundary, SmoothError};

impl<'a> Predictor<'a> {
    /// A predictor over a mapped database. O(1): the daemon makes one per request.
    pub fn new(db: &'a Database) -> Self {
        Predictor::from_parts(
            db.cells(),
            db.scales(),
            db.flags(),
            db.outputs(),
            db.rays(),
            db.min_success_radius(),
            db.output_dims(),
            db.layout(),
            db.schedule(),
        )
    }

    /// A predictor over contents not yet written (a build's result, a refinement's previous
    /// generation, whose interpolation estimates the outputs of unsimulated samples). O(N): it
    /// scans the rays once for their smallest success radius.
    pub fn from_contents(contents: &'a Contents, scales: &'a [f64]) -> Self {
        let rays = contents.rays.view();
        Predictor::from_parts(
            contents.cells.as_ref(),
            scales,
            &contents.flags,
            &contents.outputs,
            rays,
            min_success_radius(
                origin_success(&contents.flags),
                &rays,
                contents.schedule().max_radius,
            ),
            contents.metadata.output_axes.len(),
            contents.layout(),
            contents.schedule(),
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn from_parts(
        cells: CellsRef<'a>,
        scales: &'a [f64],
        flags: &'a [u32],
        outputs: &'a [f32],
        rays: RaysRef<'a>,
        min_success_radius: f64,
        output_dims: usize,
        layout: SampleLayout,
        schedule: RadialSchedule,
    ) -> Self {
        let mut inverse_scales = [0.0; MAX_DIMS];
        for (out, s) in inverse_scales.iter_mut().zip(scales) {
            *out = 1.0 / s;
        }
        Predictor {
            cells,
            scales,
            inverse_scales,
            flags,
            outputs,
            rays,
            origin_success: origin_success(flags),
            min_success_radius,
            output_dims,
            layout,
            schedule,
            smooth: None,
            interpolated_verdicts: true,
        }
    }

    /// This predictor for judging by `verdict` alone (and the conservative and optimistic
    /// bracket): the [`Verdicts`] it returns leave out the interpolated verdict (false) unless
    /// `verdict` is that one. Predictions are unchanged.
    pub(crate) fn judging_by(&self, verdict: Verdict) -> Predictor<'a> {
        Predictor {
            interpolated_verdicts: verdict == Verdict::Interpolated,
            ..*self
        }
    }

    /// The same database judged by a user's success criterion instead of the recorded one:
    /// every verdict and margin uses `table` (built by [`SuccessTable::evaluate`] for this
    /// database). O(N): it scans the table's rays once for their smallest success radius (an
    /// integration, which this is made for, costs thousands of evaluations).
    pub fn with_criterion(&self, table: &'a SuccessTable) -> Result<Predictor<'a>, PredictError> {
        let rays = table.rays.view();
        if table.flags.len() != self.flags.len() || rays.len() != self.rays.len() {
            return Err(PredictError::TableMismatch {
                samples: self.flags.len(),
                directions: self.rays.len(),
            });
        }
        Ok(Predictor::from_parts(
            self.cells,
            self.scales,
            &table.flags,
            self.outputs,
            rays,
            min_success_radius(origin_success(&table.flags), &rays, self.max_radius()),
            self.output_dims,
            self.layout,
            self.schedule,
        ))
    }

    /// The same predictor with the smooth boundary model attached, so that every answer carries
    /// [`Verdict::Smooth`] (about 1 µs more per answer in 6D/1004).
    pub fn with_smooth<'b>(&self, model: &'b SmoothBoundary) -> Predictor<'b>
    where
        'a: 'b,
    {
        Predictor {
            smooth: Some(model),
            ..*self
        }
    }

    /// Whether the smooth model is attached.
    pub fn has_smooth(&self) -> bool {
        self.smooth.is_some()
    }

    /// Fits the smooth boundary model to this predictor's rays (the recorded criterion's, or a
    /// user criterion's): see [`crate::smooth`].
    pub fn fit_smooth(&self) -> Result<SmoothBoundary, SmoothError> {
        SmoothBoundary::fit(&self.cells, &self.rays, self.max_radius())
    }

    /// Unit scales (physical per lattice unit), one per error coordinate.
    pub fn scales(&self) -> &'a [f64] {
        self.scales
    }

    /// Radial step epsilon (scaled lattice units).
    pub fn epsilon(&self) -> f64 {
        self.schedule.epsilon
    }

    /// Maximal sampled radius D (scaled lattice units).
    pub fn max_radius(&self) -> f64 {
        self.schedule.max_radius
    }

    /// Error dimension K.
    pub fn dims(&self) -> usize {
        self.cells.dims
    }

    /// Output dimension M.
    pub fn output_dims(&self) -> usize {
        self.output_dims
    }

    /// The triangulation.
    pub fn cells(&self) -> CellsRef<'a> {
        self.cells
    }

    /// Checks `error` and returns it in scaled units with its radius.
    #[inline]
    pub(super) fn scale(&self, error: &[f64]) -> Result<([f64; MAX_DIMS], f64), PredictError> {
        let k = self.cells.dims;
        if error.len() != k {
            return Err(PredictError::WrongDims {
                expected: k,
                got: error.len(),
            });
        }
        let mut s = [0.0f64; MAX_DIMS];
        let mut r2 = 0.0;
        for i in 0..k {
            if !error[i].is_finite() {
                return Err(PredictError::NonFinite { index: i });
            }
            s[i] = error[i] * self.inverse_scales[i];
            r2 += s[i] * s[i];
        }
        let r = r2.sqrt();
        if !r.is_finite() {
            return Err(PredictError::TooLarge);
        }
        Ok((s, r))
    }

    /// Locates the scaled error `s` (K finite coordinates, not all zero: [`Self::scale`]
    /// checked them), starting the walk at `hint` if given.
    #[inline]
    pub(super) fn locate(&self, s: &[f64], hint: Option<u32>) -> Location {
        self.cells.locate_checked(s, hint)
    }

    /// Predicts for `error` (physical units), writing the interpolated `e_y` into `e_y` (length
    /// M; NaN when the status is unknown). Does not allocate.
    pub fn predict_into(&self, error: &[f64], e_y: &mut [f64]) -> Result<Prediction, PredictError> {
        self.predict_near(error, e_y, None)
    }

    /// [`Self::predict_into`] with the walk starting at cell `hint` (a neighbouring query's
    /// cell, from [`Prediction::cell`]): the same answer, cheaper when the errors are close.
    pub fn predict_near(
        &self,
        error: &[f64],
        e_y: &mut [f64],
        hint: Option<u32>,
    ) -> Result<Prediction, PredictError> {
        if e_y.len() != self.output_dims {
            return Err(PredictError::WrongOutputDims {
                expected: self.output_dims,
                got: e_y.len(),
            });
        }
        let (s, r) = self.scale(error)?;
        if r == 0.0 {
            return Ok(self.at_origin(e_y));
        }
        let location = self.locate(&s[..self.cells.dims], hint);
        Ok(self.predict_at(&location, r, e_y))
    }

    /// The prediction of a located error at scaled radius `r`, its output error into `e_y`.
    #[inline]
    pub(super) fn predict_at(&self, location: &Location, r: f64, e_y: &mut [f64]) -> Prediction {
        let (mut prediction, corner_radius) = self.judge(location, r);
        if prediction.status != Status::Ok {
            e_y.fill(f64::NAN);
            return prediction;
        }
        let indicator = corner_radius <= self.schedule.outermost();
        // The indicator and the outputs read the same samples, in one pass.
        let read = self.read_corners(location, corner_radius, indicator, Some(e_y));
        if indicator {
            prediction.success_interpolated = read;
        }
        prediction
    }

    /// [`Self::predict_into`] with a freshly allocated output vector, for convenience.
    pub fn predict(&self, error: &[f64]) -> Result<(Prediction, Vec<f64>), PredictError> {
        let mut e_y = vec![0.0; self.output_dims];
        let p = self.predict_into(error, &mut e_y)?;
        Ok((p, e_y))
    }

    /// The verdicts of `error` (physical units) without its output error, and its cell.
    pub fn verdicts(
        &self,
        error: &[f64],
        hint: Option<u32>,
    ) -> Result<(Verdicts, u32), PredictError> {
        let (s, r) = self.scale(error)?;
        if r == 0.0 {
            return Ok((self.origin_verdicts(), 0));
        }
        let location = self.locate(&s[..self.cells.dims], hint);
        Ok((self.verdicts_at(&location, r), location.cell))
    }

    pub(super) fn at_origin(&self, e_y: &mut [f64]) -> Prediction {
        let m = self.output_dims;
        for (out, &y) in e_y.iter_mut().zip(&self.outputs[..m]) {
            *out = f64::from(y);
        }
        let ok = self.origin_success;
        // No direction: the boundary is the closest one of any direction, found once by whoever
        // owns the rays.
        let min_radius = self.min_success_radius;
        Prediction {
            status: Status::Ok,
            success: ok,
            success_boundary: ok,
            success_conservative: ok && min_radius > 0.0,
            success_optimistic: ok,
            success_smooth: self.smooth.map(|_| ok),
            success_interpolated: if ok { 1.0 } else { 0.0 },
            radius_lattice_units: 0.0,
            boundary_radius_lattice_units: min_radius,
            margin_lattice_units: if ok { min_radius } else { 0.0 },
            unbiased_boundary_radius_lattice_units: min_radius,
            conservative_boundary_radius_lattice_units: min_radius,
            cell: 0,
            e_y_extrapolated: false,
        }
    }

    /// The verdicts at the exact origin.
    pub(super) fn origin_verdicts(&self) -> Verdicts {
        let ok = self.origin_success;
        Verdicts {
            beyond: false,
            cautious: ok,
            boundary: ok,
            conservative: ok && self.min_success_radius > 0.0,
            interpolated: ok,
            optimistic: ok,
            smooth: ok && self.smooth.is_some(),
        }
    }

    /// The verdicts of a located error at scaled radius `r`.
    pub(super) fn verdicts_at(&self, location: &Location, r: f64) -> Verdicts {
        let (mut p, corner_radius) = self.judge(location, r);
        if self.interpolated_verdicts
            && p.status == Status::Ok
            && corner_radius <= self.schedule.outermost()
        {
            p.success_interpolated = self.read_corners(location, corner_radius, true, None);
        }
        Verdicts {
            beyond: p.status == Status::Unknown,
            cautious: p.verdict(Verdict::Cautious),
            boundary: p.verdict(Verdict::Boundary),
            conservative: p.verdict(Verdict::Conservative),
            interpolated: p.verdict(Verdict::Interpolated),
            optimistic: p.verdict(Verdict::Optimistic),
            smooth: p.verdict(Verdict::Smooth),
        }
    }
}
