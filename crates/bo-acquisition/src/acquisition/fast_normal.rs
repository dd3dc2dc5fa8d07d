//! Piecewise-polynomial kernels for the two Gaussian-tail pairs that dominate MES-G (thesis
//! ch. 6 §2.5–2.6):
//!
//! * `(g(u), g'(u))`, the MES entropy term `g(u) = uψ(u)/(2Ψ(u)) − log Ψ(u)` and its
//!   derivative `g'(u) = −½ r(u)(1 + u² + u r(u))` (§2.5), summed over the `K` max-value samples
//!   for every candidate and every L-BFGS step;
//! * `(r(u), log Ψ(u))`, the inverse Mills ratio and log-CDF of the mean-field CDF
//!   `log F̂(z) = Σ_x log Ψ(γ_z(x))` and its slope (§2.6(a)), evaluated over all of `X̂` at every
//!   step of the Gumbel quartile search (§2.6(c)) and of the `m̂` integral (§2.4).
//!
//! The exact forms cost an `erfc`, an `exp` and a `log` per call (plus the Mills-series tail
//! below `u = −30`). Here each function is a degree-12 polynomial on each of the 152 cells of
//! width ¼ of `[−30, 8)`, in the local variable `t = (u − c)/(h/2) ∈ [−1, 1]` (`c` the cell
//! centre, exact in binary), evaluated by Estrin's scheme: a dozen multiply-adds of depth four
//! and one table row (branch-free cell index) instead of three transcendental calls.
//! Outside `[−30, 8)` (and for NaN) the exact forms are used, bit for bit: the asymptotic
//! branch of [`super::mes_g`] for `u < −30` and the `Q`-based branch for `u ≥ 8`.
//!
//! The tables are built once per process (about 2000 reference evaluations each) from reference
//! values accurate to rounding ([`mes_reference`], [`mills_reference`]): Laplace's continued
//! fraction for the Mills ratio for `u ≤ −2`, the upper-tail forms `log1p(−Q)`, `ψ/(1 − Q)` for
//! `u ≥ 0`, the exact forms ([`super::mes_g_and_prime`], [`super::mills_and_log_cdf`]) in
//! between. Chebyshev interpolation at the 13 Chebyshev nodes of each cell (coefficients by a
//! compensated discrete cosine sum), converted to the monomial basis in `t`.
//!
//! The functions are analytic on the real line with their nearest complex singularities
//! (the zeros of `Ψ`, the first at `u ≈ 1.92 ± 2.82i`) more than 2.8 away, so the interpolation
//! error on a cell of half-width ⅛ is below `ρ⁻¹³` with `ρ ≥ 44`, far below the rounding of
//! the node values and of the evaluation, which is what remains. Checked offline against
//! 40-digit arithmetic (mpmath) at 4000 random points of `[−30, 8)`: relative error below
//! `3e-14` for all four functions (largest near `u = 8`, where `g` and `log Ψ` fall fastest),
//! where the direct forms reach `1.6e-11` (`g` near `u = −30`) and `4e-10` (`log Ψ` just below
//! `u = 5`). The unit tests bound the relative difference to the references by `1e-13` on a
//! dense sweep of `[−45, 45]` and every cell boundary, the difference to the direct forms by
//! their own rounding, `g'` and `r` against central differences of `g` and `log Ψ`, and the
//! monotonicity of `g`.

use gp_core::stats::{norm_pdf, norm_sf};
use std::sync::OnceLock;

/// Polynomial degree per cell.
const DEG: usize = 12;
/// Coefficients per cell and function.
const W: usize = DEG + 1;
/// Left end of the table; below it the exact (asymptotic) forms are used.
pub(crate) const TABLE_LO: f64 = -30.0;
/// Right end of the table (exclusive); at and above it the exact forms are used.
pub(crate) const TABLE_HI: f64 = 8.0;
/// Cell width (a power of two, so cell centres and `t` are exact or nearly so).
const H: f64 = 0.25;
/// Cells of width ¼ on `[−30, 8)`.
const N_CELLS: usize = 152;

