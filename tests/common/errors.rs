//! Random directions and errors for the tests, and the conversion of scaled (lattice-unit)
//! errors to a subtask's physical units.

use latticedb::db::Database;
use latticedb::subtask::Subtask;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

/// A standard normal sample (rand_distr).
pub fn normal(rng: &mut impl Rng) -> f64 {
    rng.sample(StandardNormal)
}

/// A uniformly random unit direction in `dims` dimensions (a normalised normal vector).
pub fn random_direction(rng: &mut impl Rng, dims: usize) -> Vec<f64> {
    let mut u: Vec<f64> = (0..dims).map(|_| normal(rng)).collect();
    latticedb::lattice::normalise(&mut u);
    u
}

/// A random scaled error in the ball of radius `max_r` (lattice units): a uniform direction and
/// a radius uniform in [0, max_r], so that every radius is tested as often in 6D as in 2D.
pub fn random_in_ball(rng: &mut impl Rng, dims: usize, max_r: f64) -> Vec<f64> {
    let mut v = random_direction(rng, dims);
    let r = rng.gen_range(0.0..max_r);
    v.iter_mut().for_each(|x| *x *= r);
    v
}

/// The physical error of the scaled error `scaled` for `task`.
pub fn to_physical(task: &dyn Subtask, scaled: &[f64]) -> Vec<f64> {
    task.error_axes()
        .iter()
        .zip(scaled)
        .map(|(a, s)| a.to_physical(*s))
        .collect()
}

/// The physical error at scaled radius `r` along the scaled unit direction `u`.
pub fn physical_at(task: &dyn Subtask, u: &[f64], r: f64) -> Vec<f64> {
    task.error_axes()
        .iter()
        .zip(u)
        .map(|(a, x)| a.to_physical(r * x))
        .collect()
}

/// `n` physical errors for `db`, seeded: each coordinate uniform within 4 lattice units, so
/// inside the sampled region of the shipped databases, around it, and (in their corners, or
/// for a small D) beyond it.
pub fn random_errors(db: &Database, n: usize, seed: u64) -> Vec<Vec<f64>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n)
        .map(|_| {
            db.scales()
                .iter()
                .map(|s| s * rng.gen_range(-4.0..4.0))
                .collect()
        })
        .collect()
}
