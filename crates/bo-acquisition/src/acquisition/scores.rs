//! The per-member rules of PI, EI, GP-UCB, EST and MES (thesis ch. 6 §2.1–2.5) and their
//! constructors over an [`Ensemble`].

use super::fast_normal::{
    fill_g_div, mes_g_sum, mes_score_sums, mes_table, mills_table, SampleOrder,
};
use super::{Ensemble, Marginalised, Score};
use crate::error::{ensure, ensure_finite, Result};
use gp_core::stats::{inv_mills, log_norm_cdf, norm_cdf, norm_pdf, norm_sf};
use serde::{Deserialize, Serialize};

/// Below this `γ` the MES entropy term uses its tail expansion (see [`mes_g`]).
const MES_TAIL: f64 = -30.0;
const HALF_LN_2PI: f64 = 0.918_938_533_204_672_8;

/// `−γ_θ = (μ − θ)/σ`: PI with threshold `θ` (ch. 6 §2.1, in the better-conditioned `−γ` form
/// of [C]) and EST with target `θ` (§2.4). Maximising it minimises `γ_θ(x) = (θ − μ)/σ`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TargetScore {
    /// The target `θ`.
    pub theta: f64,
}

impl Score for TargetScore {
    fn score(&self, mean: f64, sd: f64) -> (f64, f64, f64) {
        let gamma = (self.theta - mean) / sd;
        (-gamma, 1.0 / sd, gamma / sd)
    }
}

/// EI `σ[ψ(γ) − γQ(γ)] = E[(f − θ)^+]` (ch. 6 §2.2), with `∂/∂μ = Q(γ)` and `∂/∂σ = ψ(γ)`
/// (the §2.2 gradient after the `ψ' = −γψ` cancellation).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EiScore {
    /// The incumbent `θ = max_τ y_τ` (best noisy observation, [C] and P10).
    pub theta: f64,
}

impl Score for EiScore {
    fn score(&self, mean: f64, sd: f64) -> (f64, f64, f64) {
        let gamma = (self.theta - mean) / sd;
        let (pdf, q) = (norm_pdf(gamma), norm_sf(gamma));
        let value = sd * (pdf - gamma * q);
        (value.max(0.0), q, pdf)
    }
}

/// The posterior mean `μ` alone: maximised for the recommendation `x̃_t = argmax μ_t`
/// (ch. 6 §6.1), averaged over hyperparameter samples like every acquisition.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct MeanScore;

impl Score for MeanScore {
    fn score(&self, mean: f64, _sd: f64) -> (f64, f64, f64) {
        (mean, 1.0, 0.0)
    }
}

/// The ensemble-averaged posterior mean as an [`super::Acquisition`].
pub fn posterior_mean(ensemble: Ensemble<'_>) -> Result<Marginalised<'_, MeanScore>> {
    per_member(ensemble, |_, _| MeanScore)
}

/// GP-UCB `μ + λσ` (ch. 6 §2.3).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UcbScore {
    /// The exploration weight `λ_t`.
    pub lambda: f64,
}

impl Score for UcbScore {
    fn score(&self, mean: f64, sd: f64) -> (f64, f64, f64) {
        (mean + self.lambda * sd, 1.0, self.lambda)
    }
}

/// MES with `K` max-value samples (ch. 6 §2.5): `(1/K) Σ_{y*} g((y* − μ)/σ)`. The samples
/// are fixed at construction, together with the order the batched `K`-sums evaluate them in
/// (sorted once here, not per candidate); serialised as `{"samples": [...]}`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "MesSamples", into = "MesSamples")]
pub struct MesScore {
    /// The samples `Y*` of this member (K ≥ 1, finite: [`mes`] checks).
    samples: Vec<f64>,
    /// Their evaluation order, `SampleOrder::new(&samples)`.
    order: SampleOrder,
}

/// The serialised form of [`MesScore`].
#[derive(Serialize, Deserialize)]
struct MesSamples {
    samples: Vec<f64>,
}

impl From<MesSamples> for MesScore {
    fn from(s: MesSamples) -> Self {
        Self::new(s.samples)
    }
}

impl From<MesScore> for MesSamples {
    fn from(s: MesScore) -> Self {
        Self { samples: s.samples }
    }
}

impl MesScore {
    /// The MES rule of one member with max-value samples `Y*` (ch. 6 §2.5; [`mes`] checks
    /// that there is at least one and that all are finite).
    pub fn new(samples: Vec<f64>) -> Self {
        let order = SampleOrder::new(&samples);
        Self { samples, order }
    }

