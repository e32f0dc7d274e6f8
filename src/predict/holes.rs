//! The boundary verdict on cells whose corners have several boundaries (holes, a failing
//! origin): the sign of the weighted signed distances to each corner's nearest boundary, and
//! the nearest radius where it changes, found by walking the corners' breakpoints.

use super::Predictor;
use crate::cells::Location;
use crate::lattice::MAX_DIMS;
use crate::radial::Boundary;

/// Boundaries a cell's corners may have for [`Predictor::boundary_slow`] to read them from a
/// copy on the stack ([`CellRays`]): a few on the shipped databases, more than this only on
/// rays that change verdict dozens of times. Breakpoints (a boundary, and a midpoint between
/// two) are at most twice as many.
const GATHERED_BOUNDARIES: usize = 48;

/// The boundaries of a located cell's corners of positive weight, copied with what
/// [`Predictor::boundary_slow`] computes from them at every step: their inverses, and every
/// breakpoint of [`Predictor::next_breakpoint`] sorted ascending.
pub(super) struct CellRays {
    /// Corners of positive weight, in corner order.
    corners: usize,
    lambda: [f64; MAX_DIMS],
    /// Whether the ray beyond a corner's last boundary succeeds.
    last_state: [bool; MAX_DIMS],
    /// Corner `c`'s boundaries are `start[c]..start[c + 1]`.
    start: [usize; MAX_DIMS + 1],
    estimate: [f64; GATHERED_BOUNDARIES],
    inverse: [f64; GATHERED_BOUNDARIES],
    inverse_max_radius: f64,
    breakpoints: [f64; 2 * GATHERED_BOUNDARIES],
    breakpoint_count: usize,
}

impl CellRays {
    /// `None` if the corners have more than [`GATHERED_BOUNDARIES`] boundaries.
    pub(super) fn gather(p: &Predictor<'_>, location: &Location) -> Option<CellRays> {
        let mut g = CellRays {
            corners: 0,
            lambda: [0.0; MAX_DIMS],
            last_state: [false; MAX_DIMS],
            start: [0; MAX_DIMS + 1],
            estimate: [0.0; GATHERED_BOUNDARIES],
            inverse: [0.0; GATHERED_BOUNDARIES],
            inverse_max_radius: 1.0 / p.max_radius(),
            breakpoints: [0.0; 2 * GATHERED_BOUNDARIES],
            breakpoint_count: 0,
        };
        let mut n = 0;
        for j in 0..p.cells.dims {
            let lambda = location.weights[j];
            if lambda <= 0.0 {
                continue;
            }
            let ray = p.rays.ray(location.corners[j] as usize);
            if n + ray.len() > GATHERED_BOUNDARIES {
                return None;
            }
            let c = g.corners;
            g.lambda[c] = lambda;
            g.last_state[c] = p.origin_success ^ (ray.len() % 2 == 1);
            g.start[c] = n;
            // The breakpoints are `next_breakpoint`'s candidates, made in the same loop as the
            // copies (a shared breakpoint iterator, a second pass, measured 1.6 % more
            // instructions per grasp-3d-42 prediction).
            let mut previous: Option<f64> = None;
            for b in ray.iter().map(Boundary::estimate) {
                g.estimate[n] = b;
                g.inverse[n] = 1.0 / b;
                n += 1;
                g.breakpoints[g.breakpoint_count] = b;
                g.breakpoint_count += 1;
                if let Some(a) = previous {
                    g.breakpoints[g.breakpoint_count] = 2.0 / (1.0 / a + 1.0 / b);
                    g.breakpoint_count += 1;
                }
                previous = Some(b);
            }
            g.corners += 1;
            g.start[g.corners] = n;
        }
        g.breakpoints[..g.breakpoint_count].sort_unstable_by(f64::total_cmp);
        Some(g)
    }

