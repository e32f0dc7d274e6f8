//! Which cells to split: by width and corner disagreement, or, given the error density the
//! database will serve, by the probability mass of the band where their verdict is uncertain.

use rayon::prelude::*;

use super::RefineError;
use crate::cells::CellsRef;
use crate::lattice::MAX_DIMS;

/// Per scaled error coordinate, the precision `1 / sigma^2` of the zero-mean Gaussian with
/// standard deviations `sigma` (physical units).
pub(super) fn density_precision(
    meta: &crate::db::Metadata,
    sigma: &[f64],
) -> Result<Vec<f64>, RefineError> {
    let k = meta.error_axes.len();
    if !(sigma.len() == k || sigma.len() == 1) || sigma.iter().any(|s| !s.is_finite() || *s <= 0.0)
    {
        return Err(RefineError::BadParams(format!(
            "the refinement density needs positive, finite standard deviations, one for all \
             or one per error coordinate ({k}), got {sigma:?}"
        )));
    }
    Ok(meta
        .error_axes
        .iter()
        .enumerate()
        .map(|(i, a)| (a.physical_per_lattice_unit / sigma[i.min(sigma.len() - 1)]).powi(2))
        .collect())
}

/// The unit centroid of cell `c`'s corner directions, where a split puts its new direction and
/// where the cell's facet sags most (`None` if the corners cancel out).
fn corner_centroid(view: &CellsRef<'_>, c: usize) -> Option<[f64; MAX_DIMS]> {
    let k = view.dims;
    let mut u = [0.0f64; MAX_DIMS];
    for &i in view.cell_corners(c).iter() {
        for (x, y) in u[..k].iter_mut().zip(view.direction(i as usize)) {
            *x += y;
        }
    }
    (crate::lattice::normalise(&mut u[..k]) >= 1e-9).then_some(u)
}

/// The probability mass, up to the density's constant factor, of the band of cell `c` where
/// the verdict is uncertain: the cell's solid angle (`|det|` of its corner matrix, which is
/// proportional to it for small cells) times the radial mass `int r^(K-1) p(r u) dr` along
/// its centroid `u` between the lower of the conservative facet (at the centroid, where it
/// sags most) and the nearest corner radius, and the farthest corner radius, each widened by
/// the tolerance. This is the expected misclassified probability the split can remove: a
/// wide band far out in the density's tail costs less than a thin one where the errors are.
fn uncertain_mass(
    view: &CellsRef<'_>,
    c: usize,
    radii: &[f64],
    precision: &[f64],
    tolerance: f64,
    max_radius: f64,
) -> f64 {
    let k = view.dims;
    let corners = view.cell_corners(c);
    let Some(u) = corner_centroid(view, c) else {
        return 0.0;
    };
    let Some(w) = view.cell_weights(c, &u[..k]) else {
        return 0.0;
    };
    let (mut nearest, mut farthest, mut inverse_boundary) = (f64::INFINITY, 0.0f64, 0.0);
    for (row, &i) in corners.iter().enumerate() {
        let d = radii[i as usize];
        nearest = nearest.min(d);
        farthest = farthest.max(d);
        if w[row] > 0.0 {
            inverse_boundary += if d > 0.0 { w[row] / d } else { f64::INFINITY };
        }
    }
    let facet = if inverse_boundary > 0.0 {
        1.0 / inverse_boundary
    } else {
        max_radius
    };
    let lo = (facet.min(nearest) - tolerance).max(0.0);
    let hi = (farthest + tolerance).min(max_radius);
    if hi <= lo {
        return 0.0;
    }
    let q: f64 = u[..k].iter().zip(precision).map(|(x, p)| x * x * p).sum();
    let radial = |r: f64| r.powi(k as i32 - 1) * (-0.5 * q * r * r).exp();
    // Simpson's rule: the integrand is smooth and the band narrow.
    const INTERVALS: usize = 16;
    let h = (hi - lo) / INTERVALS as f64;
    let mut sum = radial(lo) + radial(hi);
    for i in 1..INTERVALS {
        sum += radial(lo + i as f64 * h) * if i % 2 == 1 { 4.0 } else { 2.0 };
    }
    mass_times_angle(sum * h / 3.0, view.corner_determinant(c))
}

fn mass_times_angle(mass: f64, determinant: f64) -> f64 {
    if determinant == 0.0 || !determinant.is_finite() {
        0.0
    } else {
        mass * determinant
    }
}

/// The cells worth splitting, best first, at most `count`: scored by width and corner
/// disagreement, or (given a density's precision) by [`uncertain_mass`].
pub(super) fn choose_cells(
    view: &CellsRef<'_>,
    radii: &[f64],
    precision: Option<&[f64]>,
    tolerance: f64,
    max_radius: f64,
    count: usize,
) -> Vec<usize> {
    let mut scored: Vec<(f64, usize)> = (0..view.len())
        .into_par_iter()
        .filter_map(|c| {
            let corners = view.cell_corners(c);
            let (lo, hi) = corners.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &i| {
                (a.min(radii[i as usize]), b.max(radii[i as usize]))
            });
            let spread = hi - lo;
            let mean =
                corners.iter().map(|&i| radii[i as usize]).sum::<f64>() / corners.len() as f64;
            let mut min_dot = 1.0f64;
            for (a, &i) in corners.iter().enumerate() {
                for &j in &corners[a + 1..] {
                    let dot =
                        crate::lattice::dot(view.direction(i as usize), view.direction(j as usize));
                    min_dot = min_dot.min(dot);
                }
            }
            let angle = min_dot.clamp(-1.0, 1.0).acos();
            if angle * (mean + spread) <= tolerance {
                // Smaller than the tolerance at the boundary: nothing to gain.
                return None;
            }
            // The width of the cell times how much of the sampled radius its boundary may
            // cover: cells are split by size first (an undetected bump or dent can be
            // anywhere), and where the corners disagree the band of guessed verdicts is wider.
            // (Weighting by the corners' mean radius instead refines the bulges and leaves the
            // dents coarse: measured on the 6D star, twice the false positives.)
            let score = match precision {
                None => angle * (max_radius + 2.0 * spread),
                Some(p) => uncertain_mass(view, c, radii, p, tolerance, max_radius),
            };
            Some((score, c))
        })
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    scored.into_iter().take(count).map(|(_, c)| c).collect()
}

/// The new direction splitting cell `c`: its corner centroid, jittered like the lattice's own
/// hull jitter (a centroid can be co-spherical with its neighbours' on symmetric lattices),
/// so the refined hull is simplicial without moving old directions.
pub(super) fn split_direction(view: &CellsRef<'_>, c: usize, n: usize) -> Option<Vec<f64>> {
    let centroid = corner_centroid(view, c)?;
    let mut u = centroid[..view.dims].to_vec();
    for (i, x) in u.iter_mut().enumerate() {
        *x += crate::cells::HULL_JITTER * crate::cells::jitter_value((n + c) as u64 * 8 + i as u64);
    }
    crate::lattice::normalise(&mut u);
    Some(u)
}