    /// The samples `Y*`, in the order given.
    pub fn samples(&self) -> &[f64] {
        &self.samples
    }
}

impl Score for MesScore {
    /// With `γ = (y* − μ)/σ`: `(1/K) Σ g(γ)`, and by `∂γ/∂μ = −1/σ`, `∂γ/∂σ = −γ/σ` the
    /// partials `−(1/K) Σ g'(γ)/σ` and `−(1/K) Σ g'(γ)γ/σ` (summed in sample order,
    /// [`mes_score_sums`]).
    fn score(&self, mean: f64, sd: f64) -> (f64, f64, f64) {
        let (value, dgamma_mean, dgamma_sd) = mes_score_sums(&self.samples, &self.order, mean, sd);
        let k = self.samples.len() as f64;
        (value / k, dgamma_mean / k, dgamma_sd / k)
    }

    /// `(1/K) Σ g((y* − μ)/σ)`, with `(y* − μ)·(1/σ)` and the sum in sample order
    /// ([`mes_g_sum`]).
    fn value(&self, mean: f64, sd: f64) -> f64 {
        let inv_sd = 1.0 / sd;
        mes_g_sum(&self.samples, &self.order, mean, inv_sd) / self.samples.len() as f64
    }

    /// `g` is decreasing, so the average lies in `[g((y*_max − μ)/σ), g((y*_min − μ)/σ)]`.
    fn bounds(&self, mean: f64, sd: f64, prep: (f64, f64)) -> Option<(f64, f64)> {
        let (lo, hi) = prep;
        Some((fast_mes_g((hi - mean) / sd), fast_mes_g((lo - mean) / sd)))
    }

    /// [`Score::bounds`] for every candidate, the evaluations of `g` four at a time
    /// ([`fill_g_div`]: bit for bit the pointwise bounds).
    fn add_bounds_many(
        &self,
        means: &[f64],
        sds: &[f64],
        prep: (f64, f64),
        w: f64,
        lower: &mut [f64],
        upper: &mut [f64],
    ) {
        let (lo, hi) = prep;
        let (mut g_lo, mut g_hi) = ([0.0; 64], [0.0; 64]);
        let n = means.len().min(sds.len()).min(lower.len()).min(upper.len());
        let mut start = 0;
        while start < n {
            let len = g_lo.len().min(n - start);
            let (ms, ss) = (&means[start..start + len], &sds[start..start + len]);
            fill_g_div::<true>(hi, ms, ss, &mut g_lo[..len]);
            fill_g_div::<true>(lo, ms, ss, &mut g_hi[..len]);
            for k in 0..len {
                lower[start + k] += w * g_lo[k];
                upper[start + k] += w * g_hi[k];
            }
            start += len;
        }
    }

