//! The smooth boundary: the success boundary radius as a smooth function of direction, fitted
//! over every ray of the database, for the [`Verdict::Smooth`](crate::predict::Verdict::Smooth)
//! verdict and the success probability.
//!
//! Why: the [`Boundary`](crate::predict::Verdict::Boundary) verdict interpolates the corners'
//! inverse boundary radii `g_k = 1 / b_k` linearly over the error's cell. That is exact for a
//! ball, but wherever the boundary curves between corners it is off by the curvature times the
//! cell's squared size, and in 6D the cells are large (a 1004-direction lattice covers the
//! sphere of directions with cells some 35 degrees across): measured on analytic 6D regions,
//! the success probability it integrates was off by up to 0.012, and the verdict let in 5-25 %
//! of the failures to find as many successes as a kernel classifier. A curvature correction
//! fitted on each direction's one ring of neighbours recovered only a third of that: the
//! boundary varies on the scale of a few cells, so a local quadratic does not describe it.
//!
//! What: `g(u)` is interpolated with compactly supported radial basis functions centred on the
//! lattice directions (Wendland's C2 kernel `phi(t) = (1 - t)^4 (4 t + 1)` of the chordal
//! distance over a support radius of three covering radii), exact at every direction, smooth in
//! between, around the mean of the `g_k`. Its weights solve one dense symmetric positive
//! definite system (N x N, factorised in place by faer's Cholesky: about 0.1 s and 8 MB for
//! N = 1004, 3 s and 245 MB for N = 5 537); an evaluation sums the kernels of every direction
//! without branches (O(N K) operations, about 1 µs for N = 1004 in 6D). Measured (docs/validation.md) it brings the 6D success probability within
//! 0.005 of the truth and finds as many successes as the classifier with fewer false positives
//! on refined lattices.
//!
//! A ray without a boundary (success up to D) contributes `g = 1 / D`; a ray with several
//! boundaries contributes its first. Where a cell has a corner of several boundaries, or the
//! origin fails, the verdict falls back to the boundary verdict's rule (see
//! [`crate::predict`]).

use crate::cells::CellsRef;
use crate::radial::RaysRef;

/// Support radius of the kernels, in covering radii (chordal): three measured best on the
/// analytic 6D regions among 2, 3 and 4 (2 leaves twice the probability error, 4 costs more
/// per evaluation and gains nothing).
pub const SUPPORT_IN_COVERING_RADII: f64 = 3.0;

/// Why no smooth boundary could be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SmoothError {
    /// Fewer rays than directions, or none.
    #[error("the rays ({rays}) do not match the directions ({directions})")]
    Mismatch {
        /// Rays given.
        rays: usize,
        /// Directions of the cells.
        directions: usize,
    },
    /// The kernel matrix could not be factorised even with a regularising diagonal.
    #[error("the kernel matrix of {directions} directions is not positive definite")]
    NotPositiveDefinite {
        /// Directions.
        directions: usize,
    },
}

/// `g(u) = 1 / b(u)` as a sum of kernels centred on the directions; see the module
/// documentation.
#[derive(Debug, Clone)]
pub struct SmoothBoundary {
    dims: usize,
    /// The unit directions by coordinate (K columns of `padded` values each, so that an
    /// evaluation runs down contiguous arrays without branches); the padding directions are
    /// zero vectors of weight zero.
    columns: Vec<f64>,
    /// Directions rounded up to a multiple of [`CHUNK`].
    padded: usize,
    /// Kernel weights, one per direction (then zeros).
    weights: Vec<f64>,
    /// The mean of the `g_k`, around which the kernels interpolate.
    mean: f64,
    /// Directions (without the padding).
    len: usize,
    /// Support radius, chordal.
    support: f64,
}

/// Directions evaluated together (a multiple of the vector width).
const CHUNK: usize = 16;

