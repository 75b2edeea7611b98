//! `sin` and `cos` of the joint angles, computed by nop itself.
//!
//! [`sin_cos`] is written in plain IEEE operations (no fused multiply-add,
//! no table, no branch on the value for 0 < |x| ≤ [`LIBM_BEYOND`]), so the same code
//! gives the same bits one angle at a time ([`f64`]) and four at a time in
//! SIMD registers ([`crate::math::lanes::Lanes`]): the batched dynamics stay
//! bit-identical to the scalar ones without calling libm once per lane.
//!
//! Method: `x = k π/2 + r` with `k` the nearest integer to `x · 2/π` and
//! `r = x − k π/2` in three parts of π/2 (Cody–Waite: `k p₁` and `k p₂` exact
//! for |k| < 2²⁰), so |r| ≤ π/4 (plus rounding); then the Taylor series of
//! `sin r` to r¹⁷ and of `cos r` to r¹⁶ (truncation below 10⁻¹⁸ on |r| ≤ π/4),
//! and the quadrant `k mod 4` swaps and negates them (exact products by 0
//! and ±1). Against libm (`tests::
//! close_to_libm`): within 1 ulp for |x| ≤ 2π and 2 ulp beyond, the same bits
//! for about two thirds of the angles. Beyond |x| = [`LIBM_BEYOND`] (and for
//! inf and NaN) it is libm's; sin(±0) = ±0.

use std::f64::consts::FRAC_2_PI;

use crate::math::real::Real;

/// Beyond this |x| the result is libm's `sin_cos` (the reduction above is exact only up to |k| < 2²⁰).
pub const LIBM_BEYOND: f64 = 1.0e5;

/// 1.5 · 2⁵²: adding and subtracting it rounds a |y| < 2⁵¹ to the nearest integer (ties to even).
const ROUND: f64 = 6755399441055744.0;
/// π/2 = P1 + P2 + P3 to 10⁻³⁷; P1 and P2 have 33 significant bits.
const P1: f64 = 1.5707963267341256;
const P2: f64 = 6.077100506303966e-11;
const P3: f64 = 2.0222662487959506e-21;
/// (−1)ⁿ/(2n+1)!, n = 1..8.
const S: [f64; 8] = [
    -0.16666666666666666,
    0.008333333333333333,
    -0.0001984126984126984,
    2.7557319223985893e-06,
    -2.505210838544172e-08,
    1.6059043836821613e-10,
    -7.647163731819816e-13,
    2.8114572543455206e-15,
];
/// (−1)ⁿ/(2n)!, n = 2..8.
const C: [f64; 7] = [
    0.041666666666666664,
    -0.001388888888888889,
    2.48015873015873e-05,
    -2.755731922398589e-07,
    2.08767569878681e-09,
    -1.1470745597729725e-11,
    4.779477332387385e-14,
];

/// `(sin x, cos x)`; see the [module doc](self).
#[inline(always)]
pub fn sin_cos(x: f64) -> (f64, f64) {
    if exceptional_at(x) {
        return exceptional(x);
    }
    sin_cos_reduced(x)
}

/// ±0 (sin(±0) = ±0: the series' sum below would give +0 for −0), and libm's
/// beyond [`LIBM_BEYOND`], inf and NaN.
#[cold]
#[inline(never)]
fn exceptional(x: f64) -> (f64, f64) {
    if x == 0.0 {
        (x, 1.0)
    } else {
        f64::sin_cos(x)
    }
}

/// Whether [`sin_cos`] takes its exceptional path at `x` (not [`sin_cos_reduced`]).
#[inline(always)]
pub(crate) fn exceptional_at(x: f64) -> bool {
    x.abs() > LIBM_BEYOND || x.is_nan() || x == 0.0
}

