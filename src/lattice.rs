//! Direction sets on the unit sphere S^(K-1): the hyperspherical lattice of the paper (section 5).
//!
//! Every input error `e_x` is written as a radius times a unit direction (in scaled lattice
//! units, see [`crate::subtask`]). The database samples a finite set of directions densely along
//! their rays, and everything between them is interpolated over the [`crate::cells`] the
//! directions span. How well a set covers the sphere therefore bounds how well any prediction can
//! follow a curved success boundary, which is why the covering radius is measured exactly
//! ([`crate::cells::Cells::covering_radius_rad`]) and several families are offered:
//!
//! - [`lovisolo`]: the paper's construction (Lovisolo and da Silva, 2001), any K and spacing;
//! - [`circle`]: `n` equally spaced angles for K = 2 (the paper's 2D lattices of 6 and 12);
//! - [`icosahedron`] and [`geodesic`]: the icosahedron and its geodesic subdivisions for K = 3
//!   (the paper's 12 and 42 directions).
//!
//! All functions here are pure: no I/O, no randomness, the same output for the same input.

use std::collections::HashMap;
use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

/// Smallest supported error dimension: a direction set on a circle.
pub const MIN_DIMS: usize = 2;
/// Largest supported error dimension. A pose error has six coordinates; eight leaves room for a
/// pose plus two process parameters, and keeps the per-query state in fixed-size stack arrays.
pub const MAX_DIMS: usize = 8;

/// Which construction produced a [`DirectionSet`], with its parameters; recorded in database
/// metadata so a lattice can be rebuilt and compared.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "family", rename_all = "snake_case")]
pub enum Family {
    /// Lovisolo-da Silva with angular spacing `delta_rad`.
    Lovisolo {
        /// Approximate angle between neighbouring directions, in radians.
        delta_rad: f64,
    },
    /// `n` equally spaced directions on the circle (K = 2).
    Circle {
        /// Number of directions.
        n: usize,
    },
    /// The icosahedron (`subdivisions` = 0) and its geodesic subdivisions (K = 3).
    Geodesic {
        /// How many times every triangle was split into four.
        subdivisions: u32,
    },
}

impl Family {
    /// The family's command-line name.
    pub fn name(&self) -> &'static str {
        match self {
            Family::Lovisolo { .. } => "lovisolo",
            Family::Circle { .. } => "circle",
            Family::Geodesic { .. } => "geodesic",
        }
    }
}

/// Why a direction set could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LatticeError {
    /// The error dimension is outside what the library supports.
    #[error(
        "error dimension {dims} is not supported: it must be between {MIN_DIMS} and {MAX_DIMS}"
    )]
    UnsupportedDims {
        /// The dimension asked for.
        dims: usize,
    },
    /// The family only exists in one dimension.
    #[error("the {family} family exists only for {expected} dimensions, not {dims}")]
    WrongDimsForFamily {
        /// Family name.
        family: &'static str,
        /// The dimension the family needs.
        expected: usize,
        /// The dimension asked for.
        dims: usize,
    },
    /// The spacing is not a finite positive angle that yields a usable set.
    #[error(
        "lattice spacing delta = {delta:?} rad is invalid: it must be finite, > 0 and at most pi"
    )]
    BadDelta {
        /// The spacing asked for.
        delta: f64,
    },
    /// Too few directions to span the sphere with cells.
    #[error("{count} directions cannot cover the sphere in {dims} dimensions (at least {minimum} needed)")]
    TooFew {
        /// Directions asked for or produced.
        count: usize,
        /// Dimension.
        dims: usize,
        /// The fewest directions that can surround the origin (K + 1).
        minimum: usize,
    },
    /// The family cannot produce exactly that many directions.
    #[error("the {family} family has no set of exactly {count} directions; nearest: {suggestion}")]
    NoSuchCount {
        /// Family name.
        family: &'static str,
        /// Count asked for.
        count: usize,
        /// What it can produce instead.
        suggestion: String,
    },
    /// The set would be too large to be useful (memory of the cells grows fast with K).
    #[error("{}", too_many(*count, *limit))]
    TooMany {
        /// Directions the parameters would give; `limit + 1` when counting stopped there (a
        /// Lovisolo spacing: see [`lovisolo_count`]).
        count: usize,
        /// The limit.
        limit: usize,
    },
}

