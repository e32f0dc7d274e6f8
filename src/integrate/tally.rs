//! What the estimators count: each evaluation's state (beyond D, success under the verdict,
//! conservative, optimistic), tallies of probability mass per state, and their summary.

use super::{Estimator, Integral, Verdict};
use crate::predict::{PredictError, Predictor, Verdicts};

/// What one evaluation found, as bits: beyond D, then success under the requested verdict,
/// the conservative and the optimistic verdict.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct State(u8);

impl State {
    pub(super) const BEYOND: u8 = 1;
    const SUCCESS: u8 = 2;
    const CONSERVATIVE: u8 = 4;
    const OPTIMISTIC: u8 = 8;

    pub(super) fn of(v: &Verdicts, verdict: Verdict) -> State {
        let mut bits = 0;
        if v.beyond {
            bits |= State::BEYOND;
        }
        if v.get(verdict) {
            bits |= State::SUCCESS;
        }
        if v.conservative {
            bits |= State::CONSERVATIVE;
        }
        if v.optimistic {
            bits |= State::OPTIMISTIC;
        }
        State(bits)
    }

    /// The state of these four verdicts.
    pub(super) fn from_bits(
        beyond: bool,
        success: bool,
        conservative: bool,
        optimistic: bool,
    ) -> State {
        let bit = |on: bool, bit: u8| if on { bit } else { 0 };
        State(
            bit(beyond, State::BEYOND)
                | bit(success, State::SUCCESS)
                | bit(conservative, State::CONSERVATIVE)
                | bit(optimistic, State::OPTIMISTIC),
        )
    }

    pub(super) fn has(self, bit: u8) -> bool {
        self.0 & bit != 0
    }
}

/// Probability mass (or counts) per outcome: requested verdict, conservative, optimistic,
/// beyond D.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub(super) struct Tally {
    pub(super) success: f64,
    conservative: f64,
    optimistic: f64,
    beyond: f64,
}

impl Tally {
    pub(super) fn add(&mut self, state: State, mass: f64) {
        if state.has(State::SUCCESS) {
            self.success += mass;
        }
        if state.has(State::CONSERVATIVE) {
            self.conservative += mass;
        }
        if state.has(State::OPTIMISTIC) {
            self.optimistic += mass;
        }
        if state.has(State::BEYOND) {
            self.beyond += mass;
        }
    }

    pub(super) fn plus(self, o: Tally) -> Tally {
        Tally {
            success: self.success + o.success,
            conservative: self.conservative + o.conservative,
            optimistic: self.optimistic + o.optimistic,
            beyond: self.beyond + o.beyond,
        }
    }

    /// Counts divided by `n`: the fractions of `n`, exactly as a count over `n` is written.
    pub(super) fn divided(self, n: f64) -> Tally {
        Tally {
            success: self.success / n,
            conservative: self.conservative / n,
            optimistic: self.optimistic / n,
            beyond: self.beyond / n,
        }
    }

    pub(super) fn scaled(self, f: f64) -> Tally {
        Tally {
            success: self.success * f,
            conservative: self.conservative * f,
            optimistic: self.optimistic * f,
            beyond: self.beyond * f,
        }
    }
}

/// The verdicts of `x`, starting the cell search at `hint`; returns the state and the cell.
#[inline]
pub(super) fn judge(
    predictor: &Predictor<'_>,
    x: &[f64],
    verdict: Verdict,
    hint: Option<u32>,
) -> Result<(State, u32), PredictError> {
    let (v, cell) = predictor.verdicts(x, hint)?;
    Ok((State::of(&v, verdict), cell))
}

/// Mean and standard error of per-replicate values.
fn mean_and_error(values: &[f64]) -> (f64, f64) {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    if values.len() < 2 {
        return (mean, f64::NAN);
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, (var / n).sqrt())
}

/// The integral of per-replicate tallies.
pub(super) fn summarise(
    tallies: &[Tally],
    samples: usize,
    evaluations: usize,
    estimator: Estimator,
) -> Integral {
    let mean = |f: fn(&Tally) -> f64| tallies.iter().map(f).sum::<f64>() / tallies.len() as f64;
    let success: Vec<f64> = tallies.iter().map(|t| t.success).collect();
    let (probability, standard_error) = mean_and_error(&success);
    Integral {
        probability,
        standard_error,
        probability_conservative: mean(|t| t.conservative),
        probability_optimistic: mean(|t| t.optimistic),
        mass_beyond: mean(|t| t.beyond),
        samples,
        replicates: tallies.len(),
        evaluations,
        estimator,
    }
}
