//! The shapes of the suite's success regions, in scaled lattice units, and how each family
//! draws one from a seeded generator.
//!
//! Every shape contains a neighbourhood of the origin (the error-free execution succeeds) and
//! lies mostly inside radius 2, the radius the suite's databases are sampled to.

use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

use super::Family;

/// A success region in scaled units.
#[derive(Debug, Clone)]
pub(super) enum Shape {
    /// `|R^T (s - c) / a| <= 1`: rotated, anisotropic, off-centre.
    Ellipsoid {
        centre: Vec<f64>,
        rotation: Rotation,
        semi_axes: Vec<f64>,
    },
    /// Radius `r0 (1 + a f(R^T u))` along the unit direction `u`, `f` the lobes of
    /// the analytic star's `lobes`.
    Star(Lobed),
    /// A star that fails beyond `inner` on the directions within `half_width` of the
    /// hyperplane normal to `normal`, on the side of `side`: a narrow failure wedge.
    Wedge {
        star: Lobed,
        normal: Vec<f64>,
        side: Vec<f64>,
        half_width: f64,
        inner: f64,
    },
    /// A star that fails beyond `inner` within the angle whose cosine is `cos_angle` of
    /// `axis`: a failure cone.
    Cone {
        star: Lobed,
        axis: Vec<f64>,
        cos_angle: f64,
        inner: f64,
    },
    /// The ball of `radius` without the ball of `hole_radius` around `hole_centre`: rays
    /// through the hole fail in it and succeed behind it (not star-shaped).
    Hole {
        radius: f64,
        hole_centre: Vec<f64>,
        hole_radius: f64,
    },
    /// `|<s, normal>| <= half_thickness` inside the ball of `radius`: a thin slab.
    Slab {
        normal: Vec<f64>,
        half_thickness: f64,
        radius: f64,
    },
    /// A core ball with balls around it: success in any of them (rays can leave the core and
    /// enter a lobe further out).
    Lobes {
        core: f64,
        centres: Vec<Vec<f64>>,
        radius: f64,
    },
    /// `<s, n_i> <= b_i` for every face, inside the ball of `radius`: a polytope with corners.
    Corner {
        normals: Vec<Vec<f64>>,
        offsets: Vec<f64>,
        radius: f64,
    },
    /// Radius `high` on the directions with `<u, first> > 0` and `<u, second> > 0`, `low`
    /// elsewhere: the boundary radius jumps between neighbouring directions.
    Jump {
        first: Vec<f64>,
        second: Vec<f64>,
        low: f64,
        high: f64,
    },
}

/// A lobed star: base radius, amplitude and the rotation of its lobes.
#[derive(Debug, Clone)]
pub(super) struct Lobed {
    base: f64,
    amplitude: f64,
    rotation: Rotation,
}

/// An orthogonal matrix, row-major.
#[derive(Debug, Clone)]
pub(super) struct Rotation {
    dims: usize,
    rows: Vec<f64>,
}

impl Rotation {
    /// A uniformly random rotation: Gram-Schmidt on Gaussian vectors.
    fn random(rng: &mut impl Rng, dims: usize) -> Rotation {
        let mut rows: Vec<Vec<f64>> = Vec::with_capacity(dims);
        while rows.len() < dims {
            let mut v = gaussian_vector(rng, dims);
            for r in &rows {
                let d = dot(&v, r);
                v.iter_mut().zip(r).for_each(|(x, y)| *x -= d * y);
            }
            let n = norm(&v);
            if n > 1e-6 {
                rows.push(v.iter().map(|x| x / n).collect());
            }
        }
        Rotation {
            dims,
            rows: rows.concat(),
        }
    }

    /// `R^T x`: the coordinates of `x` in the rotated frame.
    fn apply_transposed(&self, x: &[f64], out: &mut [f64]) {
        for (i, o) in out.iter_mut().enumerate().take(self.dims) {
            *o = dot(&self.rows[i * self.dims..(i + 1) * self.dims], x);
        }
    }

    /// `R x`.
    fn apply(&self, x: &[f64]) -> Vec<f64> {
        (0..self.dims)
            .map(|j| {
                (0..self.dims)
                    .map(|i| self.rows[i * self.dims + j] * x[i])
                    .sum()
            })
            .collect()
    }

    /// Whether `s` lies in the ellipsoid of `semi_axes` along this rotation's axes around
    /// `centre`.
    fn inside_ellipsoid(&self, s: &[f64], centre: &[f64], semi_axes: &[f64]) -> bool {
        let d: Vec<f64> = s.iter().zip(centre).map(|(x, c)| x - c).collect();
        let mut v = [0.0; crate::lattice::MAX_DIMS];
        self.apply_transposed(&d, &mut v[..s.len()]);
        let q: f64 = v.iter().zip(semi_axes).map(|(x, a)| (x / a).powi(2)).sum();
        q <= 1.0
    }

