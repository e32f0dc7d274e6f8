//! Radial sampling along the lattice's rays (paper section 6, "a tesselation epsilon of error
//! points along the vector"): the schedule, where each sample lives in a database (the *sample
//! layout*), and what the samples of one ray say about success (its *boundaries*).
//!
//! Every module that reads or writes samples (build, plan/import, criterion, predict, the
//! refinement, the file format) goes through this one, so the layout is written down once:
//!
//! - index 0 is the origin, shared by every ray;
//! - step `i` (1-based) of direction `k` is index `1 + k * steps + (i - 1)`, at scaled radius
//!   `i * epsilon`;
//! - `steps = ceil(D / epsilon)`, and D is the radius of the last step (a schedule whose D is not
//!   a whole number of steps is rounded up to one, so nothing is ever sampled beyond D).
//!
//! A ray's success set is a union of intervals of radius: the origin's verdict holds up to the
//! first [`Boundary`], each boundary toggles it, and the last state holds up to D. A boundary is
//! *bracketed* by two simulations (the near state observed at `inner`, the far state at
//! `outer`); the grid brackets every change of verdict to one step, refinement narrows the
//! brackets by bisection. Rays that leave and re-enter the success region (a hole) keep every
//! boundary.

use bytemuck::{Pod, Zeroable};

use crate::subtask::StatusFlags;

/// Most steps a ray may have: bounds the samples of a database and the time of a build.
pub const MAX_STEPS: usize = 100_000;

/// The radial schedule of a database, in scaled lattice units: a sample every `epsilon` up to
/// the maximal radius D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RadialSchedule {
    /// Step between samples along a ray.
    pub epsilon: f64,
    /// Maximal radius D: the radius of the last step.
    pub max_radius: f64,
}

/// Why a schedule is unusable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid radial schedule: epsilon = {epsilon:?}, D = {max_radius:?} (both must be finite and positive, epsilon <= D, at most {MAX_STEPS} steps)")]
pub struct ScheduleError {
    /// Step.
    pub epsilon: f64,
    /// Maximal radius.
    pub max_radius: f64,
}

/// Relative slack when deciding whether D is a whole number of steps (2.0 / 0.1 is
/// 20.000000000000004 in floating point, and must be 20 steps, not 21).
const WHOLE_STEPS: f64 = 1e-9;

impl RadialSchedule {
    /// A checked schedule. When D is not a whole number of steps it is rounded up to the last
    /// step's radius (`--epsilon 0.1 --max-radius 1.95` samples up to 2.0, so D is 2.0):
    /// the recorded D is always the farthest sample, so every stored sample is inside it.
    pub fn new(epsilon: f64, max_radius: f64) -> Result<RadialSchedule, ScheduleError> {
        let bad = ScheduleError {
            epsilon,
            max_radius,
        };
        if !(epsilon.is_finite()
            && max_radius.is_finite()
            && epsilon > 0.0
            && epsilon <= max_radius * (1.0 + WHOLE_STEPS)
            && max_radius / epsilon <= MAX_STEPS as f64)
        {
            return Err(bad);
        }
        let schedule = RadialSchedule {
            epsilon,
            max_radius,
        };
        let steps = schedule.steps();
        let last = steps as f64 * epsilon;
        if (last - max_radius).abs() <= WHOLE_STEPS * max_radius {
            Ok(schedule)
        } else {
            Ok(RadialSchedule {
                epsilon,
                max_radius: last,
            })
        }
    }

    /// Checks a schedule read from somewhere else (a file, a plan): usable, and D the radius of
    /// its last step, with exactly `steps` steps.
    pub fn check_recorded(&self, steps: usize) -> Result<(), String> {
        let normalised =
            RadialSchedule::new(self.epsilon, self.max_radius).map_err(|e| e.to_string())?;
        if normalised.max_radius.to_bits() != self.max_radius.to_bits() {
            return Err(format!(
                "D = {} is not a whole number of steps of {} (the last step is at {})",
                self.max_radius, self.epsilon, normalised.max_radius
            ));
        }
        if self.steps() != steps {
            return Err(format!(
                "{steps} radial steps recorded, but D = {} and epsilon = {} make {}",
                self.max_radius,
                self.epsilon,
                self.steps()
            ));
        }
        Ok(())
    }

