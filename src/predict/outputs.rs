//! Reading the corners' samples at a radius: the interpolated success indicator and the output
//! error `e_y`, in one pass over the samples bracketing it on each corner's ray.

use super::Predictor;
use crate::cells::Location;
use crate::subtask::StatusFlags;

impl Predictor<'_> {
    /// Calls `each(sample, weight)` for the samples of the corners' rays bracketing `radius`,
    /// each weighted by its corner's barycentric weight times the linear factor along the ray,
    /// in corner order, the lower step first; terms of weight zero left out.
    #[inline(always)]
    pub(super) fn each_corner_sample(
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
    pub(super) fn succeeds(&self, index: usize) -> bool {
        StatusFlags::succeeded(self.flags[index])
    }

    /// Reads the samples of the corners' rays bracketing `radius` once
    /// ([`Self::each_corner_sample`]): returns the corners' success indicators
    /// interpolated there if `indicator` (else 0), and writes `e_y` interpolated there into
    /// `e_y` if given (see the module documentation). The prediction's indicator and outputs
    /// are usually read at the same radius, and one pass reads each sample's flags and outputs
    /// together (a pass for each, with the samples kept on the stack between them, costs some
    /// 200 instructions more per 6D prediction).
    #[inline]
    pub(super) fn read_corners(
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
    pub(super) fn bracket(&self, radius: f64) -> (usize, f64) {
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
