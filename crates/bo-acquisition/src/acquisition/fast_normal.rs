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
//!
//! The sums over many arguments that MES-G spends its time in (the `K`-sample sums of the
//! MES value and gradient, the MES candidate bounds, the mean-field `log F̂` and slope) are
//! batched here ([`mes_g_sum`], [`mes_score_sums`], [`fill_g_div`], [`log_cdf_sum`],
//! [`log_cdf_and_slope_sum`]): with AVX2 (detected at run time) four table evaluations at once,
//! with exactly the scalar operations (no fused multiply-add, the same Estrin tree, IEEE
//! divisions), and every sum still accumulated one term at a time in the original order, so
//! each result is bit for bit the scalar one whatever the CPU path or thread count. The
//! `K`-sums evaluate the samples in increasing order (neighbours then share a table cell, one
//! broadcast per coefficient) and add them in sample order. The tables are built from the
//! references with the continued fractions of all nodes run side by side (bit for bit the
//! node-by-node build, about five times faster).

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
    /// converted to monomial coefficients in `t` (one call of `f` per node; the reference
    /// build that [`PairTable::build_batched`] reproduces bit for bit).
    #[cfg(test)]
    fn build(f: impl Fn(f64) -> (f64, f64)) -> Self {
        let values: Vec<(f64, f64)> = Self::node_points().into_iter().map(f).collect();
        Self::from_node_values(&values)
    }

    /// The same table from a function that evaluates `f` at all [`PairTable::node_points`]
    /// at once (the continued fractions of the references run side by side, see
    /// [`reference_many`]).
    fn build_batched(f: impl Fn(&[f64]) -> Vec<(f64, f64)>) -> Self {
        Self::from_node_values(&f(&Self::node_points()))
    }

    /// The interpolation nodes `c + t_j h/2`, cell by cell (`W` per cell, `t_j` the Chebyshev
    /// nodes of `[−1, 1]`).
    fn node_points() -> Vec<f64> {
        let pi = std::f64::consts::PI;
        let nodes: Vec<f64> = (0..W)
            .map(|j| (pi * (j as f64 + 0.5) / W as f64).cos())
            .collect();
        (0..N_CELLS)
            .flat_map(|i| {
                let (c, half) = cell(i);
                nodes.iter().map(move |&t| c + t * half)
            })
            .collect()
    }

    /// The table from `f` at [`PairTable::node_points`] (`values[i · W + j]`: cell `i`, node
    /// `j`).
    fn from_node_values(values: &[(f64, f64)]) -> Self {
        debug_assert_eq!(values.len(), N_CELLS * W);
        let pi = std::f64::consts::PI;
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
        // cos(πk(j + ½)/W), shared by every cell.
        let cosines: Vec<[f64; W]> = (0..W)
            .map(|k| std::array::from_fn(|j| (pi * k as f64 * (j as f64 + 0.5) / W as f64).cos()))
            .collect();
        let mut coefs = vec![[0.0; 2]; N_CELLS * W];
        for i in 0..N_CELLS {
            let cell_values = &values[i * W..(i + 1) * W];
            for comp in 0..2 {
                let fv: Vec<f64> = cell_values
                    .iter()
                    .map(|v| if comp == 0 { v.0 } else { v.1 })
                    .collect();
                // c_k = (2/W) Σ_j f_j cos(πk(j + ½)/W), compensated (products split exactly
                // by fused multiply-add, sums by TwoSum).
                let mut cheb = [0.0; W];
                for (k, ck) in cheb.iter_mut().enumerate() {
                    let (mut s, mut err) = (0.0, 0.0);
                    for (&v, &cs) in fv.iter().zip(&cosines[k]) {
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

/// Samples per block of the batched MES sums (the length of their stack buffers).
const BLOCK: usize = 64;

/// Most samples that the sorted path of the batched sums handles (stack buffers); more take
/// the blocked path.
const MAX_SORTED: usize = 256;

/// The evaluation order of one max-value sample set `Y*` for the batched `K`-sums
/// ([`mes_g_sum`], [`mes_score_sums`]; ch. 6 §2.5), prepared once per set (the same `Y*` serves
/// every candidate and L-BFGS step of a selection): the samples in increasing order (so that
/// four neighbours mostly share a table cell) with each sample's position in that order, and
/// whether all samples have the same bits (the degenerate Gumbel fit of §2.6(c), step 1).
/// Any order gives the same sums bit for bit (they add the terms in sample order); this one
/// is only faster.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct SampleOrder {
    /// The samples in increasing order (`total_cmp`); empty above [`MAX_SORTED`] samples.
    sorted: Vec<f64>,
    /// `rank[j]`: the position of sample `j` in `sorted` (`sorted[rank[j]] = ys[j]`).
    rank: Vec<u32>,
    /// All samples have the same bits (and there is at least one).
    all_equal: bool,
}

impl SampleOrder {
    /// The order of `ys` (one sort).
    pub(crate) fn new(ys: &[f64]) -> Self {
        let all_equal = ys
            .split_first()
            .is_some_and(|(&y0, rest)| rest.iter().all(|y| y.to_bits() == y0.to_bits()));
        let n = ys.len();
        if n > MAX_SORTED {
            return Self {
                sorted: Vec::new(),
                rank: Vec::new(),
                all_equal,
            };
        }
        let mut perm: Vec<u32> = (0..n as u32).collect();
        perm.sort_by(|&a, &b| ys[a as usize].total_cmp(&ys[b as usize]));
        let mut rank = vec![0u32; n];
        for (i, &p) in perm.iter().enumerate() {
            rank[p as usize] = i as u32;
        }
        let sorted = perm.iter().map(|&p| ys[p as usize]).collect();
        Self {
            sorted,
            rank,
            all_equal,
        }
    }

    /// Whether this is the order of `ys` (same length; every `sorted[rank[j]]` has the bits of
    /// `ys[j]`), for tests: [`super::MesScore`] builds its order from its own samples once,
    /// so the sums need not re-check it on every call.
    #[cfg(test)]
    pub(crate) fn is_order_of(&self, ys: &[f64]) -> bool {
        let equal = ys
            .split_first()
            .is_some_and(|(&y0, rest)| rest.iter().all(|y| y.to_bits() == y0.to_bits()));
        if equal != self.all_equal {
            return false;
        }
        if ys.len() > MAX_SORTED {
            return self.sorted.is_empty() && self.rank.is_empty();
        }
        self.rank.len() == ys.len()
            && self.sorted.len() == ys.len()
            && ys.iter().zip(&self.rank).all(|(y, &r)| {
                self.sorted
                    .get(r as usize)
                    .is_some_and(|s| s.to_bits() == y.to_bits())
            })
            && self
                .sorted
                .windows(2)
                .all(|w| w[0].total_cmp(&w[1]).is_le())
    }

    /// `(sorted, rank)` on the sorted path, `None` above [`MAX_SORTED`] samples.
    fn sorted_path(&self) -> Option<(&[f64], &[u32])> {
        (!self.sorted.is_empty()).then_some((self.sorted.as_slice(), self.rank.as_slice()))
    }
}

/// `Σ_j fast_mes_g((y_j − μ) · s)` over `ys`, summed left to right from `−0.0` exactly as
/// `ys.iter().map(..).sum()` (so bit for bit the scalar sum of [`super::MesScore`]'s value,
/// ch. 6 §2.5), with the table evaluations four samples at a time where the CPU has AVX2;
/// `order` = [`SampleOrder::new`]`(ys)`, prepared once per sample set.
pub(crate) fn mes_g_sum(ys: &[f64], order: &SampleOrder, mean: f64, inv_sd: f64) -> f64 {
    let mut total = -0.0;
    if order.all_equal {
        // All samples equal (the degenerate Gumbel fit of §2.6(c), step 1): one
        // evaluation, the same additions.
        let g = super::scores::fast_mes_g((ys[0] - mean) * inv_sd);
        for _ in ys {
            total += g;
        }
        return total;
    }
    if let Some((sorted, rank)) = order.sorted_path() {
        // Evaluated in increasing order of y (so four neighbours mostly share a table cell),
        // summed in sample order.
        let mut out = [0.0; MAX_SORTED];
        let out = &mut out[..sorted.len()];
        fill_g(sorted, mean, inv_sd, out);
        for &r in rank {
            total += out[r as usize];
        }
        return total;
    }
    let mut buf = [0.0; BLOCK];
    for chunk in ys.chunks(BLOCK) {
        let out = &mut buf[..chunk.len()];
        fill_g(chunk, mean, inv_sd, out);
        for &g in out.iter() {
            total += g;
        }
    }
    total
}

/// The three sums of [`super::MesScore`]'s score (ch. 6 §2.5) before the division by `K`:
/// with `γ_j = (y_j − μ)/σ` and `(g, g') = fast_mes_g_and_prime(γ_j)`, `Σ g`, `−Σ g'/σ` and
/// `−Σ g'γ_j/σ`, accumulated left to right from `0` exactly as the scalar loop (bit for bit),
/// the table evaluations and divisions four samples at a time where the CPU has AVX2;
/// `order` = [`SampleOrder::new`]`(ys)`.
pub(crate) fn mes_score_sums(
    ys: &[f64],
    order: &SampleOrder,
    mean: f64,
    sd: f64,
) -> (f64, f64, f64) {
    let (mut value, mut d_mean, mut d_sd) = (0.0, 0.0, 0.0);
    if let Some((sorted, rank)) = order.sorted_path() {
        let n = sorted.len();
        let (mut g, mut a, mut b) = ([0.0; MAX_SORTED], [0.0; MAX_SORTED], [0.0; MAX_SORTED]);
        fill_score(sorted, mean, sd, &mut g[..n], &mut a[..n], &mut b[..n]);
        for &r in rank {
            let r = r as usize;
            value += g[r];
            d_mean -= a[r];
            d_sd -= b[r];
        }
        return (value, d_mean, d_sd);
    }
    let mut g = [0.0; BLOCK];
    let mut a = [0.0; BLOCK];
    let mut b = [0.0; BLOCK];
    for chunk in ys.chunks(BLOCK) {
        let n = chunk.len();
        fill_score(chunk, mean, sd, &mut g[..n], &mut a[..n], &mut b[..n]);
        for j in 0..n {
            value += g[j];
            d_mean -= a[j];
            d_sd -= b[j];
        }
    }
    (value, d_mean, d_sd)
}

/// `Σ_x log Ψ((z − μ_x)/σ_x)` over the candidates, summed in order from `−0.0` exactly as
/// `ms.iter().zip(ss).map(..).sum()` with `fast_log_norm_cdf` (bit for bit; the mean-field
/// `log F̂(z)` of ch. 6 §2.6(a)), four candidates at a time where the CPU has AVX2.
pub(crate) fn log_cdf_sum(z: f64, ms: &[f64], ss: &[f64]) -> f64 {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is available (checked above).
        return unsafe { avx2::log_cdf_sum(mills_table(), z, ms, ss) };
    }
    ms.iter()
        .zip(ss)
        .map(|(&m, &s)| super::fast_log_norm_cdf((z - m) / s))
        .sum()
}

/// `(Σ_x log Ψ(γ_x), Σ_x r(γ_x)/σ_x)` with `γ_x = (z − μ_x)/σ_x`, both summed in order from
/// `0` exactly as the scalar fold over `fast_mills_and_log_cdf` (bit for bit; `log F̂` and
/// its slope, ch. 6 §2.6(a)), four candidates at a time where the CPU has AVX2.
pub(crate) fn log_cdf_and_slope_sum(z: f64, ms: &[f64], ss: &[f64]) -> (f64, f64) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is available (checked above).
        return unsafe { avx2::log_cdf_and_slope_sum(mills_table(), z, ms, ss) };
    }
    log_cdf_and_slope_sum_scalar(z, ms, ss)
}

/// [`log_cdf_and_slope_sum`] one candidate at a time (the reference).
pub(crate) fn log_cdf_and_slope_sum_scalar(z: f64, ms: &[f64], ss: &[f64]) -> (f64, f64) {
    ms.iter().zip(ss).fold((0.0, 0.0), |(lf, sl), (&m, &s)| {
        let (r, l) = super::fast_mills_and_log_cdf((z - m) / s);
        (lf + l, sl + r / s)
    })
}

/// `out[c] = fast_mes_g((z − ms[c]) / ss[c])` (the MES bounds of ch. 6 §2.5 at every
/// candidate; with `DIV = false`, `fast_mes_g((z − ms[c]) · ss[c])`, `ss` then holding
/// `1/σ`), four candidates at a time where the CPU has AVX2, bit for bit.
pub(crate) fn fill_g_div<const DIV: bool>(z: f64, ms: &[f64], ss: &[f64], out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is available (checked above).
        unsafe { avx2::fill_g_div::<DIV>(mes_table(), z, ms, ss, out) };
        return;
    }
    fill_g_div_scalar::<DIV>(z, ms, ss, out);
}