/// [`sin_cos`] for 0 < |x| ≤ [`LIBM_BEYOND`], generic over the scalar: only
/// adds, multiplies and `abs`, no branch, so [`crate::math::lanes::Lanes`] runs it
/// in SIMD registers with lane j's bits those of the f64 call.
#[inline(always)]
pub(crate) fn sin_cos_reduced<T: Real>(x: T) -> (T, T) {
    let c = T::splat;
    let round = c(ROUND);
    let k = (x * c(FRAC_2_PI) + round) - round;
    let r = ((x - k * c(P1)) - k * c(P2)) - k * c(P3);
    let z = r * r;
    // The series in z by Estrin's scheme (a shorter chain of dependent operations than Horner's).
    let (z2, z4) = (z * z, (z * z) * (z * z));
    let ps = (c(S[0]) + c(S[1]) * z + z2 * (c(S[2]) + c(S[3]) * z)) + z4 * ((c(S[4]) + c(S[5]) * z) + z2 * (c(S[6]) + c(S[7]) * z));
    let pc = (c(C[0]) + c(C[1]) * z + z2 * (c(C[2]) + c(C[3]) * z)) + z4 * ((c(C[4]) + c(C[5]) * z) + z2 * c(C[6]));
    let sin_r = r + (z * r) * ps;
    // 1 − z/2 rounded, plus its rounding error (exact) with the rest of the series.
    let hz = c(0.5) * z;
    let w = T::one() - hz;
    let cos_r = w + (((T::one() - w) - hz) + z2 * pc);
    // x = q π/2 + r with q = k − 4·round(k/4) ∈ {−2, −1, 0, 1, 2} (±2 the same quadrant):
    // sin x = a sin r + b cos r and cos x = a cos r − b sin r with a = cos(qπ/2) = 1 − |q| and
    // b = sin(qπ/2) = q (2 − |q|), each 0 or ±1, so every product and sum below is exact (up
    // to the sign of a zero result, which needs x = 0: not here).
    let q = k - c(4.0) * ((k * c(0.25) + round) - round);
    let qa = q.abs();
    let a = T::one() - qa;
    let b = q * (c(2.0) - qa);
    (a * sin_r + b * cos_r, a * cos_r - b * sin_r)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place between two finite doubles of one sign.
    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        let key = |v: f64| {
            let bits = v.to_bits() as i64;
            if bits < 0 {
                i64::MIN - bits
            } else {
                bits
            }
        };
        key(a).abs_diff(key(b))
    }

    #[test]
    fn close_to_libm() {
        // Dense over the joint range, sparse out to the limit, and the quadrant boundaries.
        let mut xs: Vec<f64> = (-200_000..=200_000).map(|i| i as f64 * 5e-5).collect();
        xs.extend((0..100_000).map(|i| (i as f64 * 0.7310585786300049).powi(2) % LIBM_BEYOND));
        for k in -1000..=1000 {
            let b = k as f64 * std::f64::consts::FRAC_PI_4;
            xs.extend([b, b.next_up(), b.next_down(), -b]);
        }
        xs.extend([1e-300, -1e-300, 5e-324, 1e-8, LIBM_BEYOND, -LIBM_BEYOND, 0.5 * std::f64::consts::PI]);
        let (mut worst_s, mut worst_c) = (0, 0);
        for &x in &xs {
            let (s, c) = sin_cos(x);
            let (ls, lc) = x.sin_cos();
            // Near a zero of sin or cos, compare in absolute terms (ulps of 1).
            let us = if ls.abs() < 1e-3 { ((s - ls).abs() / f64::EPSILON) as u64 } else { ulps(s, ls) };
            let uc = if lc.abs() < 1e-3 { ((c - lc).abs() / f64::EPSILON) as u64 } else { ulps(c, lc) };
            let bound = if x.abs() <= 2.0 * std::f64::consts::PI { 1 } else { 2 };
            assert!(us <= bound && uc <= bound, "x = {x:e}: sin {s:e} vs libm {ls:e} ({us} ulp), cos {c:e} vs {lc:e} ({uc} ulp)");
            worst_s = worst_s.max(us);
            worst_c = worst_c.max(uc);
            assert!(s.abs() <= 1.0 && c.abs() <= 1.0);
        }
        // And mostly the same bits as libm's (whose own error is about half an ulp).
        let exact = xs.iter().filter(|x| sin_cos(**x) == x.sin_cos()).count();
        assert!(exact as f64 > 0.6 * xs.len() as f64, "{exact} of {} equal to libm's", xs.len());
        eprintln!("worst: sin {worst_s} ulp, cos {worst_c} ulp; {exact} of {} equal to libm", xs.len());
    }

    #[test]
    fn signs_zeros_and_non_finite() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        let (s, c) = sin_cos(-0.0);
        assert!(s == 0.0 && s.is_sign_negative() && c == 1.0);
        for x in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let (s, c) = sin_cos(x);
            assert!(s.is_nan() && c.is_nan());
        }
        let (s, c) = sin_cos(1e10);
        assert_eq!((s, c), 1e10f64.sin_cos());
        // Odd and even.
        for x in [0.3, 1.9, 3.5, 7.0, 123.456] {
            let ((s, c), (sn, cn)) = (sin_cos(x), sin_cos(-x));
            assert_eq!((s, c), (-sn, cn), "x = {x}");
        }
    }
}