/// Two functions of `u` on the common grid: `coefs[(cell · W + k)]` holds the degree-`k`
/// monomial coefficients of both, in the local variable `t`.
pub(crate) struct PairTable {
    coefs: Vec<[f64; 2]>,
}

/// `(cell, t)` for `u ∈ [−30, 8)`, `None` otherwise (NaN included). One predictable branch
/// (the range test); the cell index is arithmetic.
#[inline(always)]
fn locate(u: f64) -> Option<(usize, f64)> {
    if !(TABLE_LO..TABLE_HI).contains(&u) {
        return None;
    }
    let i = (((u - TABLE_LO) * (1.0 / H)) as usize).min(N_CELLS - 1);
    // The centre −30 + (i + ½)/4 is exact and u − c is exact (Sterbenz) except next to 0,
    // where its rounding is below 1.4e-17.
    let c = TABLE_LO + (i as f64 + 0.5) * H;
    Some((i, (u - c) * (2.0 / H)))
}

/// Cell centre and half-width of cell `i`.
fn cell(i: usize) -> (f64, f64) {
    (TABLE_LO + (i as f64 + 0.5) * H, 0.5 * H)
}

/// `Σ_k a_k t^k` (k ≤ 12) by Estrin's scheme: depth four in multiply-adds instead of Horner's
/// twelve, so consecutive candidates overlap in the pipeline; `[t, t², t⁴, t⁸]` shared.
#[inline(always)]
fn estrin(a: &[[f64; 2]], comp: usize, p: [f64; 4]) -> f64 {
    let [t, t2, t4, t8] = p;
    let q = |k: usize| a[k][comp] + a[k + 1][comp] * t;
    let r0 = q(0) + q(2) * t2;
    let r1 = q(4) + q(6) * t2;
    let r2 = q(8) + q(10) * t2;
    let s0 = r0 + r1 * t4;
    let s1 = r2 + a[12][comp] * t4;
    s0 + s1 * t8
}

/// `[t, t², t⁴, t⁸]`.
#[inline(always)]
fn powers(t: f64) -> [f64; 4] {
    let t2 = t * t;
    let t4 = t2 * t2;
    [t, t2, t4, t4 * t4]
}

/// `a + b` as a sum and its rounding error (Knuth's TwoSum).
fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

impl PairTable {
    /// Chebyshev interpolation of `f = (f₀, f₁)` at the `W` Chebyshev nodes of every cell,
    /// converted to monomial coefficients in `t`.
    fn build(f: impl Fn(f64) -> (f64, f64)) -> Self {
        let pi = std::f64::consts::PI;
        let nodes: Vec<f64> = (0..W)
            .map(|j| (pi * (j as f64 + 0.5) / W as f64).cos())
            .collect();
        // Monomial coefficients of the Chebyshev polynomials T_0..T_DEG (small integers).
        let mut cheb_mono = vec![[0.0f64; W]; W];
        cheb_mono[0][0] = 1.0;
        cheb_mono[1][1] = 1.0;
        for k in 2..W {
            for m in 0..W {
                let up = if m > 0 {
                    2.0 * cheb_mono[k - 1][m - 1]
                } else {
                    0.0
                };
                cheb_mono[k][m] = up - cheb_mono[k - 2][m];
            }
        }
        let mut coefs = vec![[0.0; 2]; N_CELLS * W];
        for i in 0..N_CELLS {
            let (c, half) = cell(i);
            let values: Vec<(f64, f64)> = nodes.iter().map(|&t| f(c + t * half)).collect();
            for comp in 0..2 {
                let fv: Vec<f64> = values
                    .iter()
                    .map(|v| if comp == 0 { v.0 } else { v.1 })
                    .collect();
                // c_k = (2/W) Σ_j f_j cos(πk(j + ½)/W), compensated (products split exactly
                // by fused multiply-add, sums by TwoSum).
                let mut cheb = [0.0; W];
                for (k, ck) in cheb.iter_mut().enumerate() {
                    let (mut s, mut err) = (0.0, 0.0);
                    for (j, &v) in fv.iter().enumerate() {
                        let cs = (pi * k as f64 * (j as f64 + 0.5) / W as f64).cos();
                        let p = v * cs;
                        let p_err = v.mul_add(cs, -p);
                        let (s2, e2) = two_sum(s, p);
                        s = s2;
                        err += e2 + p_err;
                    }
                    *ck = (s + err) * (2.0 / W as f64) * if k == 0 { 0.5 } else { 1.0 };
                }
                for (m, slot) in coefs[i * W..(i + 1) * W].iter_mut().enumerate() {
                    // Σ_k c_k T_k[m], smallest terms first.
                    slot[comp] = cheb[m..]
                        .iter()
                        .zip(&cheb_mono[m..])
                        .rev()
                        .fold(0.0, |a, (c, row)| a + c * row[m]);
                }
            }
        }
        Self { coefs }
    }

