//! Prediction: the output error and the success verdicts of any input error, with the signed
//! margin to the estimated boundary.
//!
//! For `e_x` with scaled radius `r` and direction `u`, located in the cell with corners `c_k`,
//! unnormalised weights `w = A^-1 u` (for the unit `u`) and barycentric weights
//! `lambda = w / sum(w)`, four verdicts are computed from the corner rays' boundaries (see
//! [`crate::radial`]; `b_k` is a boundary's bracket midpoint, `d_k` the paper's success radius):
//!
//! - [`Verdict::Boundary`]: the boundary radius along `u` interpolated over the corners at the
//!   error's own size, `r <= B(u) = 1 / sum_k (lambda_k / b_k)` (the harmonic interpolation of
//!   the corners' boundary radii, exact for a ball around the origin). On rays with several
//!   boundaries (holes), each corner contributes the signed distance `+-|1/r - 1/b|` to its
//!   nearest boundary, positive where the ray succeeds, and the verdict is the sign of their
//!   `lambda`-weighted sum: the same rule where a ray has one boundary, and holes shrink
//!   smoothly between a corner that has one and one that has none. Its errors are as often
//!   inside as outside the true boundary for a ball, but first-order between corners: where
//!   the boundary curves within a cell it is off by the curvature times the cell's size squared.
//! - [`Verdict::Smooth`]: success iff the conservative verdict holds or `r <= 1 / g(u)`, with
//!   `g` the smooth interpolant of every ray's inverse boundary radius ([`crate::smooth`]):
//!   the most accurate verdict on curved boundaries, which the success probability integrates
//!   ([`DEFAULT_PROBABILITY_VERDICT`]). It costs about 1 µs per answer in 6D/1004, so only a
//!   predictor with the model attached computes it ([`Predictor::with_smooth`]); on cells with
//!   a corner of several boundaries it takes the boundary verdict's rule.
//! - [`Verdict::Cautious`] (the default verdict, [`DEFAULT_VERDICT`]): the same rule with the
//!   corners read at `r sqrt(sum(w))`, the geometric mean of the error's radius and its corner
//!   radius: success iff `r sqrt(sum w) <= B(u)`. It leaves a margin where the interpolation is
//!   uncertain, which grows with the cell (`sum(w) - 1` is about the cell's squared size) and
//!   vanishes as refinement shrinks the cells; measured, it keeps false positives within 2 % of
//!   the true failures where the unbiased boundary lets in 3-13 % (docs/validation.md).
//! - [`Verdict::Conservative`], the paper's polyhedral test: inside iff
//!   `r sum_k (w_k / d_k) <= 1`, with `d_k` the last simulated success before the first
//!   failure: a lower bound for convex regions.
//! - [`Verdict::Optimistic`]: success if any corner's ray succeeds at `r` with every boundary at
//!   the far end of its bracket: the upper end of the bracket a probability is reported with.
//! - [`Verdict::Interpolated`] (the default before format 2, kept for comparison): the corners'
//!   success indicators read at `R = r sum(w)` and interpolated, thresholded at 1/2. At `R` the
//!   interpolation is exact for linear outputs, but for success it pulls the boundary in to
//!   about the hull's facets: in 6D `sum(w)` reaches 1.2 (1004 directions) to 2 (98), so a point
//!   at radius `r` is judged by the corners' outcomes at up to twice `r`.
//!
//! The output error `e_y` is interpolated at `R`, where it is exact for outputs linear in the
//! error: each corner ray linearly between the radial samples bracketing `R` (the origin sample
//! is shared by every ray), the K values combined with `lambda` (the samples are stored in f32,
//! see [`crate::db::store_output`]; the sum is taken in f64). Where `R` exceeds D (the edge of
//! the sampled ball between corners) the outermost samples stand in, and the prediction says so
//! ([`Prediction::e_y_extrapolated`]): for an output linear in the error that reads it at
//! `D / R` of its value, closer than reading the rays at `r` (`1 / sum(w)`).
//!
//! The sampled region is the ball of radius D: every ray is sampled to D, and every verdict reads
//! the rays at `r`. An error beyond D is [`Status::Unknown`], never a guess.
//!
//! The prediction path does not allocate: the output error is written into a caller's buffer.

use crate::cells::{CellsError, CellsRef, Location, GROUP, WEIGHT_TOLERANCE};
use crate::criterion::SuccessTable;
use crate::db::{Contents, Database};
use crate::lattice::MAX_DIMS;
use crate::radial::{
    min_success_radius, origin_success, success_radius, Boundary, RadialSchedule, RaysRef,
    SampleLayout,
};
use crate::smooth::{SmoothBoundary, SmoothError};
use crate::subtask::StatusFlags;

/// Whether a prediction could be made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Inside the sampled ball: every field is meaningful.
    Ok,
    /// Beyond the sampled radius D: only `radius_lattice_units` and the boundaries are filled
    /// in, every verdict is false.
    Unknown,
}

/// A way to judge success from the database; see the module documentation for each.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    /// The boundary radius interpolated over the corners read at `r sqrt(sum(w))`.
    #[default]
    Cautious,
    /// The boundary radius interpolated over the corners at the error's own size.
    Boundary,
    /// The paper's conservative polyhedral test.
    Conservative,
    /// The corners' success indicators interpolated at `R = r sum(w)`, thresholded at 1/2.
    Interpolated,
    /// Success if any corner succeeds at `r` (the far end of every bracket).
    Optimistic,
    /// The boundary radius of the smooth model fitted over every ray ([`crate::smooth`]) at
    /// the error's direction, read at its own size. Only a predictor with the model attached
    /// ([`Predictor::with_smooth`]; integration attaches it itself) computes it; without, it
    /// is never success.
    Smooth,
}