    /// Number of samples per ray: `ceil(D / epsilon)`, at least 1.
    pub fn steps(&self) -> usize {
        (self.max_radius / self.epsilon - WHOLE_STEPS)
            .ceil()
            .clamp(1.0, MAX_STEPS as f64) as usize
    }

    /// The scaled radius of step `step` (0 is the origin): `step * epsilon`. The last step may
    /// exceed D by rounding (30 x 0.1 is 3.0000000000000004); comparisons with D allow for it
    /// ([`RadialSchedule::outermost`]).
    #[inline]
    pub fn radius(&self, step: usize) -> f64 {
        step as f64 * self.epsilon
    }

    /// The largest radius counted as inside D: D plus the rounding of `steps * epsilon`.
    #[inline]
    pub fn outermost(&self) -> f64 {
        self.max_radius * (1.0 + WHOLE_STEPS)
    }
}

/// Where the samples of a database live: the origin, then each ray's steps in order.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleLayout {
    /// Number of rays (lattice directions) N.
    pub directions: usize,
    /// Steps per ray.
    pub steps: usize,
}

impl SampleLayout {
    /// The layout of `directions` rays of `steps` steps each.
    pub fn new(directions: usize, steps: usize) -> SampleLayout {
        SampleLayout { directions, steps }
    }

    /// Number of samples, the origin included: `1 + N * steps`.
    pub fn samples(&self) -> usize {
        1 + self.directions * self.steps
    }

    /// The index of step `step` (1-based; 0 is the origin) of ray `direction`.
    #[inline]
    pub fn index(&self, direction: usize, step: usize) -> usize {
        if step == 0 {
            0
        } else {
            1 + direction * self.steps + step - 1
        }
    }

    /// The ray and step of sample `index`; `None` for the origin.
    #[inline]
    pub fn position(&self, index: usize) -> Option<(usize, usize)> {
        (index > 0).then(|| ((index - 1) / self.steps, (index - 1) % self.steps + 1))
    }

    /// The scaled error vector of sample `index` (0 = origin), for `directions` row-major with
    /// `dims` coordinates each.
    pub fn point(
        &self,
        directions: &[f64],
        dims: usize,
        schedule: &RadialSchedule,
        index: usize,
    ) -> Vec<f64> {
        match self.position(index) {
            None => vec![0.0; dims],
            Some((direction, step)) => {
                let r = schedule.radius(step);
                directions[direction * dims..(direction + 1) * dims]
                    .iter()
                    .map(|u| r * u)
                    .collect()
            }
        }
    }

    /// The indices of steps `1..=steps` of ray `direction`.
    #[inline]
    pub fn ray(&self, direction: usize) -> std::ops::Range<usize> {
        let first = 1 + direction * self.steps;
        first..first + self.steps
    }
}

/// One change of verdict along a ray, bracketed by two observations: the state on the origin's
/// side was observed at radius `inner`, the other state at `outer` (`inner < outer`, scaled
/// lattice units).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct Boundary {
    /// The last radius observed in the near state.
    pub inner: f64,
    /// The first radius observed in the far state.
    pub outer: f64,
}

impl Boundary {
    /// The best single estimate of where the verdict changes: the bracket's midpoint (the grid
    /// puts the true boundary anywhere in it, so the midpoint is unbiased where the inner end
    /// falls short by half a step on average).
    #[inline]
    pub fn estimate(&self) -> f64 {
        0.5 * (self.inner + self.outer)
    }
}

/// The boundaries of a ray from its observations `(radius, success)`, sorted by radius (the
/// origin's verdict `origin_success` is the observation at 0): a boundary between every two
/// consecutive observations that disagree.
pub fn boundaries_from_observations(
    origin_success: bool,
    observations: impl IntoIterator<Item = (f64, bool)>,
) -> Vec<Boundary> {
    let mut boundaries = Vec::new();
    let (mut last_radius, mut last_state) = (0.0, origin_success);
    for (radius, state) in observations {
        if state != last_state {
            boundaries.push(Boundary {
                inner: last_radius,
                outer: radius,
            });
        }
        (last_radius, last_state) = (radius, state);
    }
    boundaries
}