    /// The weighted sum of the corners' [`signed_distance`]s at `rho`, with the same operations
    /// in the same order.
    #[inline]
    fn field(&self, origin_success: bool, rho: f64) -> f64 {
        let t = 1.0 / rho;
        let mut sum = 0.0;
        for c in 0..self.corners {
            let mut state = origin_success;
            let mut distance = FAR;
            for i in self.start[c]..self.start[c + 1] {
                distance = distance.min((t - self.inverse[i]).abs());
                if self.estimate[i] <= rho {
                    state = !state;
                }
            }
            if self.last_state[c] {
                distance = distance.min((t - self.inverse_max_radius).abs());
            }
            sum += self.lambda[c] * if state { distance } else { -distance };
        }
        sum
    }
}

/// [`Predictor::next_breakpoint`] over the ascending `points`, from position `at` (advanced past
/// what it passes): the smallest point beyond `rho (1 + 1e-12)` and within `max_radius`
/// (outward), or the largest below `rho (1 - 1e-12)` and above 0 (inward). The walk's previous
/// point only moves away from where it started, so no point needs to be looked at twice.
#[inline]
fn next_in_sorted(
    points: &[f64],
    at: &mut usize,
    rho: f64,
    max_radius: f64,
    outward: bool,
) -> Option<f64> {
    if outward {
        while *at < points.len() {
            let x = points[*at];
            *at += 1;
            if x > rho * (1.0 + 1e-12) {
                return (x <= max_radius).then_some(x);
            }
        }
    } else {
        while *at > 0 {
            *at -= 1;
            let x = points[*at];
            if x < rho * (1.0 - 1e-12) {
                return (x > 0.0).then_some(x);
            }
        }
    }
    None
}

/// Stand-in for an infinite distance in the signed-distance sum (finite, so a zero weight
/// times it is zero, not NaN).
const FAR: f64 = 1e300;

impl Predictor<'_> {
    /// The boundary verdict on cells with a corner of several boundaries (or a failing origin):
    /// the sign of the weighted signed distances, and the nearest radius where it changes.
    /// `gathered`: the corners' boundaries and breakpoints on the stack ([`CellRays`]), walked
    /// in order instead of searching the corners for each next breakpoint, with the boundaries'
    /// inverses computed once (the same points, the same operations in the same order, so the
    /// same bits; on the shipped Rapier databases the search was three quarters of a
    /// prediction). `None` (too many to gather): read from the rays at each step.
    pub(super) fn boundary_slow(
        &self,
        location: &Location,
        r: f64,
        stretch: f64,
        gathered: Option<&CellRays>,
    ) -> (bool, f64) {
        let d = self.max_radius();
        let field = |rho: f64| -> f64 {
            if let Some(g) = gathered {
                return g.field(self.origin_success, rho);
            }
            let mut sum = 0.0;
            for j in 0..self.cells.dims {
                let lambda = location.weights[j];
                if lambda > 0.0 {
                    let ray = self.rays.ray(location.corners[j] as usize);
                    sum += lambda * signed_distance(self.origin_success, ray, d, rho);
                }
            }
            sum
        };
        let sorted = gathered.map(|g| &g.breakpoints[..g.breakpoint_count]);
        let rho = r * stretch;
        let here = field(rho);
        let success = here >= 0.0;
        // The field is piecewise linear in 1/rho between the corners' breakpoints (their
        // boundaries and the points halfway between two, in 1/rho): look for the nearest
        // breakpoint on either side where its sign differs, and interpolate linearly in 1/rho.
        const MAX_BREAKPOINTS: usize = 64;
        let mut nearest = if success { d } else { 0.0 };
        let mut best = (nearest - rho).abs();
        for outward in [true, false] {
            let mut previous = (rho, here);
            // Position in `sorted`: the next candidate outward, or one past the next inward.
            let mut at = sorted.map_or(0, |points| if outward { 0 } else { points.len() });
            for _ in 0..MAX_BREAKPOINTS {
                let next = match sorted {
                    Some(points) => next_in_sorted(points, &mut at, previous.0, d, outward),
                    None => self.next_breakpoint(location, previous.0, outward),
                };
                let Some(next) = next else {
                    break;
                };
                let value = field(next);
                if (value >= 0.0) != success {
                    let (t0, t1) = (1.0 / previous.0, 1.0 / next);
                    let t = t0 + (t1 - t0) * previous.1 / (previous.1 - value);
                    let crossing = 1.0 / t;
                    if (crossing - rho).abs() < best {
                        best = (crossing - rho).abs();
                        nearest = crossing;
                    }
                    break;
                }
                previous = (next, value);
            }
        }
        (success, (nearest / stretch).min(d))
    }

    /// The corners' next breakpoint beyond `rho` (outward) or before it (inward).
    pub(super) fn next_breakpoint(
        &self,
        location: &Location,
        rho: f64,
        outward: bool,
    ) -> Option<f64> {
        let d = self.max_radius();
        let mut best: Option<f64> = None;
        let mut consider = |x: f64| {
            let ok = if outward {
                x > rho * (1.0 + 1e-12) && x <= d
            } else {
                x < rho * (1.0 - 1e-12) && x > 0.0
            };
            if ok && best.is_none_or(|b| if outward { x < b } else { x > b }) {
                best = Some(x);
            }
        };
        for j in 0..self.cells.dims {
            if location.weights[j] <= 0.0 {
                continue;
            }
            let ray = self.rays.ray(location.corners[j] as usize);
            let mut previous: Option<f64> = None;
            for b in ray.iter().map(Boundary::estimate) {
                consider(b);
                if let Some(a) = previous {
                    consider(2.0 / (1.0 / a + 1.0 / b));
                }
                previous = Some(b);
            }
        }
        best
    }
}

