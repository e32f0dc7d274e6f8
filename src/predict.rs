//! Prediction: the interpolated output error and success of any input error, the paper's
//! conservative polyhedral verdict, and the signed margin to the estimated boundary.
//!
//! For `e_x` with scaled radius `r` and direction `u`, located in the cell with corners `c_k`
//! and unnormalised weights `w = A^-1 u`:
//! - The point `x = r u = sum_k lambda_k (R c_k)` with `lambda = w / sum(w)` and
//!   `R = r sum(w)`: `x` is the barycentric combination of the corner rays' points at radius
//!   `R` (not `r`: the facet through the unit corners passes inside the sphere). Each ray is
//!   interpolated linearly between the radial samples bracketing `R` (the origin sample is shared
//!   by every ray) and the K corner values are combined with `lambda`. This reproduces `e_y`
//!   exactly wherever it is linear within the cell and along the rays.
//! - The sampled region is the polytope with corners `D c_k`; a point beyond it (`R > D`, which
//!   includes every `r > D`) is [`Status::Unknown`], never a guess.
//! - Conservative verdict (paper section 6): with `d_k` the success radius of ray k, `e_x` is
//!   inside iff `r sum_k (w_k / d_k) <= 1`; the boundary radius along `u` is
//!   `r*(u) = 1 / sum_k (w_k / d_k)` and `r*(u) - r` is the signed margin (positive inside).
//!
//! The prediction path does not allocate: the output error is written into a caller's buffer.

use crate::cells::{CellsError, CellsRef};
use crate::criterion::SuccessTable;
use crate::db::{Contents, Database};
use crate::lattice::MAX_DIMS;
use crate::subtask::StatusFlags;

/// Whether a prediction could be made.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Inside the sampled region: every field is meaningful.
    Ok,
    /// Beyond the sampled region (radius beyond D along this direction's cell): only
    /// `radius_lattice_units`, the conservative verdict (false) and the boundary are filled in.
    Unknown,
}

/// The answer for one input error. Lengths in scaled lattice units (the database's unit scales
/// convert them); the output error itself is in the subtask's physical units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prediction {
    /// Ok or unknown.
    pub status: Status,
    /// Interpolated success indicator in [0, 1].
    pub success_interpolated: f64,
    /// `success_interpolated >= 0.5`.
    pub success: bool,
    /// The paper's conservative polyhedral verdict.
    pub success_conservative: bool,
    /// Scaled radius `r` of the input error.
    pub radius_lattice_units: f64,
    /// Estimated (conservative) boundary radius `r*(u)` along the input's direction.
    pub boundary_radius_lattice_units: f64,
    /// `r*(u) - r`: positive inside the conservative region, negative outside.
    pub margin_lattice_units: f64,
    /// The cell the direction fell in.
    pub cell: u32,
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
    /// A success table built for another database.
    #[error("success table does not belong to this database ({samples} samples, {directions} directions expected)")]
    TableMismatch {
        /// Samples of the database.
        samples: usize,
        /// Directions of the database.
        directions: usize,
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
    flags: &'a [u32],
    outputs: &'a [f64],
    radii: &'a [f64],
    output_dims: usize,
    steps: usize,
    epsilon: f64,
    max_radius: f64,
}

impl<'a> Predictor<'a> {
    /// A predictor over a mapped database.
    pub fn new(db: &'a Database) -> Self {
        Predictor::from_parts(
            db.cells(),
            db.scales(),
            db.flags(),
            db.outputs(),
            db.radii(),
            db.output_dims(),
            db.radial_steps(),
            db.epsilon(),
            db.max_radius(),
        )
    }