impl Verdict {
    /// Every verdict, in the order reports list them.
    pub const ALL: [Verdict; 6] = [
        Verdict::Cautious,
        Verdict::Boundary,
        Verdict::Conservative,
        Verdict::Interpolated,
        Verdict::Optimistic,
        Verdict::Smooth,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            Verdict::Cautious => "cautious",
            Verdict::Boundary => "boundary",
            Verdict::Conservative => "conservative",
            Verdict::Interpolated => "interpolated",
            Verdict::Optimistic => "optimistic",
            Verdict::Smooth => "smooth",
        }
    }
}

/// The verdict every answer uses unless told otherwise: the most accurate one whose false
/// positives stay within 2 % of the true failures on the validations of docs/validation.md.
pub const DEFAULT_VERDICT: Verdict = Verdict::Cautious;

/// The verdict a success probability integrates unless told otherwise: the smooth boundary,
/// the most accurate estimate of the boundary (a probability is an expectation, so misjudged
/// errors inside and outside the boundary should cancel, not be traded for fewer false
/// positives); measured within 0.005 of the truth on the analytic 6D regions where the
/// corner interpolation of [`Verdict::Boundary`] was off by up to 0.012.
pub const DEFAULT_PROBABILITY_VERDICT: Verdict = Verdict::Smooth;

/// The answer for one input error. Lengths in scaled lattice units (the database's unit scales
/// convert them); the output error itself is in the subtask's physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Ok or unknown.
    pub status: Status,
    /// The default verdict ([`DEFAULT_VERDICT`], the cautious one).
    pub success: bool,
    /// The unbiased boundary verdict.
    pub success_boundary: bool,
    /// The paper's conservative polyhedral verdict.
    pub success_conservative: bool,
    /// The optimistic verdict.
    pub success_optimistic: bool,
    /// The smooth verdict, when the predictor has the smooth model attached.
    pub success_smooth: Option<bool>,
    /// The success indicator interpolated at `R = r sum(w)`, in [0, 1] (NaN where `R > D`); its
    /// threshold at 1/2 is [`Verdict::Interpolated`].
    pub success_interpolated: f64,
    /// Scaled radius `r` of the input error.
    pub radius_lattice_units: f64,
    /// The radius along the input's direction where the default verdict changes nearest to
    /// `r` (D where it never does inside the sampled ball).
    pub boundary_radius_lattice_units: f64,
    /// Signed distance to that boundary: positive where the default verdict is success.
    pub margin_lattice_units: f64,
    /// Where the unbiased boundary verdict changes nearest to `r`.
    pub unbiased_boundary_radius_lattice_units: f64,
    /// The conservative boundary radius `r*(u) = 1 / sum_k (w_k / d_k)` along the direction.
    pub conservative_boundary_radius_lattice_units: f64,
    /// The cell the direction fell in.
    pub cell: u32,
    /// Whether `e_y` is extrapolated: the corner radius `R = r sum(w)` lies beyond D (between
    /// the hull's facets scaled to D and the ball of radius D), so the rays' outermost samples
    /// stand in for the samples at `R`.
    pub e_y_extrapolated: bool,
}

impl Prediction {
    /// The verdict of `verdict` (false when the status is unknown).
    pub fn verdict(&self, verdict: Verdict) -> bool {
        if self.status != Status::Ok {
            return false;
        }
        match verdict {
            Verdict::Cautious => self.success,
            Verdict::Boundary => self.success_boundary,
            Verdict::Conservative => self.success_conservative,
            Verdict::Interpolated => self.success_interpolated >= 0.5,
            Verdict::Optimistic => self.success_optimistic,
            Verdict::Smooth => self.success_smooth == Some(true),
        }
    }

    /// The conservative margin `r*(u) - r` (the paper's histograms).
    pub fn conservative_margin_lattice_units(&self) -> f64 {
        self.conservative_boundary_radius_lattice_units - self.radius_lattice_units
    }
}

/// The verdicts of one error without its output error: what integration needs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdicts {
    /// Beyond the sampled radius D (every verdict false).
    pub beyond: bool,
    /// [`Verdict::Cautious`].
    pub cautious: bool,
    /// [`Verdict::Boundary`].
    pub boundary: bool,
    /// [`Verdict::Conservative`].
    pub conservative: bool,
    /// [`Verdict::Interpolated`].
    pub interpolated: bool,
    /// [`Verdict::Optimistic`].
    pub optimistic: bool,
    /// [`Verdict::Smooth`] (false without the smooth model).
    pub smooth: bool,
}

impl Verdicts {
    /// The verdict of `verdict`.
    #[inline]
    pub fn get(&self, verdict: Verdict) -> bool {
        match verdict {
            Verdict::Cautious => self.cautious,
            Verdict::Boundary => self.boundary,
            Verdict::Conservative => self.conservative,
            Verdict::Interpolated => self.interpolated,
            Verdict::Optimistic => self.optimistic,
            Verdict::Smooth => self.smooth,
        }
    }
}

