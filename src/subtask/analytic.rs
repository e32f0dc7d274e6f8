//! Analytic subtasks: success regions and output errors given by formulas, so that every
//! prediction and probability the database makes can be checked against the exact answer.
//!
//! Three regions are star-shaped around the origin (the error-free execution succeeds, and along
//! every direction success holds up to a boundary radius and fails beyond it), which is what the
//! paper's per-direction radii `d_k` assume:
//! - [`Ellipsoid`]: convex, `sum (s_i / a_i)^2 <= 1` in scaled units, with a linear-plus-coupling
//!   output error;
//! - [`Star`]: non-convex, boundary radius `r0 (1 + a f(u))` with a lobed polynomial `f`, and a
//!   smooth nonlinear output error;
//! - [`Polytope`]: the lattice's own hull, represented exactly.
//!
//! [`Holed`] is not: a ball with an off-centre hole, so rays through the hole leave the success
//! region and enter it again behind the hole, which only a representation that keeps every
//! boundary along a ray can predict.

use serde_json::json;

use super::{
    check_error, unit_axes, ErrorAxis, Outcome, OutputAxis, StatusFlags, Subtask, SubtaskError,
};
use crate::lattice::{MAX_DIMS, MIN_DIMS};

/// A subtask whose success region is known exactly.
pub trait GroundTruth: Subtask {
    /// The exact boundary radius, in scaled lattice units, along the unit direction `u` (scaled
    /// coordinates): errors `r u` succeed for `r <= boundary_radius(u)` and fail beyond.
    fn boundary_radius(&self, u: &[f64]) -> f64;
}

pub(super) fn check_dims(dims: usize) -> Result<(), SubtaskError> {
    if (MIN_DIMS..=MAX_DIMS).contains(&dims) {
        Ok(())
    } else {
        Err(SubtaskError::InvalidParameters(format!(
            "error dimension {dims} is not supported (must be {MIN_DIMS}..={MAX_DIMS})"
        )))
    }
}

/// Output axes mirroring the error axes (`e_y` has the same units as `e_x`).
pub(super) fn mirrored_outputs(axes: &[ErrorAxis]) -> Vec<OutputAxis> {
    axes.iter()
        .map(|a| OutputAxis::new(&format!("out_{}", a.name), a.unit))
        .collect()
}

/// Scaled coordinates and radius of a physical error.
pub(super) fn scaled(axes: &[ErrorAxis], error: &[f64]) -> ([f64; MAX_DIMS], f64) {
    let mut s = [0.0; MAX_DIMS];
    for (i, (a, e)) in axes.iter().zip(error).enumerate() {
        s[i] = a.to_scaled(*e);
    }
    let r = s.iter().map(|x| x * x).sum::<f64>().sqrt();
    (s, r)
}

/// The lobe function `f(u)` of [`Star`]: `sum Re((u_i + i u_j)^3)` over the coordinate pairs,
/// and `u_K^3` for a lone last one; in [-1, 1] for a unit `u`, three lobes per pair.
pub(super) fn lobes(u: &[f64]) -> f64 {
    let mut f = 0.0;
    let mut pairs = u.chunks_exact(2);
    for p in &mut pairs {
        f += p[0] * p[0] * p[0] - 3.0 * p[0] * p[1] * p[1];
    }
    if let [last] = pairs.remainder() {
        f += last * last * last;
    }
    f
}

/// A convex success region: an axis-aligned ellipsoid in scaled units.
#[derive(Debug, Clone)]
pub struct Ellipsoid {
    name: String,
    axes: Vec<ErrorAxis>,
    outputs: Vec<OutputAxis>,
    semi_axes: Vec<f64>,
}

impl Ellipsoid {
    /// An ellipsoid with the given semi-axes (scaled lattice units, one per error axis).
    pub fn new(axes: Vec<ErrorAxis>, semi_axes: Vec<f64>) -> Result<Self, SubtaskError> {
        check_dims(axes.len())?;
        if semi_axes.len() != axes.len() || semi_axes.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
            return Err(SubtaskError::InvalidParameters(
                "one finite positive semi-axis per error axis is needed".into(),
            ));
        }
        Ok(Ellipsoid {
            name: format!("ellipsoid-{}d", axes.len()),
            outputs: mirrored_outputs(&axes),
            axes,
            semi_axes,
        })
    }

    /// The standard test ellipsoid: unitless axes, semi-axes cycling through 1.5, 2.5 and 1.0.
    pub fn standard(dims: usize) -> Result<Self, SubtaskError> {
        check_dims(dims)?;
        let semi = (0..dims).map(|i| [1.5, 2.5, 1.0][i % 3]).collect();
        Ellipsoid::new(unit_axes(dims), semi)
    }
}