    /// Every entry, for the record.
    pub(super) fn entries(&self) -> &[f64] {
        &self.rows
    }
}

impl Lobed {
    fn draw(rng: &mut impl Rng, dims: usize) -> Lobed {
        Lobed {
            base: rng.gen_range(0.9..1.3),
            amplitude: rng.gen_range(0.2..0.45),
            rotation: Rotation::random(rng, dims),
        }
    }

    /// The boundary radius along the unit direction `u`.
    fn radius(&self, u: &[f64]) -> f64 {
        let mut v = [0.0; crate::lattice::MAX_DIMS];
        self.rotation.apply_transposed(u, &mut v[..u.len()]);
        self.base * (1.0 + self.amplitude * crate::subtask::analytic::lobes(&v[..u.len()]))
    }

    /// Every number, for the record.
    fn numbers(&self, out: &mut Vec<f64>) {
        out.extend([self.base, self.amplitude]);
        out.extend_from_slice(self.rotation.entries());
    }
}

fn gaussian_vector(rng: &mut impl Rng, dims: usize) -> Vec<f64> {
    (0..dims).map(|_| StandardNormal.sample(rng)).collect()
}

fn unit_vector(rng: &mut impl Rng, dims: usize) -> Vec<f64> {
    loop {
        let v = gaussian_vector(rng, dims);
        let n = norm(&v);
        if n > 1e-6 {
            return v.iter().map(|x| x / n).collect();
        }
    }
}

/// A unit vector orthogonal to the unit vector `to`.
fn orthogonal_unit(rng: &mut impl Rng, to: &[f64]) -> Vec<f64> {
    loop {
        let mut v = gaussian_vector(rng, to.len());
        let d = dot(&v, to);
        v.iter_mut().zip(to).for_each(|(x, y)| *x -= d * y);
        let n = norm(&v);
        if n > 1e-3 {
            return v.iter().map(|x| x / n).collect();
        }
    }
}

pub(super) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