/// Why no prediction could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PredictError {
    /// The input error has the wrong number of coordinates.
    #[error("input error has {got} coordinates, the database has {expected}")]
    WrongDims {
        /// K.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// The output buffer has the wrong length.
    #[error("output buffer has {got} entries, the database has {expected} output coordinates")]
    WrongOutputDims {
        /// M.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// NaN or infinity in the input.
    #[error("input error coordinate {index} is not finite")]
    NonFinite {
        /// Which coordinate.
        index: usize,
    },
    /// Finite coordinates whose radius in lattice units overflows (`f64` squares beyond
    /// 1.8e308): far beyond any database's D, but with no radius to report, so not an
    /// unknown-beyond-D answer. Usually a unit mistake.
    #[error(
        "input error is too large: its radius in lattice units overflows (far beyond D; are its \
         units the database's?)"
    )]
    TooLarge,
    /// A success table built for another database.
    #[error("success table does not belong to this database ({samples} samples, {directions} directions expected)")]
    TableMismatch {
        /// Samples of the database.
        samples: usize,
        /// Directions of the database.
        directions: usize,
    },
    /// A batch's buffers do not match its errors ([`Predictor::predict_batch`]).
    #[error(
        "a batch of {values} error values, {answers} answer slots and {outputs} output values does \
         not fit the database's {dims} coordinates and {output_dims} outputs per error"
    )]
    BatchShape {
        /// Error coordinates given (a whole number of K-coordinate rows expected).
        values: usize,
        /// Answer slots given (one per row expected).
        answers: usize,
        /// Output values given (M per row expected).
        outputs: usize,
        /// K.
        dims: usize,
        /// M.
        output_dims: usize,
    },
    /// Location failed (cannot happen for validated input; kept for completeness).
    #[error(transparent)]
    Cells(#[from] CellsError),
}

/// Borrowed database arrays and the few numbers prediction needs; built from a mapped
/// [`Database`] or from owned [`Contents`].
#[derive(Debug, Clone, Copy)]
pub struct Predictor<'a> {
    cells: CellsRef<'a>,
    scales: &'a [f64],
    /// `1 / scales`: a query multiplies rather than divides.
    inverse_scales: [f64; MAX_DIMS],
    flags: &'a [u32],
    outputs: &'a [f32],
    rays: RaysRef<'a>,
    origin_success: bool,
    /// The smallest success radius of any ray ([`crate::radial::min_success_radius`]): the
    /// conservative boundary at the exact origin, computed by whoever owns the rays.
    min_success_radius: f64,
    output_dims: usize,
    layout: SampleLayout,
    schedule: RadialSchedule,
    corner_exponent: f64,
    outputs_at_own_radius: bool,
    smooth: Option<&'a SmoothBoundary>,
    /// Whether [`Verdicts`] carry the interpolated verdict (false in integrations of another
    /// verdict: reading the corners' flags costs a fifth of a 6D evaluation).
    interpolated_verdicts: bool,
}

/// Boundaries a cell's corners may have for [`Predictor::boundary_slow`] to read them from a
/// copy on the stack ([`CellRays`]): a few on the shipped databases, more than this only on
/// rays that change verdict dozens of times. Breakpoints (a boundary, and a midpoint between
/// two) are at most twice as many.
const GATHERED_BOUNDARIES: usize = 48;

/// The boundaries of a located cell's corners of positive weight, copied with what
/// [`Predictor::boundary_slow`] computes from them at every step: their inverses, and every
/// breakpoint of [`Predictor::next_breakpoint`] sorted ascending.
struct CellRays {
    /// Corners of positive weight, in corner order.
    corners: usize,
    lambda: [f64; MAX_DIMS],
    /// Whether the ray beyond a corner's last boundary succeeds.
    last_state: [bool; MAX_DIMS],
    /// Corner `c`'s boundaries are `start[c]..start[c + 1]`.
    start: [usize; MAX_DIMS + 1],
    estimate: [f64; GATHERED_BOUNDARIES],
    inverse: [f64; GATHERED_BOUNDARIES],
    inverse_max_radius: f64,
    breakpoints: [f64; 2 * GATHERED_BOUNDARIES],
    breakpoint_count: usize,
}

impl CellRays {
    /// `None` if the corners have more than [`GATHERED_BOUNDARIES`] boundaries.
    fn gather(p: &Predictor<'_>, location: &Location) -> Option<CellRays> {
        let mut g = CellRays {
            corners: 0,
            lambda: [0.0; MAX_DIMS],
            last_state: [false; MAX_DIMS],
            start: [0; MAX_DIMS + 1],
            estimate: [0.0; GATHERED_BOUNDARIES],
            inverse: [0.0; GATHERED_BOUNDARIES],
            inverse_max_radius: 1.0 / p.max_radius(),
            breakpoints: [0.0; 2 * GATHERED_BOUNDARIES],
            breakpoint_count: 0,
        };
        let mut n = 0;
        for j in 0..p.cells.dims {
            let lambda = location.weights[j];
            if lambda <= 0.0 {
                continue;
            }
            let ray = p.rays.ray(location.corners[j] as usize);
            if n + ray.len() > GATHERED_BOUNDARIES {
                return None;
            }
            let c = g.corners;
            g.lambda[c] = lambda;
            g.last_state[c] = p.origin_success ^ (ray.len() % 2 == 1);
            g.start[c] = n;
            // The breakpoints are `next_breakpoint`'s candidates, made in the same loop as the
            // copies (a shared breakpoint iterator, a second pass, measured 1.6 % more
            // instructions per grasp-3d-42 prediction).
            let mut previous: Option<f64> = None;
            for b in ray.iter().map(Boundary::estimate) {
                g.estimate[n] = b;
                g.inverse[n] = 1.0 / b;
                n += 1;
                g.breakpoints[g.breakpoint_count] = b;
                g.breakpoint_count += 1;
                if let Some(a) = previous {
                    g.breakpoints[g.breakpoint_count] = 2.0 / (1.0 / a + 1.0 / b);
                    g.breakpoint_count += 1;
                }
                previous = Some(b);
            }
            g.corners += 1;
            g.start[g.corners] = n;
        }
        g.breakpoints[..g.breakpoint_count].sort_unstable_by(f64::total_cmp);
        Some(g)
    }

