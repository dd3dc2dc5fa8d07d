//! Standard normal functions, stable far in the tails (thesis ch. 6 §2.5 "numerics").
//!
//! MES and EST evaluate `log Ψ(γ)` and the inverse Mills ratio `ψ(γ)/Ψ(γ)` at very negative `γ`
//! (points far below the sampled maximum). The naive quotient underflows to `0/0` near
//! `γ ≈ −38`; below `−30` these versions use Laplace's continued fraction for Mills' ratio.

use std::f64::consts::{FRAC_1_SQRT_2, PI};

const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;
/// Below this argument the continued fraction replaces `erfc` (where `erfc` still has full
/// relative accuracy, so the switch is seamless).
const TAIL: f64 = -30.0;

/// Standard normal density `ψ(u)`.
pub fn norm_pdf(u: f64) -> f64 {
    (-0.5 * u * u - LN_SQRT_2PI).exp()
}

/// `log ψ(u)`.
pub fn log_norm_pdf(u: f64) -> f64 {
    -0.5 * u * u - LN_SQRT_2PI
}

/// Standard normal CDF `Ψ(u)`, with full relative accuracy in the lower tail.
pub fn norm_cdf(u: f64) -> f64 {
    0.5 * libm::erfc(-u * FRAC_1_SQRT_2)
}

/// Upper tail `Q(u) = 1 − Ψ(u)`, accurate for large positive `u`.
pub fn norm_sf(u: f64) -> f64 {
    0.5 * libm::erfc(u * FRAC_1_SQRT_2)
}

/// Terms of the continued fraction in [`tail_cf`]: at `t ≥ 30` the truncation error after
/// 24 terms is far below one ulp (the tests compare with 400 terms).
const TAIL_CF_TERMS: usize = 24;

/// `1/R(t)` for `t = −u > 0`, where `R(t) = Q(t)/ψ(t)` is Mills' ratio, by Laplace's continued
/// fraction `R(t) = 1/(t + 1/(t + 2/(t + 3/(t + …))))` evaluated from the back. For `u ≪ 0`,
/// `Ψ(u) = Q(−u) = ψ(u) R(−u)`, so this is the inverse Mills ratio `ψ(u)/Ψ(u)` without forming
/// `ψ` or `Ψ`, which underflow near `u ≈ −38`.
fn tail_cf(u: f64) -> f64 {
    let t = -u;
    let mut f = t;
    for k in (1..=TAIL_CF_TERMS).rev() {
        f = t + k as f64 / f;
    }
    f
}

/// `log Ψ(u)`, finite for every finite `u` (no underflow to `−∞` in the lower tail).
pub fn log_norm_cdf(u: f64) -> f64 {
    if u < TAIL {
        log_norm_pdf(u) - tail_cf(u).ln()
    } else if u > 5.0 {
        // Ψ is within 3e-7 of 1: use log1p of the small upper tail.
        (-norm_sf(u)).ln_1p()
    } else {
        norm_cdf(u).ln()
    }
}

/// Inverse Mills ratio `ψ(u)/Ψ(u)`, stable for `u ≪ 0` (where it behaves like `−u`).
pub fn inv_mills(u: f64) -> f64 {
    if u < TAIL {
        tail_cf(u)
    } else {
        norm_pdf(u) / norm_cdf(u)
    }
}

