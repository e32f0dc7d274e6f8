//! Success criteria `S_Y`: which stored outcomes count as a success for *this* user.
//!
//! The paper's point (section 4) is that executions are stored with their full outcome, so a later
//! user can judge them by their own criterion without simulating again: the downstream subtask may
//! tolerate 2 mm of output error where the original build asked for 1 mm. A [`Criterion`] is
//! evaluated once over every stored sample (status flags plus bounds on `e_y`), which yields a
//! [`SuccessTable`]: one success bit per sample and every ray's success boundaries recomputed
//! for it. A [`Predictor`](crate::predict::Predictor) then uses the table in place of
//! the recorded verdicts (see `Predictor::with_criterion`), so prediction and integration work
//! unchanged. Tables are cached per criterion in a [`CriterionCache`] because a daemon sees the
//! same few criteria over and over.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use serde::{Deserialize, Serialize};

use crate::radial::{RadialSchedule, Rays, SampleLayout};
use crate::subtask::StatusFlags;

/// A user's success criterion over stored outcomes.
///
/// A sample succeeds iff all `required_flags` are set, none of `forbidden_flags` is set, and its
/// output error lies within `bounds`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Criterion {
    /// Status bits every successful sample must carry (default: the subtask's own SUCCESS bit;
    /// 0 judges by the output bounds alone).
    #[serde(default = "default_required")]
    pub required_flags: u32,
    /// Status bits no successful sample may carry (default: SIMULATION_FAILED, whose outputs
    /// mean nothing).
    #[serde(default = "default_forbidden")]
    pub forbidden_flags: u32,
    /// Bounds on `e_y`, in the output axes' physical units.
    #[serde(default)]
    pub bounds: OutputBounds,
}

fn default_required() -> u32 {
    StatusFlags::SUCCESS.0
}

fn default_forbidden() -> u32 {
    StatusFlags::SIMULATION_FAILED.0
}

impl Default for Criterion {
    /// The criterion recorded at build time: the subtask's SUCCESS bit, no bounds.
    fn default() -> Self {
        Criterion {
            required_flags: default_required(),
            forbidden_flags: default_forbidden(),
            bounds: OutputBounds::None,
        }
    }
}

/// Bounds on the output error `e_y`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum OutputBounds {
    /// No bound: flags alone decide.
    #[default]
    None,
    /// `lower_i <= e_y,i <= upper_i` per output coordinate (infinite bounds allowed in the API;
    /// JSON has no infinity, so use a large number there).
    Box {
        /// Lower bound per output coordinate.
        lower: Vec<f64>,
        /// Upper bound per output coordinate.
        upper: Vec<f64>,
    },
    /// `sum_i ((e_y,i - centre_i) / semi_axes_i)^2 <= 1`: an axis-aligned ellipsoid, e.g. a
    /// tolerance on position error magnitude.
    Ellipsoid {
        /// Centre per output coordinate.
        centre: Vec<f64>,
        /// Positive semi-axis per output coordinate.
        semi_axes: Vec<f64>,
    },
}

/// Why a criterion cannot be used with a database.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CriterionError {
    /// A bound vector has the wrong length.
    #[error("criterion {field} has {got} entries, the database has {expected} output coordinates")]
    WrongDims {
        /// Which vector.
        field: &'static str,
        /// M.
        expected: usize,
        /// Given.
        got: usize,
    },
    /// A bound is NaN, a lower bound exceeds its upper bound, or a semi-axis is not positive.
    #[error("criterion {field}[{index}] is invalid: {detail}")]
    BadBound {
        /// Which vector.
        field: &'static str,
        /// Which coordinate.
        index: usize,
        /// What is wrong.
        detail: String,
    },
    /// `required_flags` and `forbidden_flags` share a bit, so nothing could ever succeed.
    #[error("criterion requires and forbids the same status bits ({0:#x})")]
    ContradictoryFlags(u32),
    /// The text is not a criterion.
    #[error("criterion is not valid JSON of the expected shape: {0}")]
    Parse(String),
}

