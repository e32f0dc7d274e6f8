//! The standard normal quantile (Wichura's AS 241), alone and two at a time.

use wide::f64x2;

/// Coefficients of Wichura's AS 241 (PPND16), highest power first: numerator and denominator
/// of the central region (|p - 1/2| <= 0.425), the near tail (r <= 5) and the far tail.
#[allow(clippy::excessive_precision)]
const AS241: [[f64; 8]; 6] = [
    [
        2509.0809287301226727,
        33430.575583588128105,
        67265.770927008700853,
        45921.953931549871457,
        13731.693765509461125,
        1971.5909503065514427,
        133.14166789178437745,
        3.387132872796366608,
    ],
    [
        5226.495278852545925,
        28729.085735721942674,
        39307.89580009271061,
        21213.794301586595867,
        5394.1960214247511077,
        687.1870074920579083,
        42.313330701600911252,
        1.0,
    ],
    [
        7.7454501427834140764e-4,
        0.0227238449892691845833,
        0.24178072517745061177,
        1.27045825245236838258,
        3.64784832476320460504,
        5.7694972214606914055,
        4.6303378461565452959,
        1.42343711074968357734,
    ],
    [
        1.05075007164441684324e-9,
        5.475938084995344946e-4,
        0.0151986665636164571966,
        0.14810397642748007459,
        0.68976733498510000455,
        1.6763848301838038494,
        2.05319162663775882187,
        1.0,
    ],
    [
        2.01033439929228813265e-7,
        2.71155556874348757815e-5,
        0.0012426609473880784386,
        0.026532189526576123093,
        0.29656057182850489123,
        1.7848265399172913358,
        5.4637849111641143699,
        6.6579046435011037772,
    ],
    [
        2.04426310338993978564e-15,
        1.4215117583164458887e-7,
        1.8463183175100546818e-5,
        7.868691311456132591e-4,
        0.0148753612908506148525,
        0.13692988092273580531,
        0.59983220655588793769,
        1.0,
    ],
];

/// `sum c_i x^(7-i)` by Horner's rule.
#[inline]
fn horner(c: &[f64; 8], x: f64) -> f64 {
    c.iter().fold(0.0, |acc, &ci| acc * x + ci)
}

/// The standard normal quantile (inverse CDF) of `p` in (0, 1): Wichura's algorithm AS 241
/// (PPND16, Applied Statistics 37, 1988), accurate to about 1e-16 relative. A few dozen
/// flops, where a general-purpose inverse by root finding costs far more per QMC point.
pub fn normal_quantile(p: f64) -> f64 {
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180625 - q * q;
        return q * horner(&AS241[0], r) / horner(&AS241[1], r);
    }
    let tail = if q < 0.0 { p } else { 1.0 - p };
    if tail <= 0.0 {
        return if q < 0.0 {
            f64::NEG_INFINITY
        } else {
            f64::INFINITY
        };
    }
    let r = (-tail.ln()).sqrt();
    let value = if r <= 5.0 {
        horner(&AS241[2], r - 1.6) / horner(&AS241[3], r - 1.6)
    } else {
        horner(&AS241[4], r - 5.0) / horner(&AS241[5], r - 5.0)
    };
    if q < 0.0 {
        -value
    } else {
        value
    }
}

/// [`normal_quantile`] of each of `p` into `out`, two at a time in f64 lanes where both are in
/// the central region (72 % of the pairs of uniform points): the same operations in the
/// same order, so the same bits (a test compares them). A pair with a tail takes the scalar
/// path for both.
pub(super) fn normal_quantiles(p: &[f64], out: &mut [f64]) {
    let mut pairs = p.chunks_exact(2);
    let mut outs = out.chunks_exact_mut(2);
    for (pair, o) in (&mut pairs).zip(&mut outs) {
        let q = f64x2::from([pair[0], pair[1]]) - f64x2::splat(0.5);
        let [q0, q1] = q.to_array();
        if q0.abs() <= 0.425 && q1.abs() <= 0.425 {
            let r = f64x2::splat(0.180625) - q * q;
            let value = q * horner2(&AS241[0], r) / horner2(&AS241[1], r);
            o.copy_from_slice(&value.to_array());
        } else {
            o[0] = normal_quantile(pair[0]);
            o[1] = normal_quantile(pair[1]);
        }
    }
    for (pi, o) in pairs.remainder().iter().zip(outs.into_remainder()) {
        *o = normal_quantile(*pi);
    }
}

/// [`horner`] in two lanes.
#[inline]
fn horner2(c: &[f64; 8], x: f64x2) -> f64x2 {
    c.iter()
        .fold(f64x2::ZERO, |acc, &ci| acc * x + f64x2::splat(ci))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paired quantiles are the scalar ones, bit for bit, in the central region, both
    /// tails and across the region's edges, for odd and even counts.
    #[test]
    fn paired_quantiles_are_the_scalar_ones() {
        let mut state = 0x2545_F491_4F6C_DD1Du64;
        let mut p: Vec<f64> = (0..20_000)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
            })
            .collect();
        for edge in [0.075f64, 0.925] {
            for ulps in -3i64..=3 {
                p.push(f64::from_bits(edge.to_bits().wrapping_add_signed(ulps)));
            }
        }
        p.extend([
            1e-300,
            1e-20,
            1e-8,
            0.5,
            1.0 - 1e-8,
            1.0 - 1e-16,
            0.074,
            0.926,
        ]);
        for len in [p.len(), p.len() - 1] {
            let mut out = vec![0.0; len];
            normal_quantiles(&p[..len], &mut out);
            for (pi, o) in p[..len].iter().zip(&out) {
                assert_eq!(o.to_bits(), normal_quantile(*pi).to_bits(), "p = {pi:e}");
            }
        }
    }
}