impl Subtask for Ellipsoid {
    crate::subtask::named_axes!();
    fn parameters(&self) -> serde_json::Value {
        json!({ "kind": "ellipsoid", "semi_axes_lattice_units": self.semi_axes })
    }
    fn simulate(&self, error: &[f64]) -> Result<Outcome, SubtaskError> {
        check_error(&self.axes, error)?;
        let k = self.axes.len();
        let (s, _) = scaled(&self.axes, error);
        let q: f64 = (0..k).map(|i| (s[i] / self.semi_axes[i]).powi(2)).sum();
        // e_y = half the error plus a small coupling to the next coordinate (physical units).
        let output = (0..k)
            .map(|i| self.axes[i].to_physical(0.5 * s[i] + 0.1 * s[(i + 1) % k]))
            .collect();
        let flags = if q <= 1.0 {
            StatusFlags::SUCCESS
        } else {
            StatusFlags::default()
        };
        Ok(Outcome { flags, output })
    }
}

impl GroundTruth for Ellipsoid {
    fn boundary_radius(&self, u: &[f64]) -> f64 {
        let q: f64 = u
            .iter()
            .zip(&self.semi_axes)
            .map(|(x, a)| (x / a).powi(2))
            .sum();
        1.0 / q.sqrt()
    }
}

/// A non-convex, star-shaped success region with boundary radius
/// `R(u) = r0 (1 + a f(u))`, where `f` sums `Re((u_i + i u_j)^3) = u_i^3 - 3 u_i u_j^2` over the
/// coordinate pairs (1,2), (3,4), ... (a lone last coordinate adds `u_K^3`).
///
/// Each term is the three-lobed `rho^3 cos(3 theta)` of its pair, so `|f(u)| <= 1` on the unit
/// sphere and `R` ranges over `[r0 (1 - a), r0 (1 + a)]`; for `a > 0.1` the region has concave
/// notches between the lobes (in 2D it is non-convex where `R^2 + 2R'^2 - R R'' < 0`, which
/// holds at the notches for `a = 0.4`).
#[derive(Debug, Clone)]
pub struct Star {
    name: String,
    axes: Vec<ErrorAxis>,
    outputs: Vec<OutputAxis>,
    base_radius: f64,
    amplitude: f64,
}

impl Star {
    /// A star region with base radius `r0` (scaled lattice units) and lobe amplitude `a` in [0, 1).
    pub fn new(
        axes: Vec<ErrorAxis>,
        base_radius: f64,
        amplitude: f64,
    ) -> Result<Self, SubtaskError> {
        check_dims(axes.len())?;
        if !(base_radius.is_finite() && base_radius > 0.0 && (0.0..1.0).contains(&amplitude)) {
            return Err(SubtaskError::InvalidParameters(
                "base radius must be finite and positive, amplitude in [0, 1)".into(),
            ));
        }
        Ok(Star {
            name: format!("star-{}d", axes.len()),
            outputs: mirrored_outputs(&axes),
            axes,
            base_radius,
            amplitude,
        })
    }

    /// The standard test star: unitless axes, r0 = 1.5, a = 0.4.
    pub fn standard(dims: usize) -> Result<Self, SubtaskError> {
        check_dims(dims)?;
        Star::new(unit_axes(dims), 1.5, 0.4)
    }
}

impl Subtask for Star {
    crate::subtask::named_axes!();
    fn parameters(&self) -> serde_json::Value {
        json!({
            "kind": "star",
            "base_radius_lattice_units": self.base_radius,
            "amplitude": self.amplitude,
        })
    }
    fn simulate(&self, error: &[f64]) -> Result<Outcome, SubtaskError> {
        check_error(&self.axes, error)?;
        let k = self.axes.len();
        let (s, r) = scaled(&self.axes, error);
        let inside = if r == 0.0 {
            true
        } else {
            let mut u = [0.0; MAX_DIMS];
            for i in 0..k {
                u[i] = s[i] / r;
            }
            r <= self.boundary_radius(&u[..k])
        };
        // A smooth nonlinear e_y: sin of the own coordinate plus a quadratic coupling.
        let output = (0..k)
            .map(|i| self.axes[i].to_physical(s[i].sin() + 0.25 * s[(i + 1) % k].powi(2)))
            .collect();
        let flags = if inside {
            StatusFlags::SUCCESS
        } else {
            StatusFlags::default()
        };
        Ok(Outcome { flags, output })
    }
}

