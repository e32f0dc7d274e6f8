//! Groups of [`GROUP`] errors judged together, their cell searches interleaved so that their
//! memory waits overlap, and batches of any size made of such groups.

use super::{PredictError, Prediction, Predictor, Verdicts};
use crate::cells::{CellsError, Location, GROUP};
use crate::lattice::MAX_DIMS;

impl Predictor<'_> {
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
}

/// Up to [`GROUP`] rows scaled and located together ([`Predictor::locate_rows`]).
struct LocatedRows {
    radii: [f64; GROUP],
    valid: [bool; GROUP],
    located: [Result<Location, CellsError>; GROUP],
}
