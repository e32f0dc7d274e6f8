//! A database as the daemon (or a local client) serves it: the file opened with every check,
//! the smooth model of its recorded criterion fitted once, and the caches of users' criteria.

use std::sync::Arc;

use crate::criterion::{Criterion, CriterionCache};
use crate::db::Database;
use crate::predict::{Predictor, Verdict};
use crate::smooth::SmoothBoundary;

/// A database as currently served, with its criterion cache.
pub struct Loaded {
    /// The database.
    pub db: Database,
    /// Success tables of the criteria asked for.
    pub criteria: CriterionCache,
    /// The smooth boundary model of the recorded criterion, fitted when the database is loaded
    /// (about 0.1 s in 6D/1004, seconds for a refined lattice of several thousand directions),
    /// so that no prediction asking for the smooth verdict waits for it. `None` if it cannot be
    /// fitted.
    smooth: Option<SmoothBoundary>,
    /// The smooth models of user criteria (at most [`SMOOTH_MODELS`]), so a repeated request
    /// does not refit.
    pub(super) smooth_by_criterion: CriterionCache<SmoothBoundary>,
}

/// User criteria whose smooth models a served database keeps (each N x N doubles while it is
/// fitted, N doubles kept).
const SMOOTH_MODELS: usize = 16;

impl Loaded {
    /// A database with an empty cache (at most 64 criteria).
    pub fn new(db: Database) -> Loaded {
        let smooth = Predictor::new(&db).fit_smooth().ok();
        Loaded {
            db,
            criteria: CriterionCache::new(64),
            smooth,
            smooth_by_criterion: CriterionCache::new(SMOOTH_MODELS),
        }
    }

    /// The smooth model of a user criterion's predictor, fitted on first use.
    pub(super) fn smooth_for(
        &self,
        criterion: &Criterion,
        predictor: &Predictor<'_>,
    ) -> Option<Arc<SmoothBoundary>> {
        self.smooth_by_criterion
            .get_or_compute(criterion, || predictor.fit_smooth())
            .ok()
    }

    /// The recorded criterion's smooth model (`None` if it cannot be fitted: integration then
    /// reports the error).
    pub(super) fn smooth(&self) -> Option<&SmoothBoundary> {
        self.smooth.as_ref()
    }

    /// A predictor of the recorded criterion for `verdict`: with the smooth model attached
    /// when `verdict` is the smooth one (`None` if that model could not be fitted).
    pub fn predictor_for(&self, verdict: Verdict) -> Option<Predictor<'_>> {
        let base = Predictor::new(&self.db);
        match verdict {
            Verdict::Smooth => self.smooth().map(|model| base.with_smooth(model)),
            _ => Some(base),
        }
    }
}