impl GroundTruth for Star {
    fn boundary_radius(&self, u: &[f64]) -> f64 {
        self.base_radius * (1.0 + self.amplitude * lobes(u))
    }
}

/// A convex polytope success region that the lattice represents *exactly*: the hull of the
/// lattice's own directions (its cells) scaled by `gauge_radius`, i.e. success iff the gauge
/// `R(s) = sum_k w_k(s)` of the scaled error is at most `gauge_radius`.
///
/// Why: every other region differs from its lattice representation by a discretisation bias,
/// which hides small errors in prediction or integration. With `gauge_radius = (i + 1/2) eps` the
/// thresholded interpolated verdict of a database built on the same lattice and step equals this
/// region exactly (every corner ray changes verdict between steps i and i+1, and the interpolant
/// is linear in R), so a probability integrated through the database must agree with a plain
/// Monte Carlo run on this subtask to within their standard errors.
#[derive(Debug)]
pub struct Polytope {
    name: String,
    axes: Vec<ErrorAxis>,
    outputs: Vec<OutputAxis>,
    cells: crate::cells::Cells,
    gauge_radius: f64,
}

impl Polytope {
    /// The hull of `set` (triangulated as a database build does it) scaled by `gauge_radius`
    /// (scaled lattice units), with unitless axes.
    pub fn new(
        set: &crate::lattice::DirectionSet,
        gauge_radius: f64,
    ) -> Result<Self, SubtaskError> {
        check_dims(set.dims())?;
        if !(gauge_radius.is_finite() && gauge_radius > 0.0) {
            return Err(SubtaskError::InvalidParameters(
                "the gauge radius must be finite and positive".into(),
            ));
        }
        let cells = crate::cells::Cells::build(set)
            .map_err(|e| SubtaskError::InvalidParameters(e.to_string()))?;
        let axes = unit_axes(set.dims());
        Ok(Polytope {
            name: format!("polytope-{}d", set.dims()),
            outputs: mirrored_outputs(&axes),
            axes,
            cells,
            gauge_radius,
        })
    }

    /// The gauge `R(s)` of a scaled error: 1 on the hull's surface, homogeneous of degree 1.
    pub fn gauge(&self, scaled: &[f64]) -> f64 {
        let r = scaled.iter().map(|x| x * x).sum::<f64>().sqrt();
        if r == 0.0 {
            return 0.0;
        }
        let view = self.cells.as_ref();
        match view.locate(scaled) {
            Ok(location) => view.raw_weight_sum(location.cell as usize, scaled),
            Err(_) => f64::INFINITY,
        }
    }
}

impl Subtask for Polytope {
    crate::subtask::named_axes!();
    fn parameters(&self) -> serde_json::Value {
        json!({ "kind": "polytope", "gauge_radius_lattice_units": self.gauge_radius })
    }
    fn simulate(&self, error: &[f64]) -> Result<Outcome, SubtaskError> {
        check_error(&self.axes, error)?;
        let k = self.axes.len();
        let (s, _) = scaled(&self.axes, error);
        let flags = if self.gauge(&s[..k]) <= self.gauge_radius {
            StatusFlags::SUCCESS
        } else {
            StatusFlags::default()
        };
        let output = (0..k)
            .map(|i| self.axes[i].to_physical(0.5 * s[i]))
            .collect();
        Ok(Outcome { flags, output })
    }
}

impl GroundTruth for Polytope {
    fn boundary_radius(&self, u: &[f64]) -> f64 {
        self.gauge_radius / self.gauge(u)
    }
}

/// A success region that is not star-shaped: the ball `|s| <= radius` (scaled units) minus the
/// ball of radius `hole_radius` around `hole_centre`. Rays through the hole fail inside it and
/// succeed again behind it. Output error: half the error (linear).
#[derive(Debug, Clone)]
pub struct Holed {
    name: String,
    axes: Vec<ErrorAxis>,
    outputs: Vec<OutputAxis>,
    radius: f64,
    hole_centre: Vec<f64>,
    hole_radius: f64,
}