    /// `(min, max)` of the samples.
    fn bound_prep(&self) -> (f64, f64) {
        self.samples
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &y| {
                (a.min(y), b.max(y))
            })
    }

    /// The same monotonicity bin by bin: with the sorted samples cut into `B` bins of nearly
    /// equal counts `n_b` at edges `e_0 ≤ … ≤ e_B` (each bin's samples lie in
    /// `[e_b, e_{b+1}]`), `(1/K) Σ_b n_b g((e_{b+1} − μ)/σ) ≤ α ≤ (1/K) Σ_b n_b g((e_b − μ)/σ)`:
    /// `B + 1` evaluations of `g`, and a gap `B` times smaller than [`Score::bounds`]'s.
    fn refined_bounds(&self, mean: f64, sd: f64, prep: &[f64]) -> Option<(f64, f64)> {
        if prep.len() < 3 {
            return None;
        }
        let b = (prep.len() - 1) / 2;
        let (edges, counts) = prep.split_at(b + 1);
        let inv_sd = 1.0 / sd;
        // (Scalar: the edges spread over several table cells, where the four-lane kernel
        // gains nothing.)
        let mut g_prev = fast_mes_g((edges[0] - mean) * inv_sd);
        let (mut lo, mut hi) = (0.0, 0.0);
        for (e, n) in edges[1..].iter().zip(counts) {
            let g_next = fast_mes_g((e - mean) * inv_sd);
            hi += n * g_prev;
            lo += n * g_next;
            g_prev = g_next;
        }
        let k = self.samples.len() as f64;
        Some((lo / k, hi / k))
    }

    /// The upper refined bounds for every candidate, the evaluations of `g` four candidates
    /// at a time per edge ([`fill_g_div`]: bit for bit [`Score::refined_bounds`]'s).
    fn add_refined_upper_many(
        &self,
        means: &[f64],
        sds: &[f64],
        prep: &[f64],
        w: f64,
        out: &mut [f64],
    ) -> bool {
        const CHUNK: usize = 64;
        if prep.len() < 3 {
            return false;
        }
        let b = (prep.len() - 1) / 2;
        let (edges, counts) = prep.split_at(b + 1);
        let k = self.samples.len() as f64;
        let (mut inv, mut g, mut hi) = ([0.0; CHUNK], [0.0; CHUNK], [0.0; CHUNK]);
        let n = means.len().min(sds.len()).min(out.len());
        let mut start = 0;
        while start < n {
            let len = CHUNK.min(n - start);
            let ms = &means[start..start + len];
            for (v, &s) in inv.iter_mut().zip(&sds[start..start + len]) {
                *v = 1.0 / s;
            }
            hi[..len].fill(0.0);
            for (&e, &cnt) in edges[..b].iter().zip(counts) {
                fill_g_div::<false>(e, ms, &inv[..len], &mut g[..len]);
                for (h, &gv) in hi[..len].iter_mut().zip(&g[..len]) {
                    *h += cnt * gv;
                }
            }
            for (o, &h) in out[start..start + len].iter_mut().zip(&hi[..len]) {
                *o += w * (h / k);
            }
            start += len;
        }
        true
    }

    /// `min_j |y*_j| · 2⁻⁵⁵`: every evaluation here sees `μ` only through `y*_j − μ` (value,
    /// bounds and refined bounds, whose edges are samples), and for `|μ|` below a quarter ulp
    /// of every `y*_j` that difference rounds to `y*_j` itself (`ulp(y) > |y| · 2⁻⁵³`; a
    /// quarter, since the spacing just below a power of two is half an ulp). `0` when a sample
    /// is `0`.
    fn neutral_mean_radius(&self) -> f64 {
        let smallest = self
            .samples
            .iter()
            .fold(f64::INFINITY, |a, &y| a.min(y.abs()));
        if smallest.is_finite() {
            smallest * f64::powi(2.0, -55)
        } else {
            0.0
        }
    }

    /// `[e_0, …, e_B, n_0, …, n_{B−1}]` for `B = ⌊K/10⌋` bins, at most [`MES_BINS`] (empty, no
    /// refined stage, for `K < 20`, where the exact sum is as cheap).
    fn refine_prep(&self) -> Vec<f64> {
        let k = self.samples.len();
        let b = (k / 10).min(MES_BINS);
        if b < 2 {
            return Vec::new();
        }
        let mut sorted = self.samples.clone();
        sorted.sort_by(f64::total_cmp);
        let start = |i: usize| i * k / b;
        let mut prep: Vec<f64> = (0..b).map(|i| sorted[start(i)]).collect();
        prep.push(sorted[k - 1]);
        prep.extend((0..b).map(|i| (start(i + 1) - start(i)) as f64));
        prep
    }
}

/// Most bins of [`MesScore`]'s refined bounds.
const MES_BINS: usize = 10;

/// [`mes_g`] from the piecewise-polynomial table on `[−30, 8)` (relative difference to the
/// exact form below `1e-13`, see [`super::fast_normal`]), the exact form elsewhere.
#[inline]
pub(crate) fn fast_mes_g(u: f64) -> f64 {
    mes_table().first(u).unwrap_or_else(|| mes_g(u))
}

/// [`mes_g_and_prime`] from the table on `[−30, 8)`, the exact forms elsewhere.
#[inline]
pub(crate) fn fast_mes_g_and_prime(u: f64) -> (f64, f64) {
    mes_table().pair(u).unwrap_or_else(|| mes_g_and_prime(u))
}

/// `(r(u), log Ψ(u))` (inverse Mills ratio and log-CDF) from the table on `[−30, 8)`; the exact
/// forms elsewhere ([`mills_and_log_cdf`] on `[−30, ∞)`, the Mills series of gp-core below).
#[inline]
pub(crate) fn fast_mills_and_log_cdf(u: f64) -> (f64, f64) {
    mills_table().pair(u).unwrap_or_else(|| {
        if u < MES_TAIL {
            (inv_mills(u), log_norm_cdf(u))
        } else {
            mills_and_log_cdf(u)
        }
    })
}