    /// Both functions at `u`, `None` outside `[−30, 8)`.
    #[inline(always)]
    pub(crate) fn pair(&self, u: f64) -> Option<(f64, f64)> {
        let (i, t) = locate(u)?;
        let row = &self.coefs[i * W..(i + 1) * W];
        let p = powers(t);
        Some((estrin(row, 0, p), estrin(row, 1, p)))
    }

    /// The first function at `u` (the same operations as [`PairTable::pair`]'s first value).
    #[inline(always)]
    pub(crate) fn first(&self, u: f64) -> Option<f64> {
        let (i, t) = locate(u)?;
        Some(estrin(&self.coefs[i * W..(i + 1) * W], 0, powers(t)))
    }

    /// The second function at `u` (the same operations as [`PairTable::pair`]'s second value).
    #[inline(always)]
    pub(crate) fn second(&self, u: f64) -> Option<f64> {
        let (i, t) = locate(u)?;
        Some(estrin(&self.coefs[i * W..(i + 1) * W], 1, powers(t)))
    }
}

/// Below this `u` the reference values come from the continued fraction ([`mills_cf`]).
const CF_BELOW: f64 = -2.0;
/// `½ log 2π`.
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// The first three tails `c_0, c_1, c_2` of Laplace's continued fraction for the Mills ratio
/// at `t > 0`: `Q(t)/ψ(t) = 1/c_0` with `c_k = t + (k + 1)/c_{k+1}`, evaluated backwards from
/// depth 500 (converged to rounding for `t ≥ 2`).
fn mills_cf(t: f64) -> (f64, f64, f64) {
    let mut c = t;
    let (mut c1, mut c2) = (t, t);
    for k in (0..500).rev() {
        c = t + (k + 1) as f64 / c;
        if k == 2 {
            c2 = c;
        } else if k == 1 {
            c1 = c;
        }
    }
    (c, c1, c2)
}

/// `(r(u), log Ψ(u))` for `u ≥ 0` from the upper tail `Q = 1 − Ψ`: `r = ψ/(1 − Q)`,
/// `log Ψ = log1p(−Q)`, accurate to rounding (`ln Ψ` of a `Ψ` near 1, as the crate's exact form
/// uses up to `u = 5`, loses up to ~4e-10 relative of `log Ψ` there).
fn upper_pair(u: f64) -> (f64, f64) {
    let q = norm_sf(u);
    (norm_pdf(u) / (1.0 - q), (-q).ln_1p())
}

/// `(g(u), g'(u))` to (nearly) full precision, the values the table interpolates: for
/// `u ≤ −2`, with `t = −u` and the continued-fraction tails of [`mills_cf`] (`r(u) = c_0`),
/// `g = −½ t/c_1 + ½ log 2π + log c_0` and `g' = −c_0/(c_1 c_2)` — the same `g` as
/// `½ u r − log Ψ`, rearranged with `t c_0 − t² = t/c_1` and `1 + t² − t c_0 = 2/(c_1 c_2)` so
/// that nothing cancels (the direct form loses up to ~2e-11 relative near `u = −30` to the
/// rounding of the `u²/2` exponents in `ψ` and `Ψ`); for `u ≥ 0` the direct form from
/// [`upper_pair`]; in between, [`super::mes_g_and_prime`].
pub(crate) fn mes_reference(u: f64) -> (f64, f64) {
    if (TABLE_LO..=CF_BELOW).contains(&u) {
        let t = -u;
        let (c0, c1, c2) = mills_cf(t);
        (-0.5 * t / c1 + HALF_LN_2PI + c0.ln(), -c0 / (c1 * c2))
    } else if (0.0..TABLE_HI).contains(&u) {
        let (r, log_cdf) = upper_pair(u);
        (0.5 * u * r - log_cdf, -0.5 * r * (1.0 + u * u + u * r))
    } else {
        super::scores::mes_g_and_prime(u)
    }
}

