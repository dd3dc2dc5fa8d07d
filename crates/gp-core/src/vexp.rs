//! A vectorisable `exp` over slices, for the kernel hot paths: every Gram matrix, cross
//! covariance and gradient contraction of the SE, Matérn and Laplace kernels evaluates one
//! exponential per pair of points, and with the standard library's scalar `exp` that was
//! about a third of an ML-II evaluation at n = 500 (thesis ch. 6 §1.3) and a sixth of a
//! 4000 × 10 000 cross covariance.
//!
//! The method is fdlibm's `exp`: `x = k ln 2 + r` with `|r| ≤ ln 2 / 2` (Cody–Waite reduction,
//! `k·LN2_HI` exact for `|k| < 2²¹`), the published degree-5 minimax rational form
//! `exp(r) = 1 + r + r c / (2 − c)`, `c = r − r² P(r²)` (error below 1 ulp), then scaling by
//! `2ᵏ = 2^{k₁} 2^{k₂}` built from exponent bits in two halves, so that subnormal results and
//! underflow to zero come out right without a branch. Arguments are clamped to
//! `[−746, 710]` (outside, the result is 0 or `+∞` either way); NaN stays NaN. Every
//! operation is a plain IEEE operation or an integer bit operation (no FMA contraction, no
//! table), so the loop auto-vectorises, and with AVX2 present (runtime detection) it runs 4
//! lanes wide with bitwise the same results as the baseline path.

// The fdlibm constants are written as published (17+ digits); they round to the intended f64.
#![allow(clippy::excessive_precision)]

/// `1.5·2⁵²`: adding and subtracting it rounds to the nearest integer (`|v| < 2⁵¹`), and the
/// low mantissa bits of the sum hold that integer plus `2⁵¹`.
const ROUNDER: f64 = 6_755_399_441_055_744.0;
/// `1 / ln 2`.
const INV_LN2: f64 = std::f64::consts::LOG2_E;
/// `ln 2 = LN2_HI + LN2_LO`, fdlibm's split (`LN2_HI` has 21 trailing zero bits).
const LN2_HI: f64 = 6.931_471_803_691_238_164_90e-1;
const LN2_LO: f64 = 1.908_214_929_270_587_700_02e-10;
/// fdlibm's minimax coefficients of `c = r − r² (P1 + r² (P2 + …))`.
const P1: f64 = 1.666_666_666_666_660_190_37e-1;
const P2: f64 = -2.777_777_777_701_559_338_42e-3;
const P3: f64 = 6.613_756_321_437_934_361_17e-5;
const P4: f64 = -1.653_390_220_546_525_153_90e-6;
const P5: f64 = 4.138_136_797_057_238_460_39e-8;
/// Below this, `exp` rounds to zero; above the upper clamp it overflows.
const CLAMP_LO: f64 = -746.0;
const CLAMP_HI: f64 = 710.0;

/// `2^e` for an integer-valued `e ∈ [−1022, 1023]` held as an `f64`, from exponent bits.
#[inline(always)]
fn pow2(e: f64) -> f64 {
    // The low bits of `e + 1023 + ROUNDER` hold `2⁵¹ + e + 1023`.
    let biased = (e + (1023.0 + ROUNDER))
        .to_bits()
        .wrapping_sub(ROUNDER.to_bits());
    f64::from_bits(biased << 52)
}

/// `exp(x)` for one argument in the vectorised form (see the module docs).
#[inline(always)]
pub fn exp_lane(x: f64) -> f64 {
    // (`clamp` passes NaN through.)
    let x = x.clamp(CLAMP_LO, CLAMP_HI);
    let k = (x * INV_LN2 + ROUNDER) - ROUNDER;
    let hi = x - k * LN2_HI;
    let lo = k * LN2_LO;
    let r = hi - lo;
    let r2 = r * r;
    let c = r - r2 * (P1 + r2 * (P2 + r2 * (P3 + r2 * (P4 + r2 * P5))));
    let y = 1.0 - ((lo - (r * c) / (2.0 - c)) - hi);
    // k ∈ [−1077, 1025]; both halves are normal exponents.
    let k1 = (0.5 * k + ROUNDER) - ROUNDER;
    let k2 = k - k1;
    y * pow2(k1) * pow2(k2)
}