/// [`fill_g_div`] one candidate at a time (the reference).
pub(crate) fn fill_g_div_scalar<const DIV: bool>(z: f64, ms: &[f64], ss: &[f64], out: &mut [f64]) {
    for ((o, &m), &s) in out.iter_mut().zip(ms).zip(ss) {
        *o = super::scores::fast_mes_g(if DIV { (z - m) / s } else { (z - m) * s });
    }
}

/// `out[j] = fast_mes_g((ys[j] − μ) · s)`.
pub(crate) fn fill_g(ys: &[f64], mean: f64, inv_sd: f64, out: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is available (checked above).
        unsafe { avx2::fill_g(mes_table(), ys, mean, inv_sd, out) };
        return;
    }
    fill_g_scalar(ys, mean, inv_sd, out);
}

/// [`fill_g`] one sample at a time (the reference, and the path without AVX2).
pub(crate) fn fill_g_scalar(ys: &[f64], mean: f64, inv_sd: f64, out: &mut [f64]) {
    for (o, &y) in out.iter_mut().zip(ys) {
        *o = super::scores::fast_mes_g((y - mean) * inv_sd);
    }
}

/// With `γ = (y − μ)/σ` and `(g, g') = fast_mes_g_and_prime(γ)`: `g`, `g'/σ` and `g'γ/σ`.
#[inline(always)]
fn score_terms_scalar(y: f64, mean: f64, sd: f64) -> (f64, f64, f64) {
    let gamma = (y - mean) / sd;
    let (g, gp) = super::scores::fast_mes_g_and_prime(gamma);
    (g, gp / sd, gp * gamma / sd)
}