/// [`LatticeError::TooMany`]'s message: a count of `limit + 1` is where counting stopped, not
/// the set's size.
fn too_many(count: usize, limit: usize) -> String {
    if count > limit + 1 {
        format!("{count} directions exceed the limit of {limit}: choose a coarser lattice")
    } else {
        format!("more than {limit} directions, the limit: choose a coarser lattice")
    }
}

/// The largest direction set built: the 6D hull of ~10^4 directions already has ~10^6 cells.
pub const MAX_DIRECTIONS: usize = 20_000;

/// A finite set of unit vectors in K dimensions, stored row-major (`count * dims` values).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DirectionSet {
    dims: usize,
    family: Family,
    coords: Vec<f64>,
}

impl DirectionSet {
    /// Wraps explicit unit vectors (row-major), normalising each. Used for lattices that come
    /// from a file or from refinement, where no construction rule applies.
    pub fn from_rows(
        dims: usize,
        family: Family,
        mut coords: Vec<f64>,
    ) -> Result<Self, LatticeError> {
        check_dims(dims)?;
        assert_eq!(
            coords.len() % dims,
            0,
            "coordinate count must be a multiple of dims"
        );
        for row in coords.chunks_exact_mut(dims) {
            normalise(row);
        }
        Ok(DirectionSet {
            dims,
            family,
            coords,
        })
    }

    /// The error dimension K.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Number of directions.
    pub fn len(&self) -> usize {
        self.coords.len() / self.dims
    }

    /// Whether the set is empty (never true for a set built by this module).
    pub fn is_empty(&self) -> bool {
        self.coords.is_empty()
    }

    /// The construction and its parameters.
    pub fn family(&self) -> Family {
        self.family
    }

    /// Direction `i` as a K-slice.
    pub fn direction(&self, i: usize) -> &[f64] {
        &self.coords[i * self.dims..(i + 1) * self.dims]
    }

    /// All coordinates, row-major.
    pub fn coords(&self) -> &[f64] {
        &self.coords
    }

    /// Iterates over the directions.
    pub fn iter(&self) -> impl ExactSizeIterator<Item = &[f64]> + '_ {
        self.coords.chunks_exact(self.dims)
    }

    /// The smallest angle between two distinct directions, in radians (O(N^2); for reporting).
    pub fn min_neighbour_angle_rad(&self) -> f64 {
        let n = self.len();
        let mut best = f64::INFINITY;
        for i in 0..n {
            for j in (i + 1)..n {
                best = best.min(angle_between(self.direction(i), self.direction(j)));
            }
        }
        best
    }

    /// Index of the direction closest to `u` (largest dot product; O(N K)).
    pub fn nearest(&self, u: &[f64]) -> usize {
        nearest_row(&self.coords, self.dims, u)
    }
}

/// Index of the row of `coords` (row-major unit vectors of length `dims`) with the largest dot
/// product with `u`: the nearest direction. O(N K); for set-up and tests, not for queries.
pub fn nearest_row(coords: &[f64], dims: usize, u: &[f64]) -> usize {
    let mut best = (f64::NEG_INFINITY, 0);
    for (i, d) in coords.chunks_exact(dims).enumerate() {
        let dot = dot(d, u);
        if dot > best.0 {
            best = (dot, i);
        }
    }
    best.1
}

fn check_dims(dims: usize) -> Result<(), LatticeError> {
    if (MIN_DIMS..=MAX_DIMS).contains(&dims) {
        Ok(())
    } else {
        Err(LatticeError::UnsupportedDims { dims })
    }
}