/// A ray's signed distance at `rho` to its nearest boundary, in inverse radius: positive where
/// it succeeds. The end of the sampled ray, D, counts as a boundary when the ray succeeds there
/// (success is not known beyond it). [`CellRays::field`] repeats this loop over its copies (an
/// iterator shared by both measured 5 % more instructions per grasp-3d-42 prediction, the
/// closure around it no longer inlined).
#[inline]
fn signed_distance(origin_success: bool, ray: &[Boundary], max_radius: f64, rho: f64) -> f64 {
    let t = 1.0 / rho;
    let mut state = origin_success;
    let mut distance = FAR;
    for b in ray {
        let e = b.estimate();
        distance = distance.min((t - 1.0 / e).abs());
        if e <= rho {
            state = !state;
        }
    }
    let last_state = origin_success ^ (ray.len() % 2 == 1);
    if last_state {
        distance = distance.min((t - 1.0 / max_radius).abs());
    }
    if state {
        distance
    } else {
        -distance
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::Database;
    use rand::{Rng, SeedableRng};

    /// The boundary verdict read from the gathered copy of the corners' rays gives the bits of
    /// the one read from the rays themselves (the path taken when they do not fit), on the
    /// shipped Rapier databases, whose rays change verdict several times.
    #[test]
    fn gathered_rays_judge_like_the_rays() {
        for file in [
            "data/grasp-3d-42.ldb",
            "data/grasp-2d-12.ldb",
            "data/place-3d-42.ldb",
        ] {
            let db = Database::open(file).unwrap();
            let p = Predictor::new(&db);
            let k = p.dims();
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
            let (mut gathered, mut several) = (0, 0);
            for _ in 0..3000 {
                let error: Vec<f64> = (0..k)
                    .map(|i| rng.gen_range(-1.2..1.2) * p.max_radius() * p.scales()[i])
                    .collect();
                let (s, r) = p.scale(&error).unwrap();
                if r == 0.0 {
                    continue;
                }
                let location = p.locate(&s[..k], None);
                let Some(g) = CellRays::gather(&p, &location) else {
                    continue;
                };
                gathered += 1;
                several += usize::from(g.start[g.corners] > g.corners);
                for stretch in [1.0, 1.37] {
                    let (a, ra) = p.boundary_slow(&location, r, stretch, Some(&g));
                    let (b, rb) = p.boundary_slow(&location, r, stretch, None);
                    assert_eq!((a, ra.to_bits()), (b, rb.to_bits()), "{file} {error:?}");
                }
            }
            assert!(
                gathered > 2500 && several > 100,
                "{file}: {gathered}, {several}"
            );
        }
    }
}
