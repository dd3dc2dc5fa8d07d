//! Vectorisable `cos` and `sin/cos` over slices, for evaluating random-feature function
//! samples `f̃(x) = Σ_i a_i amp cos(ω_iᵀx + c_i)` (ch. 6 §1.6, §2.6(d)) at many points: the
//! candidate stage of MES-R/PES spends most of its time in `cos`.
//!
//! Cody–Waite reduction by `π/2` in three parts (each product `k·P_j` exact for
//! `|k| < 2²⁰`) and the fdlibm minimax kernels of `sin` and `cos` on `[−π/4, π/4]`;
//! the quadrant is selected with integer bit operations so the loop compiles to SIMD. The
//! absolute error is below `4e-16` for `|x| ≤ 1e5` (tested against `f64::cos`); larger or
//! non-finite arguments fall back to the standard library. With AVX2 present (runtime
//! detection) the same loop runs 4 lanes wide; the operations are the same IEEE operations
//! (no FMA contraction), so results are bitwise identical on every x86-64 path.

// The fdlibm constants are written as published (17+ digits); they round to the intended f64.
#![allow(clippy::excessive_precision)]

/// Arguments beyond this magnitude use `f64::cos`/`f64::sin_cos`.
const LIMIT: f64 = 1e5;
/// `2/π`.
const TWO_OVER_PI: f64 = std::f64::consts::FRAC_2_PI;
/// `1.5·2⁵²`: adding and subtracting it rounds to the nearest integer (`|v| < 2⁵¹`).
const ROUNDER: f64 = 6_755_399_441_055_744.0;
/// `π/2 = P1 + P2 + P3 + …` (fdlibm's 33-bit splits).
const P1: f64 = 1.570_796_326_734_125_614_17e0;
const P2: f64 = 6.077_100_506_303_965_976_6e-11;
const P3: f64 = 2.022_266_248_711_166_455_8e-21;
/// fdlibm `__kernel_sin` coefficients.
const S: [f64; 6] = [
    -1.666_666_666_666_663_243_48e-1,
    8.333_333_333_322_489_461_24e-3,
    -1.984_126_982_985_794_931_34e-4,
    2.755_731_370_707_006_767_89e-6,
    -2.505_076_025_340_686_341_95e-8,
    1.589_690_995_211_550_102_21e-10,
];
/// fdlibm `__kernel_cos` coefficients.
const C: [f64; 6] = [
    4.166_666_666_666_660_190_37e-2,
    -1.388_888_888_887_410_957_49e-3,
    2.480_158_728_947_672_941_78e-5,
    -2.755_731_435_139_066_330_35e-7,
    2.087_572_321_298_174_827_90e-9,
    -1.135_964_755_778_819_482_65e-11,
];

/// `(sin r, cos r)` for `|r| ≤ π/4`.
#[inline(always)]
fn kernels(r: f64) -> (f64, f64) {
    let z = r * r;
    let ps = S[0] + z * (S[1] + z * (S[2] + z * (S[3] + z * (S[4] + z * S[5]))));
    let pc = C[0] + z * (C[1] + z * (C[2] + z * (C[3] + z * (C[4] + z * C[5]))));
    (r + r * z * ps, 1.0 - 0.5 * z + z * z * pc)
}

/// Reduced argument `r = x − k·π/2` and the quadrant bits `k mod 4`.
#[inline(always)]
fn reduce(x: f64) -> (f64, u64) {
    let t = x * TWO_OVER_PI + ROUNDER;
    let k = t - ROUNDER;
    let r = ((x - k * P1) - k * P2) - k * P3;
    (r, t.to_bits() & 3)
}

/// Picks `a` where `mask` is all ones, `b` where it is zero, and flips the sign by `sign`.
#[inline(always)]
fn select(a: f64, b: f64, mask: u64, sign: u64) -> f64 {
    f64::from_bits(((a.to_bits() & mask) | (b.to_bits() & !mask)) ^ sign)
}

/// `cos` of one argument in the vectorised form.
#[inline(always)]
fn cos_lane(x: f64) -> f64 {
    let (r, q) = reduce(x);
    let (s, c) = kernels(r);
    // cos(r + qπ/2): q = 0 → cos, 1 → −sin, 2 → −cos, 3 → sin.
    let mask = 0u64.wrapping_sub(q & 1);
    let sign = ((q + 1) & 2) << 62;
    select(s, c, mask, sign)
}

/// `(sin, cos)` of one argument in the vectorised form.
#[inline(always)]
fn sin_cos_lane(x: f64) -> (f64, f64) {
    let (r, q) = reduce(x);
    let (s, c) = kernels(r);
    let mask = 0u64.wrapping_sub(q & 1);
    // sin(r + qπ/2): 0 → sin, 1 → cos, 2 → −sin, 3 → −cos.
    let sin = select(c, s, mask, (q & 2) << 62);
    let cos = select(s, c, mask, ((q + 1) & 2) << 62);
    (sin, cos)
}