    /// The weighted sum of the corners' [`signed_distance`]s at `rho`, with the same operations
    /// in the same order.
    #[inline]
    fn field(&self, origin_success: bool, rho: f64) -> f64 {
        let t = 1.0 / rho;
        let mut sum = 0.0;
        for c in 0..self.corners {
            let mut state = origin_success;
            let mut distance = FAR;
            for i in self.start[c]..self.start[c + 1] {
                distance = distance.min((t - self.inverse[i]).abs());
                if self.estimate[i] <= rho {
                    state = !state;
                }
            }
            if self.last_state[c] {
                distance = distance.min((t - self.inverse_max_radius).abs());
            }
            sum += self.lambda[c] * if state { distance } else { -distance };
        }
        sum
    }
}

/// [`Predictor::next_breakpoint`] over the ascending `points`, from position `at` (advanced past
/// what it passes): the smallest point beyond `rho (1 + 1e-12)` and within `max_radius`
/// (outward), or the largest below `rho (1 - 1e-12)` and above 0 (inward). The walk's previous
/// point only moves away from where it started, so no point needs to be looked at twice.
#[inline]
fn next_in_sorted(
    points: &[f64],
    at: &mut usize,
    rho: f64,
    max_radius: f64,
    outward: bool,
) -> Option<f64> {
    if outward {
        while *at < points.len() {
            let x = points[*at];
            *at += 1;
            if x > rho * (1.0 + 1e-12) {
                return (x <= max_radius).then_some(x);
            }
        }
    } else {
        while *at > 0 {
            *at -= 1;
            let x = points[*at];
            if x < rho * (1.0 - 1e-12) {
                return (x > 0.0).then_some(x);
            }
        }
    }
    None
}