/// The boundaries of ray `direction` from its grid samples' flags: every simulated sample is an
/// observation (its SUCCESS bit), unsimulated ones ([`StatusFlags::UNSIMULATED`]) are not.
pub fn grid_boundaries(
    flags: &[u32],
    layout: &SampleLayout,
    schedule: &RadialSchedule,
    direction: usize,
) -> Vec<Boundary> {
    let ok = StatusFlags::succeeded;
    let ray = layout.ray(direction);
    boundaries_from_observations(
        origin_success(flags),
        flags[ray]
            .iter()
            .enumerate()
            .filter(|(_, &f)| f & StatusFlags::UNSIMULATED.0 == 0)
            .map(|(i, &f)| (schedule.radius(i + 1), ok(f))),
    )
}

/// Every ray's boundaries, flattened: ray `k`'s are `boundaries[offsets[k]..offsets[k + 1]]`.
/// What a database stores and what a user's criterion recomputes.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Rays {
    /// `N + 1` offsets into `boundaries`, starting at 0.
    pub offsets: Vec<u32>,
    /// Every ray's boundaries, ray after ray, each ray's sorted by radius.
    pub boundaries: Vec<Boundary>,
}

impl Rays {
    /// Rays from per-ray boundary lists.
    pub fn from_lists(lists: impl IntoIterator<Item = Vec<Boundary>>) -> Rays {
        let mut rays = Rays {
            offsets: vec![0],
            boundaries: Vec::new(),
        };
        for list in lists {
            rays.boundaries.extend_from_slice(&list);
            rays.offsets.push(rays.boundaries.len() as u32);
        }
        rays
    }

    /// The rays of a grid of samples (a build, an import, a user's criterion): every change of
    /// verdict between simulated samples.
    pub fn from_grid(flags: &[u32], layout: &SampleLayout, schedule: &RadialSchedule) -> Rays {
        Rays::from_lists(
            (0..layout.directions).map(|k| grid_boundaries(flags, layout, schedule, k)),
        )
    }

    /// The borrowed view prediction uses.
    pub fn view(&self) -> RaysRef<'_> {
        RaysRef {
            offsets: &self.offsets,
            boundaries: &self.boundaries,
        }
    }

    /// Ray `k`'s boundaries.
    pub fn ray(&self, k: usize) -> &[Boundary] {
        self.view().ray(k)
    }
}

/// Borrowed [`Rays`] (from a mapped file or a criterion's table).
#[derive(Debug, Clone, Copy)]
pub struct RaysRef<'a> {
    /// `N + 1` offsets.
    pub offsets: &'a [u32],
    /// The boundaries.
    pub boundaries: &'a [Boundary],
}

impl<'a> RaysRef<'a> {
    /// Number of rays.
    pub fn len(&self) -> usize {
        self.offsets.len().saturating_sub(1)
    }

    /// Whether there are no rays.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Ray `k`'s boundaries.
    #[inline]
    pub fn ray(&self, k: usize) -> &'a [Boundary] {
        &self.boundaries[self.offsets[k] as usize..self.offsets[k + 1] as usize]
    }

    /// Checks what prediction relies on: monotone offsets that end at the boundary count, each
    /// ray's brackets ordered, non-empty and within `[0, max_radius]`, at most `steps + 1` per
    /// ray. O(N + B); the message says what is wrong.
    pub fn validate(&self, directions: usize, schedule: &RadialSchedule) -> Result<(), String> {
        let steps = schedule.steps();
        let max_radius = schedule.outermost();
        if self.offsets.len() != directions + 1 || self.offsets.first() != Some(&0) {
            return Err(format!(
                "{} ray offsets for {directions} rays (expected {}, starting at 0)",
                self.offsets.len(),
                directions + 1
            ));
        }
        if *self.offsets.last().unwrap_or(&0) as usize != self.boundaries.len() {
            return Err(format!(
                "the ray offsets end at {}, but there are {} boundaries",
                self.offsets.last().unwrap_or(&0),
                self.boundaries.len()
            ));
        }
        for k in 0..directions {
            let (a, b) = (self.offsets[k], self.offsets[k + 1]);
            // Monotone so far and within the boundaries (a later offset could still come
            // down to the count the last one names).
            if b < a || (b - a) as usize > steps + 1 || b as usize > self.boundaries.len() {
                return Err(format!("ray {k} has offsets {a}..{b}"));
            }
            let mut previous = 0.0f64;
            for (j, boundary) in self.ray(k).iter().enumerate() {
                let Boundary { inner, outer } = *boundary;
                if !(inner >= previous && inner < outer && outer <= max_radius) {
                    return Err(format!(
                        "boundary {j} of ray {k} is bracketed by {inner} and {outer}, not inside [{previous}, D = {max_radius}] in order"
                    ));
                }
                previous = outer;
            }
        }
        Ok(())
    }
}