fn distance_squared(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

impl Shape {
    /// One instance of `family` in `dims` dimensions from the generator.
    pub(super) fn draw(family: Family, dims: usize, rng: &mut impl Rng) -> Shape {
        match family {
            Family::Ellipsoid => draw_ellipsoid(rng, dims),
            Family::Star => Shape::Star(Lobed::draw(rng, dims)),
            Family::Wedge => draw_wedge(rng, dims),
            Family::Cone => draw_cone(rng, dims),
            Family::Hole => draw_hole(rng, dims),
            Family::Slab => Shape::Slab {
                normal: unit_vector(rng, dims),
                half_thickness: rng.gen_range(0.25..0.45),
                radius: rng.gen_range(1.4..1.8),
            },
            Family::Lobes => draw_lobes(rng, dims),
            Family::Corner => {
                let faces = 2 * dims + 2;
                Shape::Corner {
                    normals: (0..faces).map(|_| unit_vector(rng, dims)).collect(),
                    offsets: (0..faces).map(|_| rng.gen_range(0.7..1.5)).collect(),
                    radius: 1.9,
                }
            }
            Family::Jump => {
                let first = unit_vector(rng, dims);
                Shape::Jump {
                    second: orthogonal_unit(rng, &first),
                    first,
                    low: rng.gen_range(0.6..0.9),
                    high: rng.gen_range(1.3..1.7),
                }
            }
        }
    }

    /// Whether the scaled error `s` succeeds.
    pub(super) fn inside(&self, s: &[f64]) -> bool {
        let r = norm(s);
        let mut unit = [0.0; crate::lattice::MAX_DIMS];
        let u = &mut unit[..s.len()];
        if r > 0.0 {
            u.iter_mut().zip(s).for_each(|(x, y)| *x = y / r);
        }
        let u = &*u;
        // Beyond the star, or in the failure set of a wedge or cone (beyond its inner radius).
        let star = |star: &Lobed, fails: bool| r == 0.0 || (r <= star.radius(u) && !fails);
        match self {
            Shape::Ellipsoid {
                centre,
                rotation,
                semi_axes,
            } => rotation.inside_ellipsoid(s, centre, semi_axes),
            Shape::Star(lobed) => star(lobed, false),
            Shape::Wedge {
                star: lobed,
                normal,
                side,
                half_width,
                inner,
            } => {
                let in_wedge = dot(u, normal).abs() <= *half_width && dot(u, side) >= 0.0;
                star(lobed, in_wedge && r > *inner)
            }
            Shape::Cone {
                star: lobed,
                axis,
                cos_angle,
                inner,
            } => star(lobed, dot(u, axis) >= *cos_angle && r > *inner),
            Shape::Hole {
                radius,
                hole_centre,
                hole_radius,
            } => r <= *radius && distance_squared(s, hole_centre) > hole_radius * hole_radius,
            Shape::Slab {
                normal,
                half_thickness,
                radius,
            } => r <= *radius && dot(s, normal).abs() <= *half_thickness,
            Shape::Lobes {
                core,
                centres,
                radius,
            } => {
                r <= *core
                    || centres
                        .iter()
                        .any(|c| distance_squared(s, c) <= radius * radius)
            }
            Shape::Corner {
                normals,
                offsets,
                radius,
            } => r <= *radius && normals.iter().zip(offsets).all(|(n, b)| dot(s, n) <= *b),
            Shape::Jump {
                first,
                second,
                low,
                high,
            } => {
                r <= if dot(u, first) > 0.0 && dot(u, second) > 0.0 {
                    *high
                } else {
                    *low
                }
            }
        }
    }

    /// Every number that defines the shape, in a fixed order (the record's checksum is taken
    /// over their bits).
    pub(super) fn numbers(&self) -> Vec<f64> {
        let mut out = Vec::new();
        match self {
            Shape::Ellipsoid {
                centre,
                rotation,
                semi_axes,
            } => out.extend(centre.iter().chain(rotation.entries()).chain(semi_axes)),
            Shape::Star(star) => star.numbers(&mut out),
            Shape::Wedge {
                star,
                normal,
                side,
                half_width,
                inner,
            } => {
                star.numbers(&mut out);
                out.extend(normal.iter().chain(side).chain([half_width, inner]));
            }
            Shape::Cone {
                star,
                axis,
                cos_angle,
                inner,
            } => {
                star.numbers(&mut out);
                out.extend(axis.iter().chain([cos_angle, inner]));
            }
            Shape::Hole {
                radius,
                hole_centre,
                hole_radius,
            } => out.extend(hole_centre.iter().chain([radius, hole_radius])),
            Shape::Slab {
                normal,
                half_thickness,
                radius,
            } => out.extend(normal.iter().chain([half_thickness, radius])),
            Shape::Lobes {
                core,
                centres,
                radius,
            } => out.extend([core, radius].into_iter().chain(centres.iter().flatten())),
            Shape::Corner {
                normals,
                offsets,
                radius,
            } => out.extend(normals.iter().flatten().chain(offsets).chain([radius])),
            Shape::Jump {
                first,
                second,
                low,
                high,
            } => out.extend(first.iter().chain(second).chain([low, high])),
        }
        out
    }
}

fn draw_ellipsoid(rng: &mut impl Rng, dims: usize) -> Shape {
    let semi_axes: Vec<f64> = (0..dims).map(|_| rng.gen_range(0.5..1.7)).collect();
    let rotation = Rotation::random(rng, dims);
    // Off-centre by at most 0.3 semi-axes per axis: the origin stays well inside.
    let offset: Vec<f64> = semi_axes
        .iter()
        .map(|a| a * rng.gen_range(-0.3..0.3))
        .collect();
    Shape::Ellipsoid {
        centre: rotation.apply(&offset),
        rotation,
        semi_axes,
    }
}

fn draw_wedge(rng: &mut impl Rng, dims: usize) -> Shape {
    let star = Lobed::draw(rng, dims);
    let normal = unit_vector(rng, dims);
    let side = orthogonal_unit(rng, &normal);
    let inner = star.base * rng.gen_range(0.3..0.6);
    Shape::Wedge {
        star,
        normal,
        side,
        half_width: rng.gen_range(0.06..0.15),
        inner,
    }
}

fn draw_cone(rng: &mut impl Rng, dims: usize) -> Shape {
    let star = Lobed::draw(rng, dims);
    let angle: f64 = rng.gen_range(35.0f64..50.0).to_radians();
    let inner = star.base * rng.gen_range(0.3..0.6);
    Shape::Cone {
        star,
        axis: unit_vector(rng, dims),
        cos_angle: angle.cos(),
        inner,
    }
}

fn draw_hole(rng: &mut impl Rng, dims: usize) -> Shape {
    let radius: f64 = rng.gen_range(1.3..1.7);
    let hole_radius = radius * rng.gen_range(0.2..0.32);
    let distance = (radius * rng.gen_range(0.45..0.75)).max(hole_radius + 0.15);
    let direction = unit_vector(rng, dims);
    Shape::Hole {
        radius,
        hole_centre: direction.iter().map(|x| x * distance).collect(),
        hole_radius,
    }
}

fn draw_lobes(rng: &mut impl Rng, dims: usize) -> Shape {
    let count = rng.gen_range(2..=4);
    let centres = (0..count)
        .map(|_| {
            let d = rng.gen_range(0.8..1.1);
            unit_vector(rng, dims).iter().map(|x| x * d).collect()
        })
        .collect();
    Shape::Lobes {
        core: rng.gen_range(0.5..0.7),
        centres,
        radius: rng.gen_range(0.45..0.65),
    }
}