impl Holed {
    /// A ball of `radius` with a hole of `hole_radius` at `hole_centre` (scaled lattice units;
    /// the hole must not contain the origin).
    pub fn new(
        axes: Vec<ErrorAxis>,
        radius: f64,
        hole_centre: Vec<f64>,
        hole_radius: f64,
    ) -> Result<Self, SubtaskError> {
        check_dims(axes.len())?;
        let distance = hole_centre.iter().map(|x| x * x).sum::<f64>().sqrt();
        if hole_centre.len() != axes.len()
            || !(radius.is_finite() && radius > 0.0 && hole_radius > 0.0)
            || distance.is_nan()
            || distance <= hole_radius
        {
            return Err(SubtaskError::InvalidParameters(
                "a positive radius, and a hole (one centre coordinate per axis) that leaves the                  origin out"
                    .into(),
            ));
        }
        Ok(Holed {
            name: format!("holed-{}d", axes.len()),
            outputs: mirrored_outputs(&axes),
            axes,
            radius,
            hole_centre,
            hole_radius,
        })
    }

    /// The standard test region: unitless axes, a ball of radius 1.5 with a hole of radius 0.35
    /// centred 0.8 out along the first axis (rays within about 26 degrees of it cross the hole).
    pub fn standard(dims: usize) -> Result<Self, SubtaskError> {
        check_dims(dims)?;
        let mut centre = vec![0.0; dims];
        centre[0] = 0.8;
        Holed::new(unit_axes(dims), 1.5, centre, 0.35)
    }

    /// Whether the scaled error `s` lies in the success region.
    pub fn inside(&self, s: &[f64]) -> bool {
        let r2: f64 = s.iter().map(|x| x * x).sum();
        let h2: f64 = s
            .iter()
            .zip(&self.hole_centre)
            .map(|(x, c)| (x - c).powi(2))
            .sum();
        r2 <= self.radius * self.radius && h2 > self.hole_radius * self.hole_radius
    }
}

impl Subtask for Holed {
    crate::subtask::named_axes!();
    fn parameters(&self) -> serde_json::Value {
        json!({
            "kind": "holed",
            "radius_lattice_units": self.radius,
            "hole_centre_lattice_units": self.hole_centre,
            "hole_radius_lattice_units": self.hole_radius,
        })
    }
    fn simulate(&self, error: &[f64]) -> Result<Outcome, SubtaskError> {
        check_error(&self.axes, error)?;
        let k = self.axes.len();
        let (s, _) = scaled(&self.axes, error);
        let output = (0..k)
            .map(|i| self.axes[i].to_physical(0.5 * s[i]))
            .collect();
        let flags = if self.inside(&s[..k]) {
            StatusFlags::SUCCESS
        } else {
            StatusFlags::default()
        };
        Ok(Outcome { flags, output })
    }
}

/// Wraps a subtask and spends `cost` of wall time in every simulation.
///
/// Why: analytic subtasks answer in nanoseconds, a physics engine in milliseconds. With this
/// wrapper the build pipeline (progress bar, checkpoint and resume, background refinement) can be
/// exercised and demonstrated against exact ground truth at a physics engine's pace. The cost
/// changes no outcome, so it is not part of the recorded parameters: a database built with it is
/// identical to one built without.
#[derive(Debug, Clone)]
pub struct Costly<T> {
    inner: T,
    cost: std::time::Duration,
}

impl<T: Subtask> Costly<T> {
    /// `inner`, taking at least `cost` per simulation.
    pub fn new(inner: T, cost: std::time::Duration) -> Self {
        Costly { inner, cost }
    }
}

impl<T: Subtask> Subtask for Costly<T> {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn error_axes(&self) -> &[ErrorAxis] {
        self.inner.error_axes()
    }
    fn output_axes(&self) -> &[OutputAxis] {
        self.inner.output_axes()
    }
    fn parameters(&self) -> serde_json::Value {
        self.inner.parameters()
    }
    fn simulator(&self) -> serde_json::Value {
        self.inner.simulator()
    }
    fn simulate(&self, error: &[f64]) -> Result<Outcome, SubtaskError> {
        std::thread::sleep(self.cost);
        self.inner.simulate(error)
    }
}