/// `log Ψ(u)`: the second value of [`fast_mills_and_log_cdf`], bit for bit.
#[inline]
pub(crate) fn fast_log_norm_cdf(u: f64) -> f64 {
    // Outside the table gp-core's log Ψ is the same arithmetic as mills_and_log_cdf's.
    mills_table().second(u).unwrap_or_else(|| log_norm_cdf(u))
}

/// The MES entropy reduction for one sample, `g(u) = u ψ(u)/(2Ψ(u)) − log Ψ(u)` (ch. 6 §2.5,
/// the truncated-Gaussian entropy difference). Strictly decreasing; `g(u) → 0` as `u → ∞`
/// and `g(u) = log(−u) + ½ log(2π/e) + 2/u² − 7.5/u⁴ + O(u⁻⁶)` as `u → −∞`.
///
/// For `u < −30` it is evaluated as `½ u²(S − 1)/S + log(−u) + ½ log 2π − log S` with the
/// Mills series `S = 1 − u⁻² + 3u⁻⁴ − 15u⁻⁶ + 105u⁻⁸` (`Ψ(u) = ψ(u) S/(−u)`), which avoids
/// the cancellation between the two ~`u²/2` terms of the direct form.
pub fn mes_g(u: f64) -> f64 {
    if u < MES_TAIL {
        let z = 1.0 / (u * u);
        let s_minus_1 = -z * (1.0 - z * (3.0 - z * (15.0 - z * 105.0)));
        let s = 1.0 + s_minus_1;
        // ½ u² (S − 1)/S, with u²(S − 1) = −1 + 3z − 15z² + 105z³.
        let u2_sm1 = -1.0 + z * (3.0 - z * (15.0 - z * 105.0));
        0.5 * u2_sm1 / s + (-u).ln() + HALF_LN_2PI - s.ln()
    } else {
        // One erfc per call: r = ψ/Ψ and log Ψ from the same Ψ (or from Q = 1 − Ψ above 5,
        // where log Ψ = log1p(−Q) keeps g's tiny values accurate).
        let (r, log_cdf) = mills_and_log_cdf(u);
        0.5 * u * r - log_cdf
    }
}

/// `(ψ(u)/Ψ(u), log Ψ(u))` for `u ≥ −30` from one `erfc` evaluation.
#[inline]
pub(crate) fn mills_and_log_cdf(u: f64) -> (f64, f64) {
    let pdf = norm_pdf(u);
    if u > 5.0 {
        let q = norm_sf(u);
        (pdf / (1.0 - q), (-q).ln_1p())
    } else {
        let cdf = norm_cdf(u);
        (pdf / cdf, cdf.ln())
    }
}

/// `(g(u), g'(u))` sharing one `erfc` evaluation (see [`mes_g`], [`mes_g_prime`]).
pub fn mes_g_and_prime(u: f64) -> (f64, f64) {
    if u < MES_TAIL {
        (mes_g(u), mes_g_prime(u))
    } else {
        let (r, log_cdf) = mills_and_log_cdf(u);
        (0.5 * u * r - log_cdf, -0.5 * r * (1.0 + u * u + u * r))
    }
}

/// `g'(u) = −½ r(u)(1 + u² + u r(u))`, `r = ψ/Ψ` the inverse Mills ratio (ch. 6 §2.5).
///
/// For `u < −30`, `1 + u² + u r = (2z − 12z² + 90z³ + 105z⁴)/S` with `z = u⁻²` (the same Mills
/// series as [`mes_g`]), free of cancellation; `r = −u/S` there.
pub fn mes_g_prime(u: f64) -> f64 {
    if u < MES_TAIL {
        let z = 1.0 / (u * u);
        let s = 1.0 - z * (1.0 - z * (3.0 - z * (15.0 - z * 105.0)));
        let bracket = z * (2.0 - z * (12.0 - z * (90.0 + z * 105.0))) / s;
        let r = -u / s;
        -0.5 * r * bracket
    } else {
        let r = mills_and_log_cdf(u).0;
        -0.5 * r * (1.0 + u * u + u * r)
    }
}

/// The constants of the continuous-domain GP-UCB schedule (ch. 6 §2.3, Srinivas et al. Thm 2).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct UcbParams {
    /// Failure probability `δ` (0.01).
    pub delta: f64,
    /// Lipschitz-tail constant `a` (1).
    pub a: f64,
    /// Lipschitz-tail constant `b` (1).
    pub b: f64,
    /// Domain width `r = max_j (hi_j − lo_j)` (1 on the unit cube, [R]).
    pub r: f64,
}