/// The kernel weights interpolating `g - mean` at the `directions` (rows of `k`): the kernel
/// matrix factorised in place (one N x N matrix at peak: 245 MB for the 5 537 directions of a
/// refined 6D lattice). Close directions (refined lattices) can make it numerically singular,
/// so a failed factorisation is retried with a small ridge on the diagonal, at the cost of
/// interpolating within it. `None` if even the largest ridge fails.
fn kernel_weights(
    directions: &[f64],
    k: usize,
    g: &[f64],
    mean: f64,
    support: f64,
) -> Option<faer::Mat<f64>> {
    use faer::dyn_stack::{MemBuffer, MemStack};
    use faer::linalg::cholesky::llt;
    let n = g.len();
    let chord = |i: usize, j: usize| -> f64 {
        let (a, b) = (
            &directions[i * k..(i + 1) * k],
            &directions[j * k..(j + 1) * k],
        );
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y) * (x - y))
            .sum::<f64>()
            .sqrt()
    };
    let kernel_matrix = |ridge: f64| {
        faer::Mat::<f64>::from_fn(n, n, |i, j| {
            let v = kernel(chord(i, j) / support);
            if i == j {
                v + ridge
            } else {
                v
            }
        })
    };
    let par = faer::Par::Seq;
    let mut scratch = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
        n,
        par,
        Default::default(),
    ));
    for ridge in [0.0, 1e-10, 1e-8, 1e-6] {
        let mut m = kernel_matrix(ridge);
        let factored = llt::factor::cholesky_in_place(
            m.as_mut(),
            Default::default(),
            par,
            MemStack::new(&mut scratch),
            Default::default(),
        );
        if factored.is_err() {
            continue;
        }
        let mut x = faer::Mat::<f64>::from_fn(n, 1, |i, _| g[i] - mean);
        llt::solve::solve_in_place(m.as_ref(), x.as_mut(), par, MemStack::new(&mut []));
        if (0..n).all(|i| x[(i, 0)].is_finite()) {
            return Some(x);
        }
    }
    None
}

/// Wendland's C2 kernel of `t = chord / support`: `(1 - t)^4 (4 t + 1)` up to `t = 1`, 0
/// beyond (without a branch, so that evaluations vectorise).
#[inline]
fn kernel(t: f64) -> f64 {
    let s = (1.0 - t).max(0.0);
    let s2 = s * s;
    s2 * s2 * (4.0 * t + 1.0)
}

impl SmoothBoundary {
    /// Fits the model to the rays of a database (or of a criterion's table) over its cells.
    /// `max_radius` is D.
    pub fn fit(
        cells: &CellsRef<'_>,
        rays: &RaysRef<'_>,
        max_radius: f64,
    ) -> Result<SmoothBoundary, SmoothError> {
        let n = cells.direction_count();
        if rays.len() != n || n == 0 {
            return Err(SmoothError::Mismatch {
                rays: rays.len(),
                directions: n,
            });
        }
        let k = cells.dims;
        let g: Vec<f64> = (0..n)
            .map(|j| 1.0 / rays.ray(j).first().map_or(max_radius, |b| b.estimate()))
            .collect();
        let mean = g.iter().sum::<f64>() / n as f64;
        let covering = cells.covering_radius_rad();
        let support = (SUPPORT_IN_COVERING_RADII * 2.0 * (0.5 * covering).sin()).max(1e-6);
        let directions = &cells.directions[..n * k];
        let x = kernel_weights(directions, k, &g, mean, support)
            .ok_or(SmoothError::NotPositiveDefinite { directions: n })?;
        let padded = n.div_ceil(CHUNK) * CHUNK;
        let mut columns = vec![0.0; k * padded];
        for j in 0..n {
            for d in 0..k {
                columns[d * padded + j] = directions[j * k + d];
            }
        }
        let mut weights = vec![0.0; padded];
        for (j, w) in weights.iter_mut().enumerate().take(n) {
            *w = x[(j, 0)];
        }
        Ok(SmoothBoundary {
            dims: k,
            columns,
            padded,
            weights,
            len: n,
            mean,
            support,
        })
    }

    /// The interpolated inverse boundary radius `g(u)` at the unit direction `u` (first K
    /// coordinates; lattice units^-1).
    ///
    /// On x86-64 processors with AVX2 the same sums run four lanes to an instruction instead
    /// of two: every lane does the portable loop's operations in the same order (no fused
    /// multiply-add), so the bits are the same on every processor.
    #[inline]
    pub fn inverse_radius(&self, u: &[f64]) -> f64 {
        #[cfg(target_arch = "x86_64")]
        {
            if std::arch::is_x86_feature_detected!("avx2") {
                // SAFETY: the processor has AVX2, the one feature the function is built for.
                return unsafe { self.inverse_radius_avx2(u) };
            }
        }
        self.sum_kernels(u)
    }

