//! Owen-scrambled Sobol points (`sobol_burley`'s, bit for bit, with the seed's hashes made
//! once per sequence), and how a sample count is laid out in independent replicates.

use sobol_burley::parts::{self, Int4};

use super::{MIN_REPLICATES, POINTS_PER_SEQUENCE};
use crate::lattice::MAX_DIMS;

/// One replicate's scrambled Sobol sequence (Burley's shuffled, Owen-scrambled Sobol, as
/// `sobol_burley::sample_4d` draws it). `sample_4d` hashes the seed into the index shuffle and
/// into each set of four dimensions' scramble on every call, and shuffles the index once per
/// set; those depend on the seed alone, or on the point alone, so they are done once here and
/// once per point, from the crate's own parts in the same order: the same bits as `sample_4d`
/// (a test compares them). With the Sobol sum by table ([`sobol_nibbles`]), the paired
/// quantiles and a diagonal Gaussian's transform by K products, a point costs about a fifth of
/// a 6D prediction on top of it, most of that the scramble's multiplies (emulated in SSE2) and
/// the quantiles.
pub(super) struct SobolSequence {
    /// The index shuffle's scramble.
    index_scramble: u32,
    /// Each set of four dimensions' Owen scramble.
    scrambles: [Int4; SOBOL_SETS],
    /// The Sobol sums of every nibble of the index (see [`sobol_nibbles`]).
    nibbles: &'static SobolNibbles,
}

/// Sets of four dimensions a point can need.
const SOBOL_SETS: usize = MAX_DIMS.div_ceil(4);

/// For each set of four dimensions, each of the four nibbles of the 16 index bits that
/// `sobol_burley` reads, and each nibble value: the XOR of that set's direction vectors for the
/// nibble's bits.
type SobolNibbles = [[[[u32; 4]; 16]; 4]; SOBOL_SETS];

/// The unscrambled Sobol point of a (reversed, shuffled) index is the XOR of one direction
/// vector per set bit among its top 16 (`sobol_int4_rev` walks the set bits one at a time).
/// XOR being associative and commutative, four lookups of nibble sums give the same bits; the
/// tables (2 KB) are made once, from `sobol_int4_rev` of each single bit.
fn sobol_nibbles() -> &'static SobolNibbles {
    static TABLES: std::sync::OnceLock<SobolNibbles> = std::sync::OnceLock::new();
    TABLES.get_or_init(|| {
        let mut tables = [[[[0u32; 4]; 16]; 4]; SOBOL_SETS];
        for (set, nibbles) in tables.iter_mut().enumerate() {
            for (nibble, sums) in nibbles.iter_mut().enumerate() {
                for (value, sum) in sums.iter_mut().enumerate() {
                    let mut acc = [0u32; 4];
                    for bit in 0..4 {
                        if value & (8 >> bit) != 0 {
                            let index_bit = 1u32 << (31 - (4 * nibble + bit));
                            let v: [u32; 4] = parts::sobol_int4_rev(index_bit, set as u32).into();
                            for (a, x) in acc.iter_mut().zip(v) {
                                *a ^= x;
                            }
                        }
                    }
                    *sum = acc;
                }
            }
        }
        tables
    })
}

impl SobolSequence {
    pub(super) fn new(seed: u32) -> SobolSequence {
        SobolSequence {
            index_scramble: parts::hash(seed ^ 0x79c68e4a),
            scrambles: std::array::from_fn(|set| {
                let seed: Int4 = [seed.wrapping_mul(0x9c8f2d3b); 4].into();
                let set: Int4 = [set as u32; 4].into();
                parts::hash_int4(
                    seed ^ set ^ [0x912f69ba, 0x174f18ab, 0x691e72ca, 0xb40cc1b8].into(),
                )
            }),
            nibbles: sobol_nibbles(),
        }
    }

    /// Point `index`, each coordinate strictly inside (0, 1).
    #[inline]
    pub(super) fn point(&self, index: usize, u: &mut [f64]) {
        let shuffled = parts::owen_scramble_rev((index as u32).reverse_bits(), self.index_scramble);
        let nibble = |i: usize| (shuffled >> (28 - 4 * i)) as usize & 15;
        for (set, chunk) in u.chunks_mut(4).enumerate() {
            let sums = &self.nibbles[set];
            let sobol = Int4::from(sums[0][nibble(0)])
                ^ Int4::from(sums[1][nibble(1)])
                ^ Int4::from(sums[2][nibble(2)])
                ^ Int4::from(sums[3][nibble(3)]);
            let values = parts::owen_scramble_int4_rev(sobol, self.scrambles[set])
                .reverse_bits()
                .to_f32_norm();
            for (ui, v) in chunk.iter_mut().zip(values) {
                // The values are multiples of 2^-23; the half-step offset keeps 0 out (the
                // normal quantile of 0 is -infinity) and centres each point in its stratum.
                *ui = v as f64 + 0.5 / (1u64 << 23) as f64;
            }
        }
    }
}

pub(super) fn replicate_seed(seed: u32, replicate: usize) -> u32 {
    seed.wrapping_mul(0x9E37_79B9) ^ (replicate as u32).wrapping_mul(0x85EB_CA6B)
}

/// Replicate count and points per replicate for `n` requested points.
pub(super) fn replicate_layout(n: usize) -> (usize, usize) {
    let replicates = MIN_REPLICATES.max(n.div_ceil(POINTS_PER_SEQUENCE));
    let per = n.div_ceil(replicates).max(1);
    (replicates, per)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sequence's points are `sobol_burley::sample_4d`'s, bit for bit, in every dimension
    /// count and for seeds of several replicates, at the first and the last index.
    #[test]
    fn sobol_sequence_is_sample_4d() {
        for seed in [0, 1, 0x7fff_ffff, u32::MAX, replicate_seed(42, 3)] {
            let sequence = SobolSequence::new(seed);
            for index in (0..4096).chain(POINTS_PER_SEQUENCE - 64..POINTS_PER_SEQUENCE) {
                for k in 1..=MAX_DIMS {
                    let mut u = [0.0; MAX_DIMS];
                    sequence.point(index, &mut u[..k]);
                    for (d, &ud) in u[..k].iter().enumerate() {
                        let v = sobol_burley::sample_4d(index as u32, (d / 4) as u32, seed)[d % 4];
                        let expected = v as f64 + 0.5 / (1u64 << 23) as f64;
                        assert_eq!(
                            ud.to_bits(),
                            expected.to_bits(),
                            "seed {seed} index {index} dim {d}"
                        );
                        assert!(ud > 0.0 && ud < 1.0);
                    }
                }
            }
        }
    }
}
