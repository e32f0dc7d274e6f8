//! Readings kept to measure the rules the verdicts rest on (docs/validation.md compares them),
//! apart from the production path: a prediction never branches on them.

use super::holes::CellRays;
use super::{PredictError, Predictor};

impl Predictor<'_> {
    /// The unbiased boundary verdict with the corners read at `r sum(w)^exponent` instead of
    /// `r` (exponent 0 is [`super::Verdict::Boundary`]; 1/2 is the cautious verdict's reading,
    /// 1 reads them at the hull's facets like the interpolated verdict). False beyond D.
    pub fn boundary_at_corner_exponent(
        &self,
        error: &[f64],
        exponent: f64,
    ) -> Result<bool, PredictError> {
        let (s, r) = self.scale(error)?;
        if r == 0.0 {
            return Ok(self.origin_success);
        }
        if r > self.schedule.outermost() {
            return Ok(false);
        }
        let location = self.locate(&s[..self.cells.dims], None);
        let weight_sum = location.weight_sum / r;
        let stretch = if exponent == 0.0 {
            1.0
        } else {
            weight_sum.powf(exponent)
        };
        let sums = self.corner_sums(&location, r, weight_sum);
        let gathered = if sums.simple {
            None
        } else {
            CellRays::gather(self, &location)
        };
        Ok(self
            .boundary_at(&location, r, stretch, &sums, gathered.as_ref())
            .0)
    }

    /// `e_y` read on the corner rays at the error's own radius `r` instead of the corner radius
    /// `R = r sum(w)` (what the paper's wording suggests). NaN beyond D.
    pub fn e_y_at_own_radius(&self, error: &[f64]) -> Result<Vec<f64>, PredictError> {
        let mut e_y = vec![0.0; self.output_dims];
        let (s, r) = self.scale(error)?;
        if r == 0.0 {
            self.at_origin(&mut e_y);
        } else if r > self.schedule.outermost() {
            e_y.fill(f64::NAN);
        } else {
            let location = self.locate(&s[..self.cells.dims], None);
            self.read_corners(&location, r, false, Some(&mut e_y));
        }
        Ok(e_y)
    }
}