/// `(g[j], a[j], b[j]) =` [`score_terms_scalar`]`(ys[j], μ, σ)`.
fn fill_score(ys: &[f64], mean: f64, sd: f64, g: &mut [f64], a: &mut [f64], b: &mut [f64]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: AVX2 is available (checked above).
        unsafe { avx2::fill_score(mes_table(), ys, mean, sd, g, a, b) };
        return;
    }
    fill_score_scalar(ys, mean, sd, g, a, b);
}

/// [`fill_score`] one sample at a time (the reference, and the path without AVX2).
pub(crate) fn fill_score_scalar(
    ys: &[f64],
    mean: f64,
    sd: f64,
    g: &mut [f64],
    a: &mut [f64],
    b: &mut [f64],
) {
    for (j, &y) in ys.iter().enumerate() {
        (g[j], a[j], b[j]) = score_terms_scalar(y, mean, sd);
    }
}

/// The AVX2 kernels: four samples per step with exactly the scalar operations (IEEE
/// additions, multiplications and divisions, no fused multiply-add, the same Estrin tree), so
/// every lane equals the scalar result bit for bit; a group with a lane outside `[−30, 8)`
/// (or NaN) takes the scalar path lane by lane.
#[cfg(target_arch = "x86_64")]
pub(crate) mod avx2;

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
    for k in (0..CF_DEPTH).rev() {
        c = t + (k + 1) as f64 / c;
        if k == 2 {
            c2 = c;
        } else if k == 1 {
            c1 = c;
        }
    }
    (c, c1, c2)
}

