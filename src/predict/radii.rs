//! The verdicts along a ray from the origin in closed form: where a cell's corners each have at
//! most one boundary and the origin succeeds, every verdict but the interpolated one holds from
//! the origin up to a radius of its own and nowhere beyond, and that radius follows from the
//! corners' boundaries without evaluating the ray anywhere. The directional estimator of a
//! centred density integrates each of its rays from these radii instead of marching it.

use super::Predictor;
use crate::lattice::MAX_DIMS;

/// How far along a ray from the origin each verdict holds (scaled lattice units): success at
/// every radius `r <= ` its figure and up to the sampled region's edge, never beyond. A figure
/// past [`Self::outermost`] means the verdict holds to the edge.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerdictRadii {
    /// [`super::Verdict::Cautious`].
    pub cautious: f64,
    /// [`super::Verdict::Boundary`].
    pub boundary: f64,
    /// [`super::Verdict::Conservative`].
    pub conservative: f64,
    /// [`super::Verdict::Optimistic`] (infinite where a corner of positive weight never fails).
    pub optimistic: f64,
    /// [`super::Verdict::Smooth`], with the model attached (`None` without).
    pub smooth: Option<f64>,
    /// The outermost sampled radius: beyond it every answer is unknown.
    pub outermost: f64,
}

impl Predictor<'_> {
    /// Where each verdict stops holding along the ray from the origin through the scaled
    /// direction `u` (any non-zero length; see [`VerdictRadii`]), computed as
    /// [`Self::verdicts`] judges, for a cell whose corners have at most one boundary each and a
    /// database whose origin succeeds. `None` elsewhere (a cell with holes, a failing origin, a
    /// direction that is not finite), where a ray has to be evaluated point by point.
    pub fn verdict_radii(&self, u: &[f64]) -> Option<VerdictRadii> {
        let k = self.cells.dims;
        if u.len() != k || !self.origin_success || u.iter().any(|x| !x.is_finite()) {
            return None;
        }
        let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !(norm > 0.0 && norm.is_finite()) {
            return None;
        }
        let mut unit = [0.0; MAX_DIMS];
        for (o, x) in unit[..k].iter_mut().zip(u) {
            *o = x / norm;
        }
        let location = self.locate(&unit[..k], None);
        // As in `judge`: the weights of the unit direction sum to `sigma`.
        let sigma = location.weight_sum;
        let sums = self.corner_sums(&location, 1.0, sigma);
        if !sums.simple {
            return None;
        }
        let mut optimistic = 0.0f64;
        for j in 0..k {
            if location.weights[j] * sigma > 0.0 {
                let ray = self.rays.ray(location.corners[j] as usize);
                // A ray with one boundary succeeds up to the far end of its bracket; one
                // without succeeds everywhere.
                optimistic = optimistic.max(ray.first().map_or(f64::INFINITY, |b| b.outer));
            }
        }
        let boundary = 1.0 / sums.inverse_boundary;
        let conservative = 1.0 / sums.inverse_conservative;
        let smooth = self.smooth.map(|model| {
            let s = model.radius(&self.smooth_direction(&location)[..k]);
            conservative.max(optimistic.min(s))
        });
        Some(VerdictRadii {
            cautious: boundary / sigma.sqrt(),
            boundary,
            conservative,
            optimistic,
            smooth,
            outermost: self.schedule.outermost(),
        })
    }
}
