//! The verdicts of a located error: the conservative polytope, the optimistic bracket, the
//! boundary radius interpolated over the corners (read at `r` and, cautious, at
//! `r sqrt(sum w)`), and the smooth model's radius.

use super::holes::CellRays;
use super::{Prediction, Predictor, Status};
use crate::cells::Location;
use crate::lattice::MAX_DIMS;
use crate::radial::{success_radius, Boundary};

/// What the corners of a located cell say at radius `r` before any boundary is read.
#[derive(Debug, Clone, Copy)]
pub(super) struct CornerSums {
    /// `sum_k w_k / d_k` over the corners of positive weight: the conservative verdict is
    /// `r * inverse_conservative <= 1`.
    pub(super) inverse_conservative: f64,
    /// `sum_k lambda_k / b_k`: the inverse of the interpolated boundary radius, meaningful when
    /// `simple`.
    pub(super) inverse_boundary: f64,
    /// Every corner's ray has at most one boundary and the origin succeeds: the boundary
    /// radius is then the harmonic interpolation, in closed form.
    pub(super) simple: bool,
    /// Some corner of positive weight succeeds at `r` with its brackets at their far ends.
    pub(super) optimistic: bool,
}

impl Predictor<'_> {
    /// Every verdict and margin at radius `r` in the located cell but the interpolated one
    /// (read from the samples by [`Self::read_corners`]); also returns the corner radius
    /// `R = r sum(w)` at which the outputs are read.
    #[inline]
    pub(super) fn judge(&self, location: &Location, r: f64) -> (Prediction, f64) {
        // `location` is of the scaled error, whose raw weights are r times those of `u`.
        // Divisions are few and independent of each other: they dominate this function.
        let weight_sum = location.weight_sum / r;
        let corner_radius = location.weight_sum;
        let sums = self.corner_sums(location, r, weight_sum);
        // Both readings of a cell with holes walk the same corners' boundaries: gather them once.
        let gathered = if sums.simple {
            None
        } else {
            CellRays::gather(self, location)
        };
        let gathered = gathered.as_ref();
        // The unbiased boundary reads the corners at r, the cautious one at r sqrt(sum(w)).
        let (unbiased, unbiased_boundary) = self.boundary_at(location, r, 1.0, &sums, gathered);
        let (success, boundary) = self.boundary_at(location, r, weight_sum.sqrt(), &sums, gathered);
        let conservative = r * sums.inverse_conservative <= 1.0;
        let smooth = self.smooth_verdict(location, r, conservative, &sums, unbiased);
        let signed = |ok: bool, b: f64| if ok { (b - r).abs() } else { -(b - r).abs() };
        let mut p = Prediction {
            status: Status::Ok,
            success,
            success_boundary: unbiased,
            success_conservative: conservative,
            success_optimistic: sums.optimistic,
            success_smooth: smooth,
            success_interpolated: f64::NAN,
            radius_lattice_units: r,
            boundary_radius_lattice_units: boundary,
            margin_lattice_units: signed(success, boundary),
            unbiased_boundary_radius_lattice_units: unbiased_boundary,
            conservative_boundary_radius_lattice_units: 1.0 / sums.inverse_conservative,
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
        }
        (p, corner_radius)
    }

    /// The radius along the unit direction `u` (scaled units) where the boundary verdict first
    /// changes going out from the origin: the corners' boundary radii interpolated in closed
    /// form on a simple cell, the first crossing of the signed distances elsewhere; D where it
    /// never changes (or `u` cannot be located). Where refinement starts a new direction's
    /// boundary search.
    pub fn boundary_radius_along(&self, u: &[f64]) -> f64 {
        let d = self.max_radius();
        let Ok(location) = self.cells.locate(u) else {
            return d;
        };
        // Just off the origin, so that the nearest change is the first one outwards.
        let r = 1e-9 * d;
        let sums = self.corner_sums(&location, r, location.weight_sum);
        let gathered = if sums.simple {
            None
        } else {
            CellRays::gather(self, &location)
        };
        self.boundary_at(&location, r, 1.0, &sums, gathered.as_ref())
            .1
    }

    /// One pass over the corners: the conservative sum, the harmonic boundary sum, whether the
    /// cell is simple, and the optimistic verdict at `r`. `weight_sum` is `sum(w)` of the unit
    /// direction.
    #[inline]
    pub(super) fn corner_sums(&self, location: &Location, r: f64, weight_sum: f64) -> CornerSums {
        let d = self.max_radius();
        let mut sums = CornerSums {
            inverse_conservative: 0.0,
            inverse_boundary: 0.0,
            simple: true,
            optimistic: false,
        };
        for j in 0..self.cells.dims {
            let ray = self.rays.ray(location.corners[j] as usize);
            let lambda = location.weights[j];
            let w = lambda * weight_sum;
            let d_k = success_radius(self.origin_success, ray, d);
            if w > 0.0 {
                // A corner with d_k = 0 makes the boundary 0 (inverse infinite), as it should.
                sums.inverse_conservative += w / d_k;
                sums.optimistic |= optimistic_at(self.origin_success, ray, r);
            }
            if self.origin_success && ray.len() <= 1 {
                let b = ray.first().map_or(d, Boundary::estimate);
                sums.inverse_boundary += lambda / b;
            } else {
                sums.simple = false;
            }
        }
        sums
    }

    /// The boundary verdict with the corners read at `rho = r stretch`, and the radius along
    /// the direction where it changes nearest to `r` (at most D): in closed form on a simple
    /// cell, else by [`Self::boundary_slow`] (`gathered`: the corners' boundaries on the stack,
    /// when they fit).
    #[inline]
    pub(super) fn boundary_at(
        &self,
        location: &Location,
        r: f64,
        stretch: f64,
        sums: &CornerSums,
        gathered: Option<&CellRays>,
    ) -> (bool, f64) {
        if sums.simple {
            // Dividing by a stretch of 1 is exact, so the unbiased reading is the plain one.
            let b = 1.0 / sums.inverse_boundary / stretch;
            (r <= b, b.min(self.max_radius()))
        } else {
            self.boundary_slow(location, r, stretch, gathered)
        }
    }

    /// The smooth model, within the bracket the representation allows: success where the
    /// conservative verdict holds, failure where no corner can succeed (the optimistic verdict
    /// fails: every corner's ray has failed by `r`), the model's radius between. The limit
    /// keeps a global fit that overshoots near a sharp feature (a wedge, a hole, a jump) from
    /// letting in failures that every simulation around says are failures. Where a corner has
    /// several boundaries (holes, a failing origin) the unbiased boundary's rule. `None`
    /// without the model.
    #[inline]
    fn smooth_verdict(
        &self,
        location: &Location,
        r: f64,
        conservative: bool,
        sums: &CornerSums,
        unbiased: bool,
    ) -> Option<bool> {
        let k = self.cells.dims;
        self.smooth.map(|model| {
            if conservative {
                return true;
            }
            if !sums.simple {
                return unbiased;
            }
            if !sums.optimistic {
                return false;
            }
            r <= model.radius(&self.smooth_direction(location)[..k])
        })
    }

    /// The unit direction the smooth model is read at for a located error: the corners'
    /// directions weighted by the error's weights, normalised.
    #[inline]
    pub(super) fn smooth_direction(&self, location: &Location) -> [f64; MAX_DIMS] {
        let k = self.cells.dims;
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
        u
    }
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