/// Depth of [`mills_cf`]'s backward recursion.
const CF_DEPTH: usize = 500;

/// [`mills_cf`] at every `t` of `ts`, the same operations lane by lane (bit for bit), run side
/// by side so that the divisions pipeline (the scalar recursion waits on each division).
fn mills_cf_many(ts: &[f64]) -> Vec<(f64, f64, f64)> {
    let mut c = ts.to_vec();
    let (mut c1, mut c2) = (ts.to_vec(), ts.to_vec());
    for k in (0..CF_DEPTH).rev() {
        let kk = (k + 1) as f64;
        for (ci, &t) in c.iter_mut().zip(ts) {
            *ci = t + kk / *ci;
        }
        if k == 2 {
            c2.copy_from_slice(&c);
        } else if k == 1 {
            c1.copy_from_slice(&c);
        }
    }
    c.into_iter()
        .zip(c1)
        .zip(c2)
        .map(|((a, b), d)| (a, b, d))
        .collect()
}

/// `(g, g')` from the continued-fraction tails at `t = −u` (see [`mes_reference`]).
fn mes_from_cf(t: f64, (c0, c1, c2): (f64, f64, f64)) -> (f64, f64) {
    (-0.5 * t / c1 + HALF_LN_2PI + c0.ln(), -c0 / (c1 * c2))
}