impl Default for UcbParams {
    /// `δ = 0.01`, `a = b = r = 1` (ch. 6 §2.3).
    fn default() -> Self {
        Self {
            delta: 0.01,
            a: 1.0,
            b: 1.0,
            r: 1.0,
        }
    }
}

/// `λ_t = sqrt(2 log(2π²t²/(3δ)) + 2d log(t² d b r sqrt(log(4da/δ))))` for iteration `t ≥ 1`
/// in dimension `d ≥ 1` (ch. 6 §2.3, the [C] formula).
pub fn ucb_lambda(t: usize, d: usize, p: &UcbParams) -> Result<f64> {
    ensure(t >= 1 && d >= 1, "ucb_lambda t, d", || {
        format!("need t ≥ 1 and d ≥ 1, got t = {t}, d = {d}")
    })?;
    ensure(
        p.delta > 0.0 && p.delta < 1.0 && p.a > 0.0 && p.b > 0.0 && p.r > 0.0,
        "UcbParams",
        || format!("need 0 < δ < 1 and a, b, r > 0, got {p:?}"),
    )?;
    let (t, d) = (t as f64, d as f64);
    let pi2 = std::f64::consts::PI * std::f64::consts::PI;
    let inner = (4.0 * d * p.a / p.delta).ln().sqrt();
    let sq = 2.0 * (2.0 * pi2 * t * t / (3.0 * p.delta)).ln()
        + 2.0 * d * (t * t * d * p.b * p.r * inner).ln();
    ensure_finite("ucb_lambda", sq.max(0.0).sqrt())
}

fn per_member<R: Score>(
    ensemble: Ensemble<'_>,
    rule: impl Fn(usize, f64) -> R,
) -> Result<Marginalised<'_, R>> {
    let rules = ensemble
        .members()
        .iter()
        .enumerate()
        .map(|(i, m)| rule(i, m.noise_var()))
        .collect();
    Marginalised::new(ensemble, rules)
}

/// PI with threshold `θ_η = y_max + σ_η` per member, `σ_η` that member's noise standard
/// deviation (ch. 6 §2.1, P10).
pub fn pi(ensemble: Ensemble<'_>, y_max: f64) -> Result<Marginalised<'_, TargetScore>> {
    ensure_finite("PI incumbent y_max", y_max)?;
    per_member(ensemble, |_, noise_var| TargetScore {
        theta: y_max + noise_var.max(0.0).sqrt(),
    })
}

/// EI with the noisy incumbent `θ = y_max = max_τ y_τ` (ch. 6 §2.2).
pub fn ei(ensemble: Ensemble<'_>, y_max: f64) -> Result<Marginalised<'_, EiScore>> {
    ensure_finite("EI incumbent y_max", y_max)?;
    per_member(ensemble, |_, _| EiScore { theta: y_max })
}

/// GP-UCB with weight `lambda` (e.g. [`ucb_lambda`], or [`super::est_equivalent_ucb_lambda`]).
pub fn ucb(ensemble: Ensemble<'_>, lambda: f64) -> Result<Marginalised<'_, UcbScore>> {
    ensure_finite("UCB lambda", lambda)?;
    per_member(ensemble, |_, _| UcbScore { lambda })
}

/// EST with one target per member (`f*`, a known upper bound, or [`super::m_hat`] computed
/// under that member; ch. 6 §2.4): maximises the average of `−γ_{θ_η}^η(x)`.
pub fn est<'a>(ensemble: Ensemble<'a>, thetas: &[f64]) -> Result<Marginalised<'a, TargetScore>> {
    for &t in thetas {
        ensure_finite("EST target", t)?;
    }
    let rules = thetas.iter().map(|&theta| TargetScore { theta }).collect();
    Marginalised::new(ensemble, rules)
}

/// MES with `samples[η]` = the `K ≥ 1` max-value samples drawn under member `η` (ch. 6 §2.5).
/// `K = 0` or a non-finite sample is an error.
pub fn mes(ensemble: Ensemble<'_>, samples: Vec<Vec<f64>>) -> Result<Marginalised<'_, MesScore>> {
    for s in &samples {
        ensure(!s.is_empty(), "MES samples", || {
            "K = 0: MES needs at least one max-value sample per ensemble member".into()
        })?;
        for &v in s {
            ensure_finite("MES max-value sample", v)?;
        }
    }
    let rules = samples.into_iter().map(MesScore::new).collect();
    Marginalised::new(ensemble, rules)
}