/// Dot product of two equally long slices.
#[inline]
pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// Scales `v` to unit length in place and returns its former length.
pub fn normalise(v: &mut [f64]) -> f64 {
    let norm = dot(v, v).sqrt();
    if norm > 0.0 {
        v.iter_mut().for_each(|x| *x /= norm);
    }
    norm
}

/// The angle between two unit vectors, robust near 0 and pi (atan2 of |a x b| and a.b).
pub fn angle_between(a: &[f64], b: &[f64]) -> f64 {
    let c = dot(a, b);
    // |a - c b|^2 = 1 - c^2 but without the cancellation of the latter near |c| = 1.
    let s: f64 = a
        .iter()
        .zip(b)
        .map(|(x, y)| (x - c * y).powi(2))
        .sum::<f64>()
        .sqrt();
    s.atan2(c)
}

/// The number of directions [`lovisolo`] gives for `dims` and `delta_rad`, without building them;
/// counting stops at `MAX_DIRECTIONS + 1`, so that a very fine spacing is refused quickly.
pub fn lovisolo_count(dims: usize, delta_rad: f64) -> Result<usize, LatticeError> {
    check_dims(dims)?;
    check_delta(delta_rad)?;
    let mut count = 0usize;
    let mut angles = vec![0.0; dims - 1];
    visit_lovisolo(dims, delta_rad, 0, 1.0, &mut angles, &mut |_| {
        count += 1;
        count <= MAX_DIRECTIONS
    });
    Ok(count)
}

fn check_delta(delta: f64) -> Result<(), LatticeError> {
    if delta.is_finite() && delta > 0.0 && delta <= PI {
        Ok(())
    } else {
        Err(LatticeError::BadDelta { delta })
    }
}

/// The paper's lattice (Lovisolo and da Silva, 2001) in `dims` dimensions with spacing `delta_rad`.
///
/// Spherical coordinates `u_1 = cos t_1`, `u_k = cos t_k prod_{j<k} sin t_j`,
/// `u_K = prod_{j<K} sin t_j`; angles `t_1 .. t_{K-2}` range over `[0, pi)`, the last over
/// `[0, 2 pi)`. The step at level k is `delta / prod_{j<k} sin t_j`, not adjusted to divide the
/// range, and samples sit at half-step offsets (`t = d/2, 3d/2, ...` while `t < range`), so there
/// are no poles and no duplicates. This is the one reading of the paper's rule, among hundreds
/// tried, that reproduces its 6D counts (98 directions at delta 0.8, 1004 at 0.5); see
/// docs/method.md, "The lattice".
pub fn lovisolo(dims: usize, delta_rad: f64) -> Result<DirectionSet, LatticeError> {
    let count = lovisolo_count(dims, delta_rad)?;
    if count > MAX_DIRECTIONS {
        return Err(LatticeError::TooMany {
            count,
            limit: MAX_DIRECTIONS,
        });
    }
    if count < dims + 1 {
        return Err(LatticeError::TooFew {
            count,
            dims,
            minimum: dims + 1,
        });
    }
    let mut coords = Vec::with_capacity(count * dims);
    let mut angles = vec![0.0; dims - 1];
    visit_lovisolo(dims, delta_rad, 0, 1.0, &mut angles, &mut |t| {
        push_spherical(&mut coords, t);
        true
    });
    Ok(DirectionSet {
        dims,
        family: Family::Lovisolo { delta_rad },
        coords,
    })
}