/// `(r(u), log Ψ(u))` to (nearly) full precision: for `u ≤ −2`, `r = c_0` and
/// `log Ψ = −½ t² − ½ log 2π − log c_0` ([`mills_cf`], `t = −u`); for `u ≥ 0`,
/// [`upper_pair`]; in between, [`super::mills_and_log_cdf`].
pub(crate) fn mills_reference(u: f64) -> (f64, f64) {
    if (TABLE_LO..=CF_BELOW).contains(&u) {
        let t = -u;
        let c0 = mills_cf(t).0;
        (c0, -0.5 * t * t - HALF_LN_2PI - c0.ln())
    } else if (0.0..TABLE_HI).contains(&u) {
        upper_pair(u)
    } else {
        super::scores::mills_and_log_cdf(u)
    }
}

/// The `(g, g')` table of the MES entropy term.
pub(crate) fn mes_table() -> &'static PairTable {
    static T: OnceLock<PairTable> = OnceLock::new();
    T.get_or_init(|| PairTable::build(mes_reference))
}

/// The `(r, log Ψ)` table of the mean-field CDF.
pub(crate) fn mills_table() -> &'static PairTable {
    static T: OnceLock<PairTable> = OnceLock::new();
    T.get_or_init(|| PairTable::build(mills_reference))
}

#[cfg(test)]
mod tests {
    use super::super::scores::{
        fast_log_norm_cdf, fast_mes_g, fast_mes_g_and_prime, fast_mills_and_log_cdf,
        mills_and_log_cdf,
    };
    use super::super::{mes_g, mes_g_and_prime, mes_g_prime};
    use super::*;
    use gp_core::stats::{inv_mills, log_norm_cdf, norm_cdf};

    /// The exact `(r, log Ψ)` of the mean-field CDF, every branch.
    fn exact_mills(u: f64) -> (f64, f64) {
        if u < TABLE_LO {
            (inv_mills(u), log_norm_cdf(u))
        } else {
            mills_and_log_cdf(u)
        }
    }

    fn rel(a: f64, b: f64) -> f64 {
        if a == b {
            0.0
        } else {
            (a - b).abs() / b.abs()
        }
    }

    /// The left edge of cell `i` (the right end of the table for `i = N_CELLS`).
    fn cell_boundary(i: usize) -> f64 {
        TABLE_LO + i as f64 * H
    }

    /// A sweep of `[lo, hi]` with step `h` plus every cell boundary and its neighbours.
    fn sweep(lo: f64, hi: f64, h: f64) -> Vec<f64> {
        let mut us: Vec<f64> = (0..)
            .map(|i| lo + i as f64 * h)
            .take_while(|&u| u <= hi)
            .collect();
        for i in 0..=N_CELLS {
            let b = cell_boundary(i);
            us.extend([b, b.next_down(), b.next_up(), b - 1e-9, b + 1e-9]);
        }
        us
    }