impl Criterion {
    /// Parses the JSON form, e.g.
    /// `{"bounds": {"box": {"lower": [-0.002, -1e9], "upper": [0.002, 1e9]}}}`.
    pub fn from_json(text: &str) -> Result<Criterion, CriterionError> {
        serde_json::from_str(text).map_err(|e| CriterionError::Parse(e.to_string()))
    }

    /// Checks the criterion against an output dimension M.
    pub fn validate(&self, output_dims: usize) -> Result<(), CriterionError> {
        if self.required_flags & self.forbidden_flags != 0 {
            return Err(CriterionError::ContradictoryFlags(
                self.required_flags & self.forbidden_flags,
            ));
        }
        let check_len = |field: &'static str, v: &[f64]| {
            if v.len() == output_dims {
                Ok(())
            } else {
                Err(CriterionError::WrongDims {
                    field,
                    expected: output_dims,
                    got: v.len(),
                })
            }
        };
        let bad = |field: &'static str, index: usize, detail: &str| CriterionError::BadBound {
            field,
            index,
            detail: detail.to_string(),
        };
        match &self.bounds {
            OutputBounds::None => {}
            OutputBounds::Box { lower, upper } => {
                check_len("lower", lower)?;
                check_len("upper", upper)?;
                for (i, (l, u)) in lower.iter().zip(upper).enumerate() {
                    if l.is_nan() || u.is_nan() {
                        return Err(bad("lower/upper", i, "NaN"));
                    }
                    if l > u {
                        return Err(bad("lower", i, &format!("{l} exceeds upper bound {u}")));
                    }
                }
            }
            OutputBounds::Ellipsoid { centre, semi_axes } => {
                check_len("centre", centre)?;
                check_len("semi_axes", semi_axes)?;
                for (i, c) in centre.iter().enumerate() {
                    if !c.is_finite() {
                        return Err(bad("centre", i, "not finite"));
                    }
                }
                for (i, a) in semi_axes.iter().enumerate() {
                    if !(a.is_finite() && *a > 0.0) {
                        return Err(bad(
                            "semi_axes",
                            i,
                            &format!("{a} is not a positive number"),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// Whether one stored sample succeeds under this criterion (assumes [`Self::validate`]).
    pub fn accepts(&self, flags: u32, e_y: &[f64]) -> bool {
        if flags & self.required_flags != self.required_flags || flags & self.forbidden_flags != 0 {
            return false;
        }
        match &self.bounds {
            OutputBounds::None => true,
            OutputBounds::Box { lower, upper } => e_y
                .iter()
                .zip(lower.iter().zip(upper))
                .all(|(y, (l, u))| l <= y && y <= u),
            OutputBounds::Ellipsoid { centre, semi_axes } => {
                let q: f64 = e_y
                    .iter()
                    .zip(centre.iter().zip(semi_axes))
                    .map(|(y, (c, a))| ((y - c) / a).powi(2))
                    .sum();
                q <= 1.0
            }
        }
    }

    /// A canonical text key (the JSON form), for caches and provenance.
    pub fn key(&self) -> String {
        serde_json::to_string(self).expect("criterion serialises")
    }
}

/// The verdict of one criterion over every stored sample: what a predictor needs in place of the
/// recorded flags and radii.
#[derive(Debug, Clone, PartialEq)]
pub struct SuccessTable {
    /// Per sample, [`StatusFlags::SUCCESS`] or 0 (same indexing as the database's flags).
    pub flags: Vec<u32>,
    /// Every ray's success boundaries under this criterion (from the grid samples; a sample
    /// without a simulated output counts as a failure).
    pub rays: Rays,
    /// Number of samples that succeed.
    pub successes: usize,
}

impl SuccessTable {
    /// Evaluates `criterion` over stored samples (`flags` per sample, `outputs` S x M row-major)
    /// laid out as `layout` on `schedule`.
    pub fn evaluate(
        criterion: &Criterion,
        flags: &[u32],
        outputs: &[f32],
        output_dims: usize,
        layout: &SampleLayout,
        schedule: &RadialSchedule,
    ) -> Result<SuccessTable, CriterionError> {
        criterion.validate(output_dims)?;
        // The stored f32 outputs widened, one sample at a time.
        let mut y = vec![0.0f64; output_dims];
        let table: Vec<u32> = flags
            .iter()
            .enumerate()
            .map(|(i, &f)| {
                let stored = &outputs[i * output_dims..(i + 1) * output_dims];
                for (wide, &v) in y.iter_mut().zip(stored) {
                    *wide = f64::from(v);
                }
                if f & StatusFlags::UNSIMULATED.0 != 0 {
                    // No output to judge: a failure under any criterion of the user's.
                    0
                } else if criterion.accepts(f, &y) {
                    StatusFlags::SUCCESS.0
                } else {
                    0
                }
            })
            .collect();
        let successes = table.iter().filter(|&&f| f != 0).count();
        let rays = Rays::from_grid(&table, layout, schedule);
        Ok(SuccessTable {
            flags: table,
            rays,
            successes,
        })
    }

    /// Per ray, the paper's success radius `d_k` under this criterion.
    pub fn success_radii(&self, max_radius: f64) -> Vec<f64> {
        crate::radial::success_radii(
            crate::radial::origin_success(&self.flags),
            &self.rays.view(),
            max_radius,
        )
    }

    /// Evaluates `criterion` over a mapped database.
    pub fn for_database(
        criterion: &Criterion,
        db: &crate::db::Database,
    ) -> Result<SuccessTable, CriterionError> {
        SuccessTable::evaluate(
            criterion,
            db.flags(),
            db.outputs(),
            db.output_dims(),
            &db.layout(),
            &db.schedule(),
        )
    }
}

/// Values per criterion for one database (success tables, and the daemon's smooth boundary
/// models of them), so that a repeated criterion costs a hash lookup instead of a pass over
/// every sample. Bounded: beyond `capacity` entries the whole cache is cleared (criteria are
/// few in practice; a hostile client cannot grow memory).
#[derive(Debug)]
pub struct CriterionCache<V = SuccessTable> {
    capacity: usize,
    tables: Mutex<HashMap<String, Arc<V>>>,
}

impl<V> CriterionCache<V> {
    /// A cache holding at most `capacity` values.
    pub fn new(capacity: usize) -> Self {
        CriterionCache {
            capacity: capacity.max(1),
            tables: Mutex::new(HashMap::new()),
        }
    }

    /// The value of `criterion`, computed by `compute` on first use (outside the lock: a slow
    /// computation must not block other criteria).
    pub fn get_or_compute<E>(
        &self,
        criterion: &Criterion,
        compute: impl FnOnce() -> Result<V, E>,
    ) -> Result<Arc<V>, E> {
        let key = criterion.key();
        if let Some(t) = self.lock().get(&key) {
            return Ok(Arc::clone(t));
        }
        let value = Arc::new(compute()?);
        let mut tables = self.lock();
        if tables.len() >= self.capacity {
            tables.clear();
        }
        tables.insert(key, Arc::clone(&value));
        Ok(value)
    }

    /// Number of cached values.
    pub fn len(&self) -> usize {
        self.lock().len()
    }

    /// Whether the cache is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, HashMap<String, Arc<V>>> {
        // A panic while holding the lock leaves a consistent map (inserts are atomic).
        self.tables.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl CriterionCache<SuccessTable> {
    /// The table of `criterion` over `db`, computed on first use.
    pub fn get(
        &self,
        criterion: &Criterion,
        db: &crate::db::Database,
    ) -> Result<Arc<SuccessTable>, CriterionError> {
        self.get_or_compute(criterion, || SuccessTable::for_database(criterion, db))
    }
}