/// Walks the lattice's angle tuples depth first; `visit` returns false to stop early.
fn visit_lovisolo(
    dims: usize,
    delta: f64,
    level: usize,
    sin_product: f64,
    angles: &mut [f64],
    visit: &mut dyn FnMut(&[f64]) -> bool,
) -> bool {
    let last = level == dims - 2;
    let range = if last { 2.0 * PI } else { PI };
    let step = delta / sin_product;
    let mut i = 0usize;
    loop {
        let t = (i as f64 + 0.5) * step;
        if t >= range {
            return true;
        }
        angles[level] = t;
        let keep_going = if last {
            visit(angles)
        } else {
            visit_lovisolo(dims, delta, level + 1, sin_product * t.sin(), angles, visit)
        };
        if !keep_going {
            return false;
        }
        i += 1;
    }
}

/// Appends the unit vector with spherical angles `t` (K-1 of them).
fn push_spherical(coords: &mut Vec<f64>, t: &[f64]) {
    let mut sin_product = 1.0;
    for angle in t {
        coords.push(angle.cos() * sin_product);
        sin_product *= angle.sin();
    }
    coords.push(sin_product);
}

/// The Lovisolo lattice with a count as close as possible to `target`: the largest spacing
/// (on a 1e-4 rad grid searched by bisection) whose count reaches `target`.
///
/// Counts are not strictly monotone in delta, so the result may differ from `target`; callers
/// report the count actually obtained.
pub fn lovisolo_with_count(dims: usize, target: usize) -> Result<DirectionSet, LatticeError> {
    check_dims(dims)?;
    if target < dims + 1 {
        return Err(LatticeError::TooFew {
            count: target,
            dims,
            minimum: dims + 1,
        });
    }
    if target > MAX_DIRECTIONS {
        return Err(LatticeError::TooMany {
            count: target,
            limit: MAX_DIRECTIONS,
        });
    }
    // Invariant: count(lo) >= target > count(hi) (pi gives very few directions).
    let (mut lo, mut hi) = (1e-3_f64, PI);
    if lovisolo_count(dims, lo)? < target {
        return Err(LatticeError::TooMany {
            count: target,
            limit: MAX_DIRECTIONS,
        });
    }
    while hi - lo > 1e-4 {
        let mid = 0.5 * (lo + hi);
        if lovisolo_count(dims, mid)? >= target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    // Prefer a round spacing when it gives the same count (0.8 rather than 0.80007).
    let rounded = (lo * 1e3).round() / 1e3;
    let delta = if lovisolo_count(dims, rounded)? == lovisolo_count(dims, lo)? {
        rounded
    } else {
        lo
    };
    lovisolo(dims, delta)
}

/// `n` equally spaced directions on the circle, at angles `2 pi j / n`, j = 0..n (paper section 5).
pub fn circle(n: usize) -> Result<DirectionSet, LatticeError> {
    if n < 3 {
        return Err(LatticeError::TooFew {
            count: n,
            dims: 2,
            minimum: 3,
        });
    }
    if n > MAX_DIRECTIONS {
        return Err(LatticeError::TooMany {
            count: n,
            limit: MAX_DIRECTIONS,
        });
    }
    let mut coords = Vec::with_capacity(2 * n);
    for j in 0..n {
        let a = 2.0 * PI * j as f64 / n as f64;
        coords.extend_from_slice(&[a.cos(), a.sin()]);
    }
    Ok(DirectionSet {
        dims: 2,
        family: Family::Circle { n },
        coords,
    })
}

/// The 12 vertices of the icosahedron, the best-covering 12-point set on S^2.
pub fn icosahedron() -> DirectionSet {
    geodesic(0).expect("the icosahedron is always buildable")
}

/// Number of directions of the geodesic sphere with `subdivisions` levels: 10 * 4^s + 2.
pub fn geodesic_count(subdivisions: u32) -> usize {
    10 * 4usize.pow(subdivisions) + 2
}

/// The icosahedron with every triangle split `subdivisions` times into four, the new vertices
/// pushed out to the sphere: 12, 42, 162, 642, ... directions (the paper's 3D lattices are the
/// first two).
pub fn geodesic(subdivisions: u32) -> Result<DirectionSet, LatticeError> {
    let count = 10usize
        .saturating_mul(4usize.saturating_pow(subdivisions))
        .saturating_add(2);
    if count > MAX_DIRECTIONS {
        return Err(LatticeError::TooMany {
            count,
            limit: MAX_DIRECTIONS,
        });
    }
    let phi = (1.0 + 5f64.sqrt()) / 2.0;
    let mut points: Vec<[f64; 3]> = Vec::with_capacity(count);
    for &a in &[-1.0, 1.0] {
        for &b in &[-phi, phi] {
            points.push([0.0, a, b]);
            points.push([a, b, 0.0]);
            points.push([b, 0.0, a]);
        }
    }
    for p in &mut points {
        normalise(p);
    }
    // Faces: the 20 triples whose three pairwise distances are all the edge length.
    let edge = {
        let mut best = f64::INFINITY;
        for i in 1..12 {
            best = best.min(dist2(&points[0], &points[i]));
        }
        best
    };
    let is_edge = |a: &[f64; 3], b: &[f64; 3]| (dist2(a, b) - edge).abs() < 1e-9;
    let mut faces = Vec::with_capacity(20);
    for i in 0..12 {
        for j in (i + 1)..12 {
            for k in (j + 1)..12 {
                if is_edge(&points[i], &points[j])
                    && is_edge(&points[j], &points[k])
                    && is_edge(&points[i], &points[k])
                {
                    faces.push([i, j, k]);
                }
            }
        }
    }
    debug_assert_eq!(faces.len(), 20);
    for _ in 0..subdivisions {
        let mut midpoints: HashMap<(usize, usize), usize> = HashMap::new();
        let mut midpoint = |a: usize, b: usize, points: &mut Vec<[f64; 3]>| -> usize {
            let key = (a.min(b), a.max(b));
            *midpoints.entry(key).or_insert_with(|| {
                let mut m = [0.0; 3];
                for d in 0..3 {
                    m[d] = points[a][d] + points[b][d];
                }
                normalise(&mut m);
                points.push(m);
                points.len() - 1
            })
        };
        let mut next = Vec::with_capacity(faces.len() * 4);
        for &[a, b, c] in &faces {
            let ab = midpoint(a, b, &mut points);
            let bc = midpoint(b, c, &mut points);
            let ca = midpoint(c, a, &mut points);
            next.extend_from_slice(&[[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]);
        }
        faces = next;
    }
    let coords = points.iter().flat_map(|p| p.iter().copied()).collect();
    Ok(DirectionSet {
        dims: 3,
        family: Family::Geodesic { subdivisions },
        coords,
    })
}

fn dist2(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

/// Builds the direction set of `family` in `dims` dimensions, checking that they fit together.
pub fn build(dims: usize, family: Family) -> Result<DirectionSet, LatticeError> {
    check_dims(dims)?;
    match family {
        Family::Lovisolo { delta_rad } => lovisolo(dims, delta_rad),
        Family::Circle { n } => {
            if dims != 2 {
                return Err(LatticeError::WrongDimsForFamily {
                    family: "circle",
                    expected: 2,
                    dims,
                });
            }
            circle(n)
        }
        Family::Geodesic { subdivisions } => {
            if dims != 3 {
                return Err(LatticeError::WrongDimsForFamily {
                    family: "geodesic",
                    expected: 3,
                    dims,
                });
            }
            geodesic(subdivisions)
        }
    }
}

/// The geodesic subdivision level with exactly `count` directions, or an error naming the
/// counts that exist.
pub fn geodesic_subdivisions_for(count: usize) -> Result<u32, LatticeError> {
    (0..6)
        .find(|&s| geodesic_count(s) == count)
        .ok_or_else(|| LatticeError::NoSuchCount {
            family: "geodesic",
            count,
            suggestion: (0..5)
                .map(|s| geodesic_count(s).to_string())
                .collect::<Vec<_>>()
                .join(", "),
        })
}
