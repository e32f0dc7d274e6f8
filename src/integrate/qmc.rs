//! The quasi-Monte Carlo estimator (scrambled Sobol points mapped through the density, judged
//! a group at a time) and the plain mean over an empirical set.

use rayon::prelude::*;

use super::sobol::{replicate_layout, replicate_seed, SobolSequence};
use super::tally::{judge, summarise, State, Tally};
use super::{Estimator, Integral, IntegrateError, IntegrationParams, Verdict, CHUNK};
use crate::cells::GROUP;
use crate::lattice::MAX_DIMS;
use crate::predict::{PredictError, Predictor, Verdicts};

pub(super) fn qmc<F>(
    predictor: &Predictor<'_>,
    params: &IntegrationParams,
    map: F,
) -> Result<Integral, IntegrateError>
where
    F: Fn(&[f64], &mut [f64]) + Sync,
{
    let k = predictor.dims();
    let (replicates, per) = replicate_layout(params.samples);
    let chunks = per.div_ceil(CHUNK);
    let counts: Vec<(usize, Tally)> = (0..replicates * chunks)
        .into_par_iter()
        .map(|task| {
            let (r, c) = (task / chunks, task % chunks);
            let sequence = SobolSequence::new(replicate_seed(params.seed, r));
            let mut u = [0.0; MAX_DIMS];
            // The chunk's points in Sobol order, judged a group at a time with their cell
            // searches interleaved. (Sorting them by direction, so that each search starts from
            // the previous point's cell, costs more than it saves now that each group's
            // searches start from the guide: 8 % more instructions, as many cache misses.)
            let range = c * CHUNK..((c + 1) * CHUNK).min(per);
            let mut tally = Tally::default();
            let mut group = [[0.0f64; MAX_DIMS]; GROUP];
            let mut answers: [Result<(Verdicts, u32), PredictError>; GROUP] =
                std::array::from_fn(|_| Err(PredictError::NonFinite { index: 0 }));
            let end = range.end;
            for first in range.step_by(GROUP) {
                let n = GROUP.min(end - first);
                for (q, point) in group[..n].iter_mut().enumerate() {
                    sequence.point(first + q, &mut u[..k]);
                    map(&u[..k], &mut point[..k]);
                }
                predictor.verdicts_group(&group[..n], &mut answers[..n]);
                for answer in &answers[..n] {
                    let (v, _) = answer.clone()?;
                    tally.add(State::of(&v, params.verdict), 1.0);
                }
            }
            Ok((r, tally))
        })
        .collect::<Result<_, PredictError>>()?;
    let mut tallies = vec![Tally::default(); replicates];
    for (r, t) in counts {
        tallies[r] = tallies[r].plus(t.scaled(1.0 / per as f64));
    }
    Ok(summarise(
        &tallies,
        replicates * per,
        replicates * per,
        Estimator::QuasiMonteCarlo,
    ))
}

pub(super) fn empirical(
    predictor: &Predictor<'_>,
    dims: usize,
    samples: &[f64],
    verdict: Verdict,
) -> Result<Integral, IntegrateError> {
    let rows = samples.len() / dims;
    let tally = samples
        .par_chunks(dims * CHUNK)
        .map(|chunk| {
            let mut t = Tally::default();
            for x in chunk.chunks_exact(dims) {
                t.add(judge(predictor, x, verdict, None)?.0, 1.0);
            }
            Ok(t)
        })
        .try_reduce(Tally::default, |a, b| Ok(a.plus(b)))
        .map_err(IntegrateError::Predict)?
        .divided(rows as f64);
    let p = tally.success;
    let mut integral = summarise(&[tally], rows, rows, Estimator::QuasiMonteCarlo);
    // The binomial standard error of the set as a sample of the true density.
    integral.standard_error = (p * (1.0 - p) / rows as f64).sqrt();
    Ok(integral)
}