/// Stand-in for an infinite distance in the signed-distance sum (finite, so a zero weight
/// times it is zero, not NaN).
const FAR: f64 = 1e300;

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
            corner_exponent: 0.0,
            outputs_at_own_radius: false,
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
        let mut p = Predictor::from_parts(
            self.cells,
            self.scales,
            &table.flags,
            self.outputs,
            rays,
            min_success_radius(origin_success(&table.flags), &rays, self.max_radius()),
            self.output_dims,
            self.layout,
            self.schedule,
        );
        p.corner_exponent = self.corner_exponent;
        p.outputs_at_own_radius = self.outputs_at_own_radius;
        Ok(p)
    }

    /// The unbiased boundary verdict reading the corners at `r sum(w)^exponent` instead of `r`
    /// (exponent 0, the default; 1/2 is the cautious verdict's reading, 1 reads them at the
    /// hull's facets like the interpolated verdict). For measuring the rule, not for production
    /// use.
    pub fn with_corner_exponent(mut self, exponent: f64) -> Self {
        self.corner_exponent = exponent;
        self
    }

    /// `e_y` read on the corner rays at the error's own radius `r` instead of the corner radius
    /// `R` (what the paper's wording suggests; measured against `R` in docs/validation.md).
    /// For measuring, not for production use.
    pub fn with_outputs_at_own_radius(mut self, yes: bool) -> Self {
        self.outputs_at_own_radius = yes;
        self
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
    fn scale(&self, error: &[f64]) -> Result<([f64; MAX_DIMS], f64), PredictError> {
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
    fn locate(&self, s: &[f64], hint: Option<u32>) -> Location {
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
    fn predict_at(&self, location: &Location, r: f64, e_y: &mut [f64]) -> Prediction {
        let (mut prediction, corner_radius) = self.judge(location, r);
        if prediction.status != Status::Ok {
            e_y.fill(f64::NAN);
            return prediction;
        }
        let indicator = corner_radius <= self.schedule.outermost();
        let radius = if self.outputs_at_own_radius {
            r
        } else {
            corner_radius
        };
        if radius == corner_radius {
            // The usual case: the indicator and the outputs read the same samples, in one pass.
            let read = self.read_corners(location, radius, indicator, Some(e_y));
            if indicator {
                prediction.success_interpolated = read;
            }
        } else {
            if indicator {
                prediction.success_interpolated =
                    self.read_corners(location, corner_radius, true, None);
            }
            self.read_corners(location, radius, false, Some(e_y));
        }
        prediction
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

    /// [`Self::verdicts`] of up to [`GROUP`] errors together (rows of `errors`, first K
    /// coordinates, physical units), their cell searches interleaved
    /// ([`CellsRef::locate_group`]): the same answers, faster per error. `out[i]` gets row
    /// `i`'s answer; rows beyond `out` or [`GROUP`] are not looked at.
    pub fn verdicts_group(
        &self,
        errors: &[[f64; MAX_DIMS]],
        out: &mut [Result<(Verdicts, u32), PredictError>],
    ) {
        let n = errors.len().min(out.len()).min(GROUP);
        let group = self.locate_rows(&errors[..n], |q, e| out[q] = Err(e));
        let (radii, valid, located) = (&group.radii, &group.valid, &group.located);
        for q in 0..n {
            if !valid[q] {
                continue;
            }
            if radii[q] == 0.0 {
                out[q] = Ok((self.origin_verdicts(), 0));
                continue;
            }
            out[q] = match &located[q] {
                Ok(location) => Ok((self.verdicts_at(location, radii[q]), location.cell)),
                Err(e) => Err(PredictError::from(e.clone())),
            };
        }
    }

    /// [`Self::predict_into`] of up to [`GROUP`] errors together (rows of `errors`, first K
    /// coordinates, physical units), their cell searches interleaved: the same answers, faster
    /// per error. Row `i`'s output error goes to `e_y[i * M..(i + 1) * M]`.
    pub fn predict_group(
        &self,
        errors: &[[f64; MAX_DIMS]],
        e_y: &mut [f64],
        out: &mut [Result<Prediction, PredictError>],
    ) {
        let m = self.output_dims;
        let n = errors.len().min(out.len()).min(GROUP);
        if e_y.len() < n * m {
            for slot in out[..n].iter_mut() {
                *slot = Err(PredictError::WrongOutputDims {
                    expected: n * m,
                    got: e_y.len(),
                });
            }
            return;
        }
        let group = self.locate_rows(&errors[..n], |q, e| out[q] = Err(e));
        let (radii, valid, located) = (&group.radii, &group.valid, &group.located);
        for q in 0..n {
            if !valid[q] {
                continue;
            }
            let e_y = &mut e_y[q * m..(q + 1) * m];
            if radii[q] == 0.0 {
                out[q] = Ok(self.at_origin(e_y));
                continue;
            }
            out[q] = match &located[q] {
                Ok(location) => Ok(self.predict_at(location, radii[q], e_y)),
                Err(e) => Err(PredictError::from(e.clone())),
            };
        }
    }

    /// Predicts many errors: `errors` holds K coordinates per error (physical units, row after
    /// row), row `i`'s answer goes to `out[i]` and its output error to `e_y[i * M..(i + 1) * M]`.
    /// The answers of [`Self::predict_into`] bit for bit, computed [`GROUP`] rows at a time
    /// through [`Self::predict_group`]: a 6D cell search spends most of its time waiting for
    /// memory, and interleaving several lets the waits overlap (10-20 % faster per error than
    /// one call each on a 6D/1004 database, bench/README.md). A row that cannot be
    /// predicted (NaN, say) gets its error in `out` and does not stop the others; buffers that
    /// do not fit the rows are refused as a whole, before anything is written (the output
    /// values of a row answered with an error are left as they were). Does not
    /// allocate; for all cores, split the rows into chunks (e.g. rayon's `par_chunks`) and call
    /// this on each.
    pub fn predict_batch(
        &self,
        errors: &[f64],
        e_y: &mut [f64],
        out: &mut [Result<Prediction, PredictError>],
    ) -> Result<(), PredictError> {
        let (k, m) = (self.cells.dims, self.output_dims);
        let rows = errors.len() / k.max(1);
        if k == 0 || errors.len() % k != 0 || out.len() != rows || e_y.len() != rows * m {
            return Err(PredictError::BatchShape {
                values: errors.len(),
                answers: out.len(),
                outputs: e_y.len(),
                dims: k,
                output_dims: m,
            });
        }
        let mut group = [[0.0f64; MAX_DIMS]; GROUP];
        for (first, chunk) in (0..rows).step_by(GROUP).zip(errors.chunks(k * GROUP)) {
            let n = chunk.len() / k;
            for (row, error) in group.iter_mut().zip(chunk.chunks_exact(k)) {
                row[..k].copy_from_slice(error);
            }
            self.predict_group(
                &group[..n],
                &mut e_y[first * m..(first + n) * m],
                &mut out[first..first + n],
            );
        }
        Ok(())
    }

    /// Scales up to [`GROUP`] rows and locates them together; a row that cannot be scaled is
    /// reported to `refuse` (and marked invalid).
    #[inline]
    fn locate_rows(
        &self,
        errors: &[[f64; MAX_DIMS]],
        mut refuse: impl FnMut(usize, PredictError),
    ) -> LocatedRows {
        let n = errors.len().min(GROUP);
        let k = self.cells.dims;
        let mut scaled = [[0.0f64; MAX_DIMS]; GROUP];
        let mut rows = LocatedRows {
            radii: [0.0; GROUP],
            valid: [false; GROUP],
            located: std::array::from_fn(|_| Err(CellsError::Zero)),
        };
        for q in 0..n {
            match self.scale(&errors[q][..k]) {
                Ok((s, r)) => {
                    scaled[q] = s;
                    rows.radii[q] = r;
                    rows.valid[q] = true;
                }
                Err(e) => refuse(q, e),
            }
        }
        self.cells
            .locate_group(&scaled[..n], &mut rows.located[..n]);
        rows
    }

    /// The verdicts at the exact origin.
    fn origin_verdicts(&self) -> Verdicts {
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
    fn verdicts_at(&self, location: &Location, r: f64) -> Verdicts {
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

    /// [`Self::predict_into`] with a freshly allocated output vector, for convenience.
    pub fn predict(&self, error: &[f64]) -> Result<(Prediction, Vec<f64>), PredictError> {
        let mut e_y = vec![0.0; self.output_dims];
        let p = self.predict_into(error, &mut e_y)?;
        Ok((p, e_y))
    }

    fn at_origin(&self, e_y: &mut [f64]) -> Prediction {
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

    /// Every verdict and margin at radius `r` in the located cell but the interpolated one
    /// ([`Self::interpolated_indicator`]); also returns the corner radius `R = r sum(w)` at
    /// which the outputs are read.
    #[inline]
    fn judge(&self, location: &Location, r: f64) -> (Prediction, f64) {
        let k = self.cells.dims;
        let d = self.max_radius();
        // `location` is of the scaled error, whose raw weights are r times those of `u`.
        // Divisions are few and independent of each other: they dominate this function.
        let weight_sum = location.weight_sum / r;
        let corner_radius = location.weight_sum;
        // The unbiased boundary reads the corners at rho = r stretch (stretch 1, unless
        // measuring another reading), the cautious one at r sqrt(sum(w)).
        let unbiased_stretch = if self.corner_exponent == 0.0 {
            1.0
        } else {
            weight_sum.powf(self.corner_exponent)
        };
        let mut inverse_conservative = 0.0;
        let mut inverse_boundary = 0.0;
        let mut simple = true;
        let mut optimistic = false;
        for j in 0..k {
            let corner = location.corners[j] as usize;
            let ray = self.rays.ray(corner);
            let lambda = location.weights[j];
            let w = lambda * weight_sum;
            let d_k = success_radius(self.origin_success, ray, d);
            if w > 0.0 {
                // A corner with d_k = 0 makes the boundary 0 (inverse infinite), as it should.
                inverse_conservative += w / d_k;
                optimistic |= optimistic_at(self.origin_success, ray, r);
            }
            if self.origin_success && ray.len() <= 1 {
                let b = ray.first().map_or(d, Boundary::estimate);
                inverse_boundary += lambda / b;
            } else {
                simple = false;
            }
        }
        let conservative_boundary = 1.0 / inverse_conservative;
        let cautious_stretch = weight_sum.sqrt();
        let ((unbiased, unbiased_boundary), (success, boundary)) = if simple {
            let b = 1.0 / inverse_boundary;
            let unbiased_b = if unbiased_stretch == 1.0 {
                b
            } else {
                b / unbiased_stretch
            };
            let cautious_b = b / cautious_stretch;
            (
                (r <= unbiased_b, unbiased_b.min(d)),
                (r <= cautious_b, cautious_b.min(d)),
            )
        } else {
            // Both readings walk the same corners' boundaries: gather them once.
            let gathered = CellRays::gather(self, location);
            let gathered = gathered.as_ref();
            (
                self.boundary_slow(location, r, unbiased_stretch, gathered),
                self.boundary_slow(location, r, cautious_stretch, gathered),
            )
        };
        let signed = |ok: bool, b: f64| if ok { (b - r).abs() } else { -(b - r).abs() };
        // The smooth model, within the bracket the representation allows (success where the
        // conservative verdict holds, failure where not even the optimistic one does: most
        // errors, at no cost), where every corner has at most one boundary; elsewhere (holes, a
        // failing origin) the unbiased boundary's rule.
        let conservative = r * inverse_conservative <= 1.0;
        let smooth = self.smooth.map(|model| {
            if conservative {
                return true;
            }
            if !simple {
                return unbiased;
            }
            let mut u = [0.0; MAX_DIMS];
            for j in 0..k {
                let c = self.cells.direction(location.corners[j] as usize);
                for (ui, ci) in u[..k].iter_mut().zip(c) {
                    *ui += location.weights[j] * ci;
                }
            }
            let norm = u[..k].iter().map(|x| x * x).sum::<f64>().sqrt();
            for ui in u[..k].iter_mut() {
                *ui /= norm;
            }
            r <= model.radius(&u[..k])
        });
        let mut p = Prediction {
            status: Status::Ok,
            success,
            success_boundary: unbiased,
            success_conservative: conservative,
            success_optimistic: optimistic,
            success_smooth: smooth,
            success_interpolated: f64::NAN,
            radius_lattice_units: r,
            boundary_radius_lattice_units: boundary,
            margin_lattice_units: signed(success, boundary),
            unbiased_boundary_radius_lattice_units: unbiased_boundary,
            conservative_boundary_radius_lattice_units: conservative_boundary,
            cell: location.cell,
            e_y_extrapolated: corner_radius > self.schedule.outermost(),
        };
        if r > self.schedule.outermost() {
            p.status = Status::Unknown;
            p.success = false;
            p.success_boundary = false;
            p.success_conservative = false;
            p.success_optimistic = false;
            p.success_smooth = p.success_smooth.map(|_| false);
            return (p, corner_radius);
        }
        (p, corner_radius)
    }

    /// The boundary verdict on cells with a corner of several boundaries (or a failing origin):
    /// the sign of the weighted signed distances, and the nearest radius where it changes.
    /// `gathered`: the corners' boundaries and breakpoints on the stack ([`CellRays`]), walked
    /// in order instead of searching the corners for each next breakpoint, with the boundaries'
    /// inverses computed once (the same points, the same operations in the same order, so the
    /// same bits; on the shipped Rapier databases the search was three quarters of a
    /// prediction). `None` (too many to gather): read from the rays at each step.
    fn boundary_slow(
        &self,
        location: &Location,
        r: f64,
        stretch: f64,
        gathered: Option<&CellRays>,
    ) -> (bool, f64) {
        let d = self.max_radius();
        let field = |rho: f64| -> f64 {
            if let Some(g) = gathered {
                return g.field(self.origin_success, rho);
            }
            let mut sum = 0.0;
            for j in 0..self.cells.dims {
                let lambda = location.weights[j];
                if lambda > 0.0 {
                    let ray = self.rays.ray(location.corners[j] as usize);
                    sum += lambda * signed_distance(self.origin_success, ray, d, rho);
                }
            }
            sum
        };
        let sorted = gathered.map(|g| &g.breakpoints[..g.breakpoint_count]);
        let rho = r * stretch;
        let here = field(rho);
        let success = here >= 0.0;
        // The field is piecewise linear in 1/rho between the corners' breakpoints (their
        // boundaries and the points halfway between two, in 1/rho): look for the nearest
        // breakpoint on either side where its sign differs, and interpolate linearly in 1/rho.
        const MAX_BREAKPOINTS: usize = 64;
        let mut nearest = if success { d } else { 0.0 };
        let mut best = (nearest - rho).abs();
        for outward in [true, false] {
            let mut previous = (rho, here);
            // Position in `sorted`: the next candidate outward, or one past the next inward.
            let mut at = sorted.map_or(0, |points| if outward { 0 } else { points.len() });
            for _ in 0..MAX_BREAKPOINTS {
                let next = match sorted {
                    Some(points) => next_in_sorted(points, &mut at, previous.0, d, outward),
                    None => self.next_breakpoint(location, previous.0, outward),
                };
                let Some(next) = next else {
                    break;
                };
                let value = field(next);
                if (value >= 0.0) != success {
                    let (t0, t1) = (1.0 / previous.0, 1.0 / next);
                    let t = t0 + (t1 - t0) * previous.1 / (previous.1 - value);
                    let crossing = 1.0 / t;
                    if (crossing - rho).abs() < best {
                        best = (crossing - rho).abs();
                        nearest = crossing;
                    }
                    break;
                }
                previous = (next, value);
            }
        }
        (success, (nearest / stretch).min(d))
    }

    /// The corners' next breakpoint beyond `rho` (outward) or before it (inward).
    fn next_breakpoint(&self, location: &Location, rho: f64, outward: bool) -> Option<f64> {
        let d = self.max_radius();
        let mut best: Option<f64> = None;
        let mut consider = |x: f64| {
            let ok = if outward {
                x > rho * (1.0 + 1e-12) && x <= d
            } else {
                x < rho * (1.0 - 1e-12) && x > 0.0
            };
            if ok && best.is_none_or(|b| if outward { x < b } else { x > b }) {
                best = Some(x);
            }
        };
        for j in 0..self.cells.dims {
            if location.weights[j] <= 0.0 {
                continue;
            }
            let ray = self.rays.ray(location.corners[j] as usize);
            let mut previous: Option<f64> = None;
            for b in ray.iter().map(Boundary::estimate) {
                consider(b);
                if let Some(a) = previous {
                    consider(2.0 / (1.0 / a + 1.0 / b));
                }
                previous = Some(b);
            }
        }
        best
    }

    /// Calls `each(sample, weight)` for the samples of the corners' rays bracketing `radius`,
    /// each weighted by its corner's barycentric weight times the linear factor along the ray,
    /// in corner order, the lower step first; terms of weight zero left out.
    #[inline(always)]
    fn each_corner_sample(
        &self,
        location: &Location,
        radius: f64,
        mut each: impl FnMut(usize, f64),
    ) {
        let (lower, t) = self.bracket(radius);
        for j in 0..self.cells.dims {
            let direction = location.corners[j] as usize;
            for (step, factor) in [(lower, 1.0 - t), (lower + 1, t)] {
                let weight = location.weights[j] * factor;
                if weight != 0.0 {
                    each(self.layout.index(direction, step), weight);
                }
            }
        }
    }

    /// Whether sample `index` succeeded (in the database's flags or the criterion's table).
    #[inline(always)]
    fn succeeds(&self, index: usize) -> bool {
        StatusFlags::succeeded(self.flags[index])
    }

    /// Reads the samples of the corners' rays bracketing `radius` once
    /// ([`Self::each_corner_sample`]): returns the corners' success indicators
    /// interpolated there if `indicator` (else 0), and writes `e_y` interpolated there into
    /// `e_y` if given (see the module documentation). The prediction's indicator and outputs
    /// are usually read at the same radius, and one pass reads each sample's flags and outputs
    /// together (callgrind, 6D/1004: a pass for each with the samples kept on the stack
    /// between them cost some 200 instructions more per prediction).
    #[inline]
    fn read_corners(
        &self,
        location: &Location,
        radius: f64,
        indicator: bool,
        e_y: Option<&mut [f64]>,
    ) -> f64 {
        /// The pass for M outputs known at compile time (the inner loop unrolls); the same
        /// terms in the same order as the general loop, so the same bits.
        #[inline(always)]
        fn fixed<const M: usize>(
            p: &Predictor<'_>,
            location: &Location,
            radius: f64,
            indicator: bool,
            e_y: Option<&mut [f64]>,
        ) -> f64 {
            let outputs = e_y.is_some();
            let mut sum = [0.0f64; M];
            let mut success = 0.0;
            p.each_corner_sample(location, radius, |sample, weight| {
                if indicator && p.succeeds(sample) {
                    success += weight;
                }
                if outputs {
                    let y: &[f32; M] = p.outputs[sample * M..(sample + 1) * M]
                        .try_into()
                        .expect("a sample has M outputs");
                    for i in 0..M {
                        sum[i] += weight * f64::from(y[i]);
                    }
                }
            });
            if let Some(e_y) = e_y {
                e_y.copy_from_slice(&sum);
            }
            success
        }
        let success = match self.output_dims {
            _ if e_y.is_none() => fixed::<0>(self, location, radius, indicator, None),
            1 => fixed::<1>(self, location, radius, indicator, e_y),
            2 => fixed::<2>(self, location, radius, indicator, e_y),
            3 => fixed::<3>(self, location, radius, indicator, e_y),
            4 => fixed::<4>(self, location, radius, indicator, e_y),
            5 => fixed::<5>(self, location, radius, indicator, e_y),
            6 => fixed::<6>(self, location, radius, indicator, e_y),
            7 => fixed::<7>(self, location, radius, indicator, e_y),
            8 => fixed::<8>(self, location, radius, indicator, e_y),
            m => {
                let mut e_y = e_y;
                if let Some(e_y) = e_y.as_deref_mut() {
                    e_y.fill(0.0);
                }
                let mut success = 0.0;
                self.each_corner_sample(location, radius, |sample, weight| {
                    if indicator && self.succeeds(sample) {
                        success += weight;
                    }
                    if let Some(e_y) = e_y.as_deref_mut() {
                        let y = &self.outputs[sample * m..(sample + 1) * m];
                        for (out, &v) in e_y.iter_mut().zip(y) {
                            *out += weight * f64::from(v);
                        }
                    }
                });
                success
            }
        };
        success.clamp(0.0, 1.0)
    }

    /// The radial steps bracketing `radius` and the fraction of the way to the upper one (the
    /// last two steps, fraction 1, beyond the last sample).
    #[inline]
    fn bracket(&self, radius: f64) -> (usize, f64) {
        let steps = self.layout.steps;
        let position = radius / self.schedule.epsilon;
        // Truncation is the floor of a non-negative radius (and a libm call cheaper).
        let lower = position as usize;
        if lower >= steps {
            (steps - 1, 1.0)
        } else {
            (lower, position - lower as f64)
        }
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

/// Whether a ray succeeds at `r` with every boundary at the far end of its bracket (success
/// stretches as long as the observations allow).
#[inline]
fn optimistic_at(origin_success: bool, ray: &[Boundary], r: f64) -> bool {
    let mut state = origin_success;
    for b in ray {
        // Between `inner` and `outer` either state is possible: success is.
        if r < b.inner {
            return state;
        }
        if r <= b.outer {
            return true;
        }
        state = !state;
    }
    state
}

/// A ray's signed distance at `rho` to its nearest boundary, in inverse radius: positive where
/// it succeeds. The end of the sampled ray, D, counts as a boundary when the ray succeeds there
/// (success is not known beyond it). [`CellRays::field`] repeats this loop over its copies (an
/// iterator shared by both measured 5 % more instructions per grasp-3d-42 prediction, the
/// closure around it no longer inlined).
#[inline]
fn signed_distance(origin_success: bool, ray: &[Boundary], max_radius: f64, rho: f64) -> f64 {
    let t = 1.0 / rho;
    let mut state = origin_success;
    let mut distance = FAR;
    for b in ray {
        let e = b.estimate();
        distance = distance.min((t - 1.0 / e).abs());
        if e <= rho {
            state = !state;
        }
    }
    let last_state = origin_success ^ (ray.len() % 2 == 1);
    if last_state {
        distance = distance.min((t - 1.0 / max_radius).abs());
    }
    if state {
        distance
    } else {
        -distance
    }
}

/// Up to [`GROUP`] rows scaled and located together ([`Predictor::locate_rows`]).
struct LocatedRows {
    radii: [f64; GROUP],
    valid: [bool; GROUP],
    located: [Result<Location, CellsError>; GROUP],
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// The boundary verdict read from the gathered copy of the corners' rays gives the bits of
    /// the one read from the rays themselves (the path taken when they do not fit), on the
    /// shipped Rapier databases, whose rays change verdict several times.
    #[test]
    fn gathered_rays_judge_like_the_rays() {
        for file in [
            "data/grasp-3d-42.ldb",
            "data/grasp-2d-12.ldb",
            "data/place-3d-42.ldb",
        ] {
            let db = Database::open(file).unwrap();
            let p = Predictor::new(&db);
            let k = p.dims();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
            let (mut gathered, mut several) = (0, 0);
            for _ in 0..3000 {
                let error: Vec<f64> = (0..k)
                    .map(|i| rng.gen_range(-1.2..1.2) * p.max_radius() * p.scales()[i])
                    .collect();
                let (s, r) = p.scale(&error).unwrap();
                if r == 0.0 {
                    continue;
                }
                let location = p.locate(&s[..k], None);
                let Some(g) = CellRays::gather(&p, &location) else {
                    continue;
                };
                gathered += 1;
                several += usize::from(g.start[g.corners] > g.corners);
                for stretch in [1.0, 1.37] {
                    let (a, ra) = p.boundary_slow(&location, r, stretch, Some(&g));
                    let (b, rb) = p.boundary_slow(&location, r, stretch, None);
                    assert_eq!((a, ra.to_bits()), (b, rb.to_bits()), "{file} {error:?}");
                }
            }
            assert!(
                gathered > 2500 && several > 100,
                "{file}: {gathered}, {several}"
            );
        }
    }
}