    #[test]
    fn fast_normal_matches_the_exact_forms() {
        // Every u in [−45, 45] (the table covers [−30, 8); outside it the exact forms are
        // returned bit for bit), with an irrational step so cells are hit at all offsets, and
        // every cell boundary.
        let mut worst = [0.0f64; 4];
        let mut worst_direct = 0.0f64;
        for u in sweep(-45.0, 45.0, 0.000_731) {
            let (g, gp) = fast_mes_g_and_prime(u);
            let (ge, gpe) = mes_g_and_prime(u);
            assert_eq!(g, fast_mes_g(u), "g({u}): pair and single differ");
            assert!(g.is_finite() && gp.is_finite() && gp <= 0.0, "u = {u}");
            let (r, l) = fast_mills_and_log_cdf(u);
            assert_eq!(
                l,
                fast_log_norm_cdf(u),
                "log Ψ({u}): pair and single differ"
            );
            if !(TABLE_LO..TABLE_HI).contains(&u) {
                assert_eq!((g, gp), (ge, gpe), "u = {u} outside the table");
                assert_eq!((r, l), exact_mills(u), "u = {u} outside the table");
                continue;
            }
            // Against the references (the exact forms for u > −2, their cancellation-free
            // continued-fraction arrangement below).
            let (gr, gpr) = mes_reference(u);
            let (rr, lr) = mills_reference(u);
            for (slot, (a, b)) in worst.iter_mut().zip([(g, gr), (gp, gpr), (r, rr), (l, lr)]) {
                // Values below 1e-290 (g for u ≳ 37, outside the table anyway) carry no
                // relative precision.
                if b.abs() > 1e-290 {
                    *slot = slot.max(rel(a, b));
                } else {
                    assert!(a.abs() <= 1e-290, "u = {u}: {a} vs {b}");
                }
            }
            // And against the direct forms `½ u r − log Ψ`, `−½ r (1 + u² + u r)` and
            // `ψ/Ψ`, `log Ψ` as the crate evaluated them before: equal up to their own
            // rounding, which grows like u⁴ε in g (the u²/2 exponents of ψ and Ψ are rounded
            // separately) and like u²ε in r.
            // (Plus 4e-16 absolute: ln Ψ of a Ψ near 1, as the direct log Ψ up to u = 5.)
            let direct_tol = |b: f64| 1e-13 * (1.0 + u * u) * b.abs() + 4e-16;
            let (re, le) = exact_mills(u);
            let mut pairs = vec![(g, ge), (r, re), (l, le)];
            if u > -5.0 {
                // (The direct g' cancels catastrophically further left.)
                pairs.push((gp, gpe));
            }
            for (a, b) in pairs {
                worst_direct = worst_direct.max((a - b).abs() / direct_tol(b));
            }
        }
        for (what, w) in ["g", "g'", "r", "log Ψ"].iter().zip(worst) {
            assert!(w < 1e-13, "{what}: max relative difference {w:e}");
        }
        assert!(
            worst_direct < 1.0,
            "direct forms: {worst_direct} of the tolerance"
        );
        // Far tails and non-finite input still take the exact forms.
        for u in [-1e150, -1e6, -40.0, 40.0, 1e6] {
            assert_eq!(fast_mes_g(u), mes_g(u));
            assert_eq!(fast_mes_g_and_prime(u).1, mes_g_prime(u));
        }
        assert!(fast_mes_g(f64::NAN).is_nan() && fast_log_norm_cdf(f64::NAN).is_nan());
    }