    /// [`Self::sum_kernels`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn inverse_radius_avx2(&self, u: &[f64]) -> f64 {
        self.sum_kernels(u)
    }

    /// The kernels' sum at `u`, portable code.
    #[inline(always)]
    fn sum_kernels(&self, u: &[f64]) -> f64 {
        let k = self.dims;
        let inverse_support = 1.0 / self.support;
        let mut total = [0.0f64; CHUNK];
        for start in (0..self.padded).step_by(CHUNK) {
            let mut dots = [0.0f64; CHUNK];
            for (d, &ud) in u[..k].iter().enumerate() {
                let column = &self.columns[d * self.padded + start..][..CHUNK];
                for (dot, c) in dots.iter_mut().zip(column) {
                    *dot += c * ud;
                }
            }
            let weights = &self.weights[start..start + CHUNK];
            for ((sum, &dot), &w) in total.iter_mut().zip(&dots).zip(weights) {
                // Chord |u - c| = sqrt(2 - 2 u.c).
                *sum += w * kernel((2.0 - 2.0 * dot).max(0.0).sqrt() * inverse_support);
            }
        }
        self.mean + total.iter().sum::<f64>()
    }

    /// The interpolated boundary radius along the unit direction `u`, lattice units (infinite
    /// where the interpolant is not positive: no boundary there).
    #[inline]
    pub fn radius(&self, u: &[f64]) -> f64 {
        let g = self.inverse_radius(u);
        if g > 0.0 {
            1.0 / g
        } else {
            f64::INFINITY
        }
    }

    /// Directions the model is centred on.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it has none (never, for a fitted model).
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::build::build;
    use crate::radial::RadialSchedule;
    use crate::subtask::analytic::Ellipsoid;

    #[test]
    fn the_model_interpolates_every_ray_and_is_smooth_between() {
        let task = Ellipsoid::standard(3).unwrap();
        let contents = build(
            &task,
            &crate::lattice::geodesic(1).unwrap(),
            RadialSchedule {
                epsilon: 0.02,
                max_radius: 2.0,
            },
        )
        .unwrap();
        let cells = contents.cells.as_ref();
        let rays = contents.rays.view();
        let model = SmoothBoundary::fit(&cells, &rays, 2.0).unwrap();
        assert_eq!(model.len(), cells.direction_count());
        for j in 0..cells.direction_count() {
            let b = rays.ray(j).first().map_or(2.0, |b| b.estimate());
            let at = model.radius(cells.direction(j));
            assert!((at - b).abs() < 1e-6 * b, "direction {j}: {at} against {b}");
        }
    }

    #[test]
    fn every_processor_gets_the_same_bits() {
        use rand::{Rng, SeedableRng};
        let task = Ellipsoid::standard(6).unwrap();
        let contents = build(
            &task,
            &crate::lattice::lovisolo(6, 0.8).unwrap(),
            RadialSchedule {
                epsilon: 0.25,
                max_radius: 2.0,
            },
        )
        .unwrap();
        let model =
            SmoothBoundary::fit(&contents.cells.as_ref(), &contents.rays.view(), 2.0).unwrap();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for _ in 0..2000 {
            let mut u: Vec<f64> = (0..6).map(|_| rng.gen_range(-1.0..1.0)).collect();
            let norm = u.iter().map(|x| x * x).sum::<f64>().sqrt();
            u.iter_mut().for_each(|x| *x /= norm);
            let (fast, portable) = (model.inverse_radius(&u), model.sum_kernels(&u));
            assert_eq!(fast.to_bits(), portable.to_bits(), "at {u:?}");
        }
    }

    #[test]
    fn a_mismatch_is_an_error() {
        let task = Ellipsoid::standard(2).unwrap();
        let a = build(
            &task,
            &crate::lattice::circle(12).unwrap(),
            RadialSchedule {
                epsilon: 0.25,
                max_radius: 2.0,
            },
        )
        .unwrap();
        let b = build(
            &task,
            &crate::lattice::circle(6).unwrap(),
            RadialSchedule {
                epsilon: 0.25,
                max_radius: 2.0,
            },
        )
        .unwrap();
        assert!(matches!(
            SmoothBoundary::fit(&a.cells.as_ref(), &b.rays.view(), 2.0),
            Err(SmoothError::Mismatch { .. })
        ));
    }
}