/// The largest `|x|` (NaN entries are ignored; the fast path propagates them itself).
#[inline(always)]
fn max_abs(xs: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let chunks = xs.chunks_exact(4);
    let rest = chunks.remainder();
    for c in chunks {
        for (m, x) in acc.iter_mut().zip(c) {
            let a = x.abs();
            *m = if a > *m { a } else { *m };
        }
    }
    let mut m = acc[0].max(acc[1]).max(acc[2].max(acc[3]));
    for x in rest {
        m = m.max(x.abs());
    }
    m
}

/// [`cos_in_place`] without the SIMD dispatch, for inlining into AVX2 callers.
#[inline(always)]
pub(crate) fn cos_slice(xs: &mut [f64]) {
    if max_abs(xs) <= LIMIT {
        for x in xs.iter_mut() {
            *x = cos_lane(*x);
        }
    } else {
        for x in xs.iter_mut() {
            *x = x.cos();
        }
    }
}

/// [`sin_cos_into`] without the SIMD dispatch.
#[inline(always)]
pub(crate) fn sin_cos_slice(xs: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    assert!(sin.len() == xs.len() && cos.len() == xs.len());
    let fast = max_abs(xs) <= LIMIT;
    for ((x, s), c) in xs.iter().zip(sin.iter_mut()).zip(cos.iter_mut()) {
        (*s, *c) = if fast { sin_cos_lane(*x) } else { x.sin_cos() };
    }
}

// Whether the CPU runs the AVX2 versions (runtime detection, shared with gp-core's exp).
pub(crate) use gp_core::vexp::has_avx2;

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn cos_avx2(xs: &mut [f64]) {
    cos_slice(xs)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sin_cos_avx2(xs: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    sin_cos_slice(xs, sin, cos)
}

/// Replaces every `x` by `cos x` (standard-library values for `|x| > 1e5`, NaN for NaN). With
/// AVX2 the loop runs 4 lanes wide; the arithmetic is the same IEEE operations (no FMA), so
/// the results do not depend on the path.
pub(crate) fn cos_in_place(xs: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 is available on this CPU (checked at run time).
        return unsafe { cos_avx2(xs) };
    }
    cos_slice(xs)
}

/// `sin[i], cos[i] = sin xs[i], cos xs[i]` (slices of equal length).
pub(crate) fn sin_cos_into(xs: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 is available on this CPU (checked at run time).
        return unsafe { sin_cos_avx2(xs, sin, cos) };
    }
    sin_cos_slice(xs, sin, cos)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Against the standard library over random arguments of every scale up to the limit,
    /// the quadrant boundaries k·π/4, and the fallback beyond it.
    #[test]
    fn matches_std_cos_and_sin() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut xs: Vec<f64> = (0..20_000)
            .map(|i| {
                let scale = [1.0, 10.0, 100.0, 1e4, 1e5][i % 5];
                scale * (2.0 * rng.random::<f64>() - 1.0)
            })
            .collect();
        xs.extend((-400..400).map(|k| k as f64 * std::f64::consts::FRAC_PI_4));
        xs.extend([0.0, -0.0, 1e-300, LIMIT, -LIMIT]);
        let mut c = xs.clone();
        cos_in_place(&mut c);
        let (mut s2, mut c2) = (vec![0.0; xs.len()], vec![0.0; xs.len()]);
        sin_cos_into(&xs, &mut s2, &mut c2);
        for (i, &x) in xs.iter().enumerate() {
            let (s, co) = x.sin_cos();
            assert!((c[i] - co).abs() < 4e-16, "cos({x}) = {} vs {co}", c[i]);
            assert!((c2[i] - co).abs() < 4e-16, "cos({x}) = {} vs {co}", c2[i]);
            assert!((s2[i] - s).abs() < 4e-16, "sin({x}) = {} vs {s}", s2[i]);
        }
        // Beyond the limit and non-finite: the standard library's values; NaN stays NaN.
        let mut big = vec![3e7, 1.0, f64::INFINITY];
        cos_in_place(&mut big);
        assert_eq!(big[0], 3e7f64.cos());
        assert_eq!(big[1], 1.0f64.cos());
        assert!(big[2].is_nan());
        let mut nan = vec![0.5, f64::NAN];
        cos_in_place(&mut nan);
        assert!((nan[0] - 0.5f64.cos()).abs() < 4e-16 && nan[1].is_nan());
    }

    /// The vector path and the lane function agree bit for bit (so AVX2 and baseline agree).
    #[test]
    fn vector_and_scalar_paths_agree_bitwise() {
        let xs: Vec<f64> = (0..1000).map(|i| (i as f64 - 500.0) * 0.377).collect();
        let mut v = xs.clone();
        cos_in_place(&mut v);
        for (x, c) in xs.iter().zip(&v) {
            assert_eq!(cos_lane(*x).to_bits(), c.to_bits());
        }
    }
}