    #[test]
    fn continued_fraction_references_match_the_tail_series_and_the_direct_forms() {
        // At u = −30 the asymptotic branch of mes_g (the Mills series to u⁻⁸) takes over; it
        // is accurate to its truncation there (about 2e-10 in g and 7e-7 in g' at u = −30,
        // shrinking like u⁻⁶ and u⁻⁴), and the reference meets it within that.
        let (g30, gp30) = mes_reference(-30.0);
        assert!(
            rel(g30, mes_g(-30.0 - 1e-12)) < 1e-9,
            "{g30} vs {}",
            mes_g(-30.0)
        );
        assert!(rel(gp30, mes_g_prime(-30.0 - 1e-12)) < 2e-6);
        // (gp-core's Mills series for r there is truncated after u⁻⁸: ~1.6e-12 relative.)
        let (r30, l30) = mills_reference(-30.0);
        assert!(rel(r30, inv_mills(-30.0 - 1e-12)) < 1e-11);
        assert!(rel(l30, log_norm_cdf(-30.0 - 1e-12)) < 1e-13);
        // At moderate u (−4 ≤ u ≤ −2, 0 ≤ u ≤ 2) the direct forms are accurate to ~1e-14.
        let mut u = -4.0;
        while u <= -2.0 {
            let (g, gp) = mes_reference(u);
            assert!(
                rel(g, mes_g(u)) < 1e-13 && rel(gp, mes_g_prime(u)) < 1e-12,
                "u = {u}"
            );
            let (r, l) = mills_reference(u);
            assert!(rel(r, inv_mills(u)) < 1e-13 && rel(l, log_norm_cdf(u)) < 1e-13);
            u += 0.0371;
        }
        let mut u = 0.0;
        while u <= 2.0 {
            let (g, gp) = mes_reference(u);
            assert!(
                rel(g, mes_g(u)) < 1e-13 && rel(gp, mes_g_prime(u)) < 1e-13,
                "u = {u}"
            );
            let (r, l) = mills_reference(u);
            assert!(rel(r, inv_mills(u)) < 1e-13 && rel(l, log_norm_cdf(u)) < 1e-13);
            u += 0.0371;
        }
    }

    #[test]
    fn fast_g_prime_is_the_derivative_of_fast_g_and_g_decreases() {
        // Central differences of the table's own g (step ≪ cell width), on every cell.
        let mut u = TABLE_LO + 0.01;
        while u < TABLE_HI - 0.01 {
            let h = 1e-5;
            let fd = (fast_mes_g(u + h) - fast_mes_g(u - h)) / (2.0 * h);
            let gp = fast_mes_g_and_prime(u).1;
            assert!(
                (fd - gp).abs() < 1e-8 * (1.0 + gp.abs()) + 1e-6 * gp.abs(),
                "g'({u}) = {gp} vs FD {fd}"
            );
            // r = d log Ψ / du likewise.
            let fd = (fast_log_norm_cdf(u + h) - fast_log_norm_cdf(u - h)) / (2.0 * h);
            let r = fast_mills_and_log_cdf(u).0;
            assert!(
                (fd - r).abs() < 1e-8 * (1.0 + r.abs()) + 1e-6 * r.abs(),
                "r({u}) = {r} vs FD {fd}"
            );
            u += 0.013;
        }
        // g stays finite, positive and decreasing on [−40, 40] (as the exact g), across every
        // cell boundary included.
        // (Points 1e-7 either side of each boundary: g changes by far more than the rounding
        // there, while neighbours one ulp apart may tie or swap at the rounding level.)
        let mut prev = f64::INFINITY;
        let mut us: Vec<f64> = (0..=8000).map(|i| -40.0 + i as f64 * 0.01).collect();
        for i in 0..=N_CELLS {
            let b = cell_boundary(i);
            us.extend([b - 1e-7, b + 1e-7]);
        }
        us.sort_by(f64::total_cmp);
        for u in us {
            let g = fast_mes_g(u);
            assert!(g.is_finite() && g >= 0.0, "g({u}) = {g}");
            assert!(
                g < prev || (g <= prev && g < 1e-300),
                "g not decreasing at {u}: {g} after {prev}"
            );
            prev = g;
        }
    }

    #[test]
    fn fast_g_matches_the_direct_formula() {
        // The textbook form uψ/(2Ψ) − log Ψ from gp-core's Ψ and ψ, where it has no
        // cancellation (|u| ≤ 3) — independent of the Mills-ratio arrangement of mes_g.
        let mut u = -3.0;
        while u <= 3.0 {
            let (pdf, cdf) = (norm_pdf(u), norm_cdf(u));
            let direct = u * pdf / (2.0 * cdf) - cdf.ln();
            let r = pdf / cdf;
            let direct_prime = -0.5 * r * (1.0 + u * u + u * r);
            assert!(rel(fast_mes_g(u), direct) < 1e-13, "g({u})");
            assert!(
                (fast_mes_g_and_prime(u).1 - direct_prime).abs() < 1e-13 * direct_prime.abs(),
                "g'({u})"
            );
            u += 0.0173;
        }
    }
}