/// `(r, log Ψ)` from the continued fraction at `t = −u` (see [`mills_reference`]).
fn mills_from_cf(t: f64, c0: f64) -> (f64, f64) {
    (c0, -0.5 * t * t - HALF_LN_2PI - c0.ln())
}

/// A reference's continued-fraction branch: `(t = −u, (c_0, c_1, c_2)) ↦` its two values.
type FromCf = fn(f64, (f64, f64, f64)) -> (f64, f64);

/// `reference(u)` at every `u` of `us`, bit for bit, with the continued fractions of the
/// points in `[−30, −2]` batched ([`mills_cf_many`]); `from_cf(t, tails)` is the reference's
/// continued-fraction branch.
fn reference_many(
    us: &[f64],
    reference: fn(f64) -> (f64, f64),
    from_cf: FromCf,
) -> Vec<(f64, f64)> {
    let in_cf = |u: f64| (TABLE_LO..=CF_BELOW).contains(&u);
    let ts: Vec<f64> = us.iter().filter(|&&u| in_cf(u)).map(|&u| -u).collect();
    let mut tails = mills_cf_many(&ts).into_iter().zip(ts);
    us.iter()
        .map(|&u| {
            if in_cf(u) {
                let (cf, t) = tails.next().expect("one tail per point in the CF range");
                from_cf(t, cf)
            } else {
                reference(u)
            }
        })
        .collect()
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
        mes_from_cf(t, mills_cf(t))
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
        mills_from_cf(t, mills_cf(t).0)
    } else if (0.0..TABLE_HI).contains(&u) {
        upper_pair(u)
    } else {
        super::scores::mills_and_log_cdf(u)
    }
}

/// The `(g, g')` table of the MES entropy term.
pub(crate) fn mes_table() -> &'static PairTable {
    static T: OnceLock<PairTable> = OnceLock::new();
    T.get_or_init(|| PairTable::build_batched(|us| reference_many(us, mes_reference, mes_from_cf)))
}

/// The `(r, log Ψ)` table of the mean-field CDF.
pub(crate) fn mills_table() -> &'static PairTable {
    static T: OnceLock<PairTable> = OnceLock::new();
    T.get_or_init(|| {
        PairTable::build_batched(|us| {
            reference_many(us, mills_reference, |t, cf| mills_from_cf(t, cf.0))
        })
    })
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod timing;