/// [`exp_in_place`] without the SIMD dispatch, for inlining into AVX2 callers.
#[inline(always)]
pub fn exp_slice(xs: &mut [f64]) {
    for x in xs.iter_mut() {
        *x = exp_lane(*x);
    }
}

/// Whether the CPU runs the AVX2 versions (runtime detection, cached by std).
#[inline(always)]
pub fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn exp_avx2(xs: &mut [f64]) {
    exp_slice(xs)
}

/// Replaces every `x` by `exp x` (error below 1 ulp against the correctly rounded value for
/// normal results; exact 0 below ≈ −745.1, `+∞` above ≈ 709.8, NaN for NaN). With AVX2 the
/// loop runs 4 lanes wide; the results do not depend on the path.
pub fn exp_in_place(xs: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if has_avx2() {
        // SAFETY: AVX2 is available on this CPU (checked at run time).
        return unsafe { exp_avx2(xs) };
    }
    exp_slice(xs)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    /// Distance in units in the last place between two finite positive doubles.
    fn ulps(a: f64, b: f64) -> u64 {
        a.to_bits().abs_diff(b.to_bits())
    }

    /// Against the standard library over random arguments spanning the whole normal range, the
    /// reduction boundaries `(j + ½) ln 2`, tiny arguments, the subnormal range and the
    /// overflow/underflow edges.
    #[test]
    fn matches_std_exp() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut xs: Vec<f64> = (0..40_000)
            .map(|i| {
                let scale = [1.0, 10.0, 100.0, 708.0][i % 4];
                scale * (2.0 * rng.random::<f64>() - 1.0)
            })
            .collect();
        xs.extend((-1020..1020).map(|j| (j as f64 + 0.5) * std::f64::consts::LN_2));
        xs.extend([0.0, -0.0, 1e-300, -1e-300, 1e-17, -1e-17, 709.78, -708.39]);
        let mut v = xs.clone();
        exp_in_place(&mut v);
        for (&x, &e) in xs.iter().zip(&v) {
            let want = x.exp();
            let u = ulps(e, want);
            assert!(u <= 1, "exp({x}) = {e:e} vs {want:e} ({u} ulp)");
        }
        // Subnormal results: absolute error within one subnormal step; underflow to +0.
        let mut sub: Vec<f64> = (0..2000).map(|i| -708.4 - 0.02 * i as f64).collect();
        let xs_sub = sub.clone();
        exp_in_place(&mut sub);
        for (&x, &e) in xs_sub.iter().zip(&sub) {
            let want = x.exp();
            assert!((e - want).abs() <= 5e-324, "exp({x}) = {e:e} vs {want:e}");
            assert!(e >= 0.0);
        }
        let mut edges = vec![-746.0, -1e5, f64::NEG_INFINITY, 709.8, 1e5, f64::INFINITY];
        exp_in_place(&mut edges);
        assert_eq!(&edges[..3], &[0.0, 0.0, 0.0]);
        assert!(edges[3..].iter().all(|e| *e == f64::INFINITY));
        let mut nan = vec![0.5, f64::NAN, -2.0];
        exp_in_place(&mut nan);
        assert!(nan[1].is_nan());
        assert!(ulps(nan[0], 0.5f64.exp()) <= 1 && ulps(nan[2], (-2.0f64).exp()) <= 1);
        // A kernel's diagonal exp(0) stays exactly 1.
        let mut zero = vec![0.0, -0.0];
        exp_in_place(&mut zero);
        assert_eq!(zero, vec![1.0, 1.0]);
    }

    /// The dispatched (AVX2) path and the scalar lane function agree bit for bit.
    #[test]
    fn vector_and_scalar_paths_agree_bitwise() {
        let xs: Vec<f64> = (0..3001).map(|i| (i as f64 - 1500.0) * 0.4999).collect();
        let mut v = xs.clone();
        exp_in_place(&mut v);
        for (x, e) in xs.iter().zip(&v) {
            assert_eq!(exp_lane(*x).to_bits(), e.to_bits(), "x = {x}");
        }
    }
}