    /// A predictor over contents not yet written (a build's result, a refinement's previous
    /// generation, whose interpolation estimates the outputs of unsimulated samples).
    pub fn from_contents(contents: &'a Contents, scales: &'a [f64]) -> Self {
        Predictor::from_parts(
            contents.cells.as_ref(),
            scales,
            &contents.flags,
            &contents.outputs,
            &contents.radii,
            contents.metadata.output_axes.len(),
            contents.radial_steps as usize,
            contents.metadata.epsilon,
            contents.metadata.max_radius,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn from_parts(
        cells: CellsRef<'a>,
        scales: &'a [f64],
        flags: &'a [u32],
        outputs: &'a [f64],
        radii: &'a [f64],
        output_dims: usize,
        steps: usize,
        epsilon: f64,
        max_radius: f64,
    ) -> Self {
        Predictor {
            cells,
            scales,
            flags,
            outputs,
            radii,
            output_dims,
            steps,
            epsilon,
            max_radius,
        }
    }

    /// The same database judged by a user's success criterion instead of the recorded one:
    /// the success indicator, the conservative verdict and the margins all use `table`
    /// (built by [`SuccessTable::evaluate`] for this database).
    pub fn with_criterion(&self, table: &'a SuccessTable) -> Result<Predictor<'a>, PredictError> {
        if table.flags.len() != self.flags.len() || table.radii.len() != self.radii.len() {
            return Err(PredictError::TableMismatch {
                samples: self.flags.len(),
                directions: self.radii.len(),
            });
        }
        Ok(Predictor::from_parts(
            self.cells,
            self.scales,
            &table.flags,
            self.outputs,
            &table.radii,
            self.output_dims,
            self.steps,
            self.epsilon,
            self.max_radius,
        ))
    }

    /// Unit scales (physical per lattice unit), one per error coordinate.
    pub fn scales(&self) -> &'a [f64] {
        self.scales
    }

    /// Radial step epsilon (scaled lattice units).
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// Maximal sampled radius D (scaled lattice units).
    pub fn max_radius(&self) -> f64 {
        self.max_radius
    }

    /// Error dimension K.
    pub fn dims(&self) -> usize {
        self.cells.dims
    }

    /// Output dimension M.
    pub fn output_dims(&self) -> usize {
        self.output_dims
    }

    /// Predicts for `error` (physical units), writing the interpolated `e_y` into `e_y` (length
    /// M; NaN when the status is unknown). Does not allocate.
    pub fn predict_into(&self, error: &[f64], e_y: &mut [f64]) -> Result<Prediction, PredictError> {
        let k = self.cells.dims;
        let m = self.output_dims;
        if error.len() != k {
            return Err(PredictError::WrongDims {
                expected: k,
                got: error.len(),
            });
        }
        if e_y.len() != m {
            return Err(PredictError::WrongOutputDims {
                expected: m,
                got: e_y.len(),
            });
        }
        let mut s = [0.0f64; MAX_DIMS];
        let mut r2 = 0.0;
        for i in 0..k {
            if !error[i].is_finite() {
                return Err(PredictError::NonFinite { index: i });
            }
            s[i] = error[i] / self.scales[i];
            r2 += s[i] * s[i];
        }
        let r = r2.sqrt();
        if r == 0.0 {
            e_y.copy_from_slice(&self.outputs[..m]);
            let ok = StatusFlags(self.flags[0]).contains(StatusFlags::SUCCESS);
            let indicator = if ok { 1.0 } else { 0.0 };
            // No direction: the boundary is the closest one of any direction (a scan, but only
            // for the exact origin, so constructing a predictor stays O(1)).
            let min_radius = self.radii.iter().copied().fold(f64::INFINITY, f64::min);
            return Ok(Prediction {
                status: Status::Ok,
                success_interpolated: indicator,
                success: ok,
                success_conservative: ok && min_radius > 0.0,
                radius_lattice_units: 0.0,
                boundary_radius_lattice_units: min_radius,
                margin_lattice_units: min_radius,
                cell: 0,
            });
        }
        let location = self.cells.locate(&s[..k])?;
        // `s` is not normalised: its raw weights are r times those of the unit direction.
        let mut weight_sum = 0.0;
        let mut inverse_boundary = 0.0;
        for j in 0..k {
            let w = location.raw_weights[j] / r;
            weight_sum += w;
            if w > 0.0 {
                // A corner with d_k = 0 makes the boundary 0 (inverse infinite), as it should.
                inverse_boundary += w / self.radii[location.corners[j] as usize];
            }
        }
        let boundary = 1.0 / inverse_boundary;
        let conservative = r * inverse_boundary <= 1.0;
        let corner_radius = r * weight_sum;
        let mut prediction = Prediction {
            status: Status::Ok,
            success_interpolated: f64::NAN,
            success: false,
            success_conservative: conservative,
            radius_lattice_units: r,
            boundary_radius_lattice_units: boundary,
            margin_lattice_units: boundary - r,
            cell: location.cell,
        };
        if corner_radius > self.max_radius * (1.0 + 1e-12) {
            prediction.status = Status::Unknown;
            prediction.success_conservative = false;
            e_y.fill(f64::NAN);
            return Ok(prediction);
        }
        // Bracketing radial steps at radius R on every corner ray.
        let position = corner_radius / self.epsilon;
        let mut lower = position.floor() as usize;
        let mut t = position - lower as f64;
        if lower >= self.steps {
            lower = self.steps - 1;
            t = 1.0;
        }
        e_y.fill(0.0);
        let mut indicator = 0.0;
        for j in 0..k {
            let lambda = location.weights[j];
            let direction = location.corners[j] as usize;
            for (step, factor) in [(lower, 1.0 - t), (lower + 1, t)] {
                let weight = lambda * factor;
                if weight == 0.0 {
                    continue;
                }
                let sample = if step == 0 {
                    0
                } else {
                    1 + direction * self.steps + step - 1
                };
                if StatusFlags(self.flags[sample]).contains(StatusFlags::SUCCESS) {
                    indicator += weight;
                }
                let y = &self.outputs[sample * m..(sample + 1) * m];
                for (out, v) in e_y.iter_mut().zip(y) {
                    *out += weight * v;
                }
            }
        }
        prediction.success_interpolated = indicator.clamp(0.0, 1.0);
        prediction.success = prediction.success_interpolated >= 0.5;
        Ok(prediction)
    }

    /// [`Self::predict_into`] with a freshly allocated output vector, for convenience.
    pub fn predict(&self, error: &[f64]) -> Result<(Prediction, Vec<f64>), PredictError> {
        let mut e_y = vec![0.0; self.output_dims];
        let p = self.predict_into(error, &mut e_y)?;
        Ok((p, e_y))
    }
}
