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
//! - [`Verdict::Smooth`]: success iff the conservative verdict holds, or the optimistic one
//!   does and `r <= 1 / g(u)`, with `g` the smooth interpolant of every ray's inverse boundary
//!   radius ([`crate::smooth`]): the most accurate verdict on curved boundaries, which the
//!   success probability integrates ([`DEFAULT_PROBABILITY_VERDICT`]). The optimistic limit
//!   keeps the global fit, which overshoots beside sharp features (a failure wedge, a hole, a
//!   jump of the radius), from claiming a success that every corner's simulations rule out. It costs about 1 µs per answer in 6D/1004, so only a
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

mod group;
mod holes;
mod judge;
mod line;
mod measure;
mod outputs;
mod predictor;
mod radii;

pub use line::Line;
pub use radii::VerdictRadii;

use crate::cells::{CellsError, CellsRef};
use crate::lattice::MAX_DIMS;
use crate::radial::{RadialSchedule, RaysRef, SampleLayout};
use crate::smooth::SmoothBoundary;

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
    smooth: Option<&'a SmoothBoundary>,
    /// Whether [`Verdicts`] carry the interpolated verdict (false in integrations of another
    /// verdict: reading the corners' flags costs a fifth of a 6D evaluation).
    interpolated_verdicts: bool,
}