impl RaysRef<'_> {
    /// Checks the rays against the samples they were derived from: every simulated sample
    /// outside a bracket (or at one of its ends) has the state its ray's boundaries say it has
    /// there (the origin's state, changed at each boundary passed; at a bracket's inner end the
    /// near state, at its outer end the far one). A crafted file whose boundaries and flags
    /// disagree would otherwise answer from one and integrate criteria from the other. O(S).
    pub fn check_samples(
        &self,
        flags: &[u32],
        layout: &SampleLayout,
        schedule: &RadialSchedule,
    ) -> Result<(), String> {
        let origin = origin_success(flags);
        for k in 0..self.len() {
            let ray = self.ray(k);
            let (mut passed, mut state) = (0, origin);
            for (s, i) in layout.ray(k).enumerate() {
                let flag = flags[i];
                if flag & StatusFlags::UNSIMULATED.0 != 0 {
                    continue;
                }
                let r = schedule.radius(s + 1);
                while passed < ray.len() && r >= ray[passed].outer {
                    passed += 1;
                    state = !state;
                }
                if passed < ray.len() && r > ray[passed].inner {
                    continue; // inside a bracket: either state is possible
                }
                if StatusFlags::succeeded(flag) != state {
                    let (did, say) = if state {
                        ("failed", "succeeds")
                    } else {
                        ("succeeded", "fails")
                    };
                    return Err(format!(
                        "ray {k}: the sample at radius {r} (step {}) {did}, but the ray's \
                         boundaries say it {say} there",
                        s + 1
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The paper's success radius `d_k` of a ray: the largest radius up to which every observation
/// succeeded (`D` if every one did, 0 if the origin failed). The conservative verdict uses it.
#[inline]
pub fn success_radius(origin_success: bool, boundaries: &[Boundary], max_radius: f64) -> f64 {
    match (origin_success, boundaries.first()) {
        (false, _) => 0.0,
        (true, None) => max_radius,
        (true, Some(b)) => b.inner,
    }
}

/// Whether the first sample, the origin's, succeeded: in a database's flags or a criterion's
/// table alike ([`StatusFlags::SUCCESS`]).
pub fn origin_success(flags: &[u32]) -> bool {
    flags.first().is_some_and(|&f| StatusFlags::succeeded(f))
}

/// The smallest [`success_radius`] of any ray: the conservative boundary at the exact origin,
/// where no direction is given. O(N); [`crate::db::Database`] computes it once at open.
pub fn min_success_radius(origin_success: bool, rays: &RaysRef<'_>, max_radius: f64) -> f64 {
    (0..rays.len())
        .map(|k| success_radius(origin_success, rays.ray(k), max_radius))
        .fold(f64::INFINITY, f64::min)
}

/// Per ray, [`success_radius`].
pub fn success_radii(origin_success: bool, rays: &RaysRef<'_>, max_radius: f64) -> Vec<f64> {
    (0..rays.len())
        .map(|k| success_radius(origin_success, rays.ray(k), max_radius))
        .collect()
}

/// The state of a ray at radius `r`: the origin's, toggled by every boundary whose estimate is
/// below `r`.
#[inline]
pub fn state_at(origin_success: bool, boundaries: &[Boundary], r: f64) -> bool {
    let crossed = boundaries.iter().take_while(|b| b.estimate() <= r).count();
    origin_success ^ (crossed % 2 == 1)
}