/// Standard normal quantile `Ψ⁻¹(p)` for `p ∈ (0, 1)`; `±∞` at 0 and 1, NaN outside.
///
/// Acklam's rational approximation followed by one Halley step on `Ψ(x) − p`, which brings the
/// relative error to about machine precision.
#[allow(clippy::excessive_precision)] // Acklam's published coefficients, kept verbatim
pub fn norm_quantile(p: f64) -> f64 {
    if !(0.0..=1.0).contains(&p) || p.is_nan() {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383577518672690e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let p_low = 0.02425;
    let x = if p < p_low {
        let q = (-2.0 * p.ln()).sqrt();
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    } else if p <= 1.0 - p_low {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    } else {
        let q = (-2.0 * (1.0 - p).ln()).sqrt();
        -(((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    // One Halley step. In the upper half use the survival function to keep precision.
    let e = if x < 0.0 {
        norm_cdf(x) - p
    } else {
        (1.0 - p) - norm_sf(x)
    };
    let u = e * (2.0 * PI).sqrt() * (0.5 * x * x).exp();
    x - u / (1.0 + 0.5 * x * u)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdf_known_values() {
        assert!((norm_cdf(0.0) - 0.5).abs() < 1e-16);
        assert!((norm_cdf(1.959963984540054) - 0.975).abs() < 1e-15);
        // Ψ(−10) = 7.619853024160527e-24 (published tables)
        assert!((norm_cdf(-10.0) / 7.619853024160527e-24 - 1.0).abs() < 1e-12);
    }

    #[test]
    #[allow(clippy::excessive_precision)] // mpmath reference values, kept verbatim
    fn log_cdf_is_continuous_across_the_tail_switch() {
        // Reference values from mpmath at 50 digits: log Ψ(−30 ∓ 1e-9).
        let a = log_norm_cdf(TAIL - 1e-9);
        let b = log_norm_cdf(TAIL + 1e-9);
        assert!((a / -454.321_243_986_376_46 - 1.0).abs() < 1e-14, "{a}");
        assert!((b / -454.321_243_926_309_93 - 1.0).abs() < 1e-14, "{b}");
        // far tail: log Ψ(u) ≈ −u²/2 − log(−u) − log√(2π)
        let u: f64 = -1e3;
        assert!((log_norm_cdf(u) / -500_007.826_694_812_2 - 1.0).abs() < 1e-14);
        assert!(log_norm_cdf(-1e150).is_finite() || log_norm_cdf(-1e150) == f64::NEG_INFINITY);
    }

    /// Laplace's continued fraction against mpmath (40 digits) below the switch, and converged:
    /// 400 terms change nothing. (The asymptotic series with terms to `u⁻⁸` used before was
    /// off by 1.4e-12 at `u = −30`.)
    #[test]
    #[allow(clippy::excessive_precision)] // mpmath reference values, kept verbatim
    fn tail_continued_fraction_matches_mpmath() {
        let rel = |a: f64, b: f64| (a / b - 1.0).abs();
        for (u, mills, log_cdf) in [
            (-30.5, 30.532_716_770_660_158_05, -469.462_737_322_912_114_4),
            (-37.0, 37.026_987_686_126_990_10, -689.030_585_576_890_593_6),
            (-50.0, 50.019_984_031_905_639_81, -1_254.831_361_139_419_901),
            (
                -1000.0,
                1_000.000_999_998_000_01,
                -500_007.826_694_812_184_3,
            ),
        ] {
            assert!(
                rel(inv_mills(u), mills) < 4e-16,
                "λ({u}) = {}",
                inv_mills(u)
            );
            assert!(rel(log_norm_cdf(u), log_cdf) < 4e-16, "log Ψ({u})");
            let mut long = -u;
            for k in (1..=400).rev() {
                long = -u + k as f64 / long;
            }
            assert_eq!(tail_cf(u), long, "not converged at {u}");
        }
        // Above the switch erfc carries the ratio: within 2e-13 of mpmath at u = −30.
        assert!(rel(inv_mills(-30.0), 30.033_259_667_433_677_04) < 2e-13);
    }

    #[test]
    fn inverse_mills_ratio_tails() {
        let a = inv_mills(TAIL - 1e-9);
        let b = inv_mills(TAIL + 1e-9);
        assert!((a / b - 1.0).abs() < 1e-10);
        assert!((inv_mills(-1e4) / 1e4 - 1.0).abs() < 1e-7);
        assert!(inv_mills(40.0) < 1e-300);
        for u in [-200.0, -50.0, -10.0, 0.0, 3.0] {
            assert!(inv_mills(u).is_finite());
        }
    }

    #[test]
    fn quantile_inverts_cdf() {
        for &p in &[
            1e-300,
            1e-20,
            1e-5,
            0.01,
            0.3,
            0.5,
            0.77,
            0.999,
            1.0 - 1e-12,
        ] {
            let x = norm_quantile(p);
            let back = if x < 0.0 {
                norm_cdf(x)
            } else {
                1.0 - norm_sf(x)
            };
            assert!((back / p - 1.0).abs() < 1e-9, "p={p} x={x} back={back}");
        }
        assert!(norm_quantile(1.5).is_nan());
    }
}
