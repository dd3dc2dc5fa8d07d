//! Exact inverse-CDF sampling of the mean-field CDF and the Gumbel fit by quartiles
//! (thesis ch. 6 §2.6(b)–(c), pitfalls P3, P4, P14).

use super::{check_k, MaxValueSampler, MeanFieldCdf, SampleContext};
use crate::error::{ensure, ensure_finite, Result};
use gp_core::Surrogate;
use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

/// A uniform draw in the open interval `(0, 1)`.
fn open_uniform(rng: &mut dyn RngCore) -> f64 {
    loop {
        let u: f64 = rng.random();
        if u > 0.0 {
            return u;
        }
    }
}

fn floor_at(samples: &mut [f64], floor: Option<f64>) {
    if let Some(f) = floor {
        for s in samples {
            *s = s.max(f);
        }
    }
}

/// Exact sampling of the mean-field CDF (ch. 6 §2.6(b)): `r ~ U(0, 1)`, solve `F̂(z) = r` by
/// bisection in `z` to `z_tol`; `O(K |X̂| log 1/δ)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ExactCdfSampler {
    /// Bisection tolerance `δ` on `z` (1e-6).
    pub z_tol: f64,
    /// `Some(ε)`: floor every sample at `y_max + ε` (as MES-G/MES-R, P3); `None`: no floor.
    pub floor_epsilon: Option<f64>,
}

impl Default for ExactCdfSampler {
    /// `δ = 1e-6`, floor at `y_max + 0.1`.
    fn default() -> Self {
        Self {
            z_tol: 1e-6,
            floor_epsilon: Some(0.1),
        }
    }
}

impl ExactCdfSampler {
    /// `k` samples from `cdf`, floored at `y_max + ε` when configured.
    pub fn sample_cdf(
        &self,
        cdf: &MeanFieldCdf,
        y_max: f64,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f64>> {
        check_k(k)?;
        let mut out = (0..k)
            .map(|_| cdf.quantile(open_uniform(rng), self.z_tol))
            .collect::<Result<Vec<f64>>>()?;
        floor_at(&mut out, self.floor_epsilon.map(|e| y_max + e));
        Ok(out)
    }
}

impl<S: Surrogate + ?Sized> MaxValueSampler<S> for ExactCdfSampler {
    fn sample(
        &self,
        model: &S,
        ctx: &SampleContext<'_>,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f64>> {
        check_k(k)?;
        let cdf = MeanFieldCdf::from_model(model, ctx.mode, ctx.candidates)?;
        self.sample_cdf(&cdf, ctx.y_max, k, rng)
    }
}

/// Where the Gumbel location `a` comes from (P4).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum GumbelLocation {
    /// `a = z_.25 + b log log 4`: the two quartile equations (thesis, default).
    #[default]
    Quartiles,
    /// `a = z_.5 + b log log 2`: the median, as the reference code.
    Median,
}

/// How [`GumbelSampler`] locates the quartiles of `F̂` (both stop once `|F̂(z) − r| < tol`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum QuartileSearch {
    /// Newton's method on the concave `log F̂(z) − log r` from a Gumbel-linear interpolation
    /// of the bracket, with the analytic slope (a few CDF evaluations per quartile; the
    /// default, for speed). Falls back to `Grid` if the slope vanishes.
    #[default]
    Newton,
    /// The [C] procedure: bracket each target on the 100-point grid of `[left, right]`, then
    /// bisect inside the bracketing cell.
    Grid,
}

/// The MES-G sampler (ch. 6 §2.6(c)): fit `G(z) = exp(−exp(−(z − a)/b))` to `F̂` by its
/// quartiles and draw `y* = a − b log(−log r)`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GumbelSampler {
    /// `ε` of step 1 and of the floor `y* ≥ y_max + ε` (0.1, [C]; P3 fixes [C]'s clamp).
    pub epsilon: f64,
    /// Stop bisecting once `|F̂(z) − r| <` this (0.01, [C]).
    pub quantile_tol: f64,
    /// Location rule (P4).
    pub location: GumbelLocation,
    /// Cap on the doublings of the right bracket; past it, fall back to exact sampling (60, P14).
    pub max_doublings: usize,
    /// Grid points bracketing the quartiles (100, [C]).
    pub grid: usize,
    /// Apply the floor `y* ≥ y_max + ε` (step 5, [R]).
    pub floor: bool,
    /// How the quartiles are located.
    #[serde(default)]
    pub search: QuartileSearch,
}

impl Default for GumbelSampler {
    /// `ε = 0.1`, tolerance 0.01, quartile location, 60 doublings, 100 grid points, floored.
    fn default() -> Self {
        Self {
            epsilon: 0.1,
            quantile_tol: 0.01,
            location: GumbelLocation::Quartiles,
            max_doublings: 60,
            grid: 100,
            floor: true,
            search: QuartileSearch::Newton,
        }
    }
}

/// A fitted Gumbel `G(z) = exp(−exp(−(z − a)/b))`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct GumbelFit {
    /// Location `a`.
    pub a: f64,
    /// Scale `b > 0`.
    pub b: f64,
}

/// What the fitting procedure concluded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum GumbelOutcome {
    /// `F̂(y_max) ≥ 0.25`: the maximum is (nearly) observed; every sample is `y_max + ε` (P14).
    Degenerate,
    /// The right bracket did not reach `F̂ ≥ 0.75` within the doubling cap (P14).
    BracketFailed,
    /// A proper fit.
    Fitted(GumbelFit),
}

/// `log log 4 − log log(4/3) = 1.5725…` (ch. 6 §2.6(c) step 4).
fn quartile_denominator() -> f64 {
    4f64.ln().ln() - (4.0f64 / 3.0).ln().ln()
}

impl GumbelSampler {
    fn validate(&self) -> Result<()> {
        ensure(
            self.epsilon.is_finite()
                && self.epsilon >= 0.0
                && self.quantile_tol > 0.0
                && self.quantile_tol < 0.25
                && self.grid >= 2,
            "GumbelSampler",
            || format!("need ε ≥ 0, 0 < quantile_tol < 0.25, grid ≥ 2; got {self:?}"),
        )
    }

    /// Steps 1–4 of §2.6(c): the degenerate test, the bracket, the quartiles and the fit.
    /// Every evaluation is at `z ≥ y_max`, so candidates that cannot matter there are dropped
    /// first ([`MeanFieldCdf::restricted_above`]).
    pub fn fit(&self, cdf: &MeanFieldCdf, y_max: f64) -> Result<GumbelOutcome> {
        self.validate()?;
        ensure_finite("Gumbel y_max", y_max)?;
        let left = y_max;
        let cdf = &cdf.restricted_above(left);
        let f_left = cdf.cdf(left);
        if f_left >= 0.25 {
            return Ok(GumbelOutcome::Degenerate);
        }
        let mut right = cdf.max_upper(5.0);
        if right <= left {
            right = left + cdf.max_sd();
        }
        let mut doublings = 0;
        let mut f_right = cdf.cdf(right);
        while f_right < 0.75 {
            if doublings == self.max_doublings {
                return Ok(GumbelOutcome::BracketFailed);
            }
            right = 2.0 * right - left;
            doublings += 1;
            f_right = cdf.cdf(right);
        }
        let newton = match self.search {
            QuartileSearch::Newton => {
                self.newton_quartiles(cdf, left, right, f_left.ln(), f_right.ln())
            }
            QuartileSearch::Grid => None,
        };
        if let Some(q) = newton {
            return self.finish(q);
        }
        // The [C] bracket of each target r is [z_{i−1}, z_i] with i the first point of the
        // equispaced grid where F̂ ≥ r. F̂ is increasing, so a search over the grid finds the
        // same i with a few evaluations instead of one per grid point: an interpolation search
        // on `G(z) = −log(−log F̂(z))`, which is linear in z when F̂ is a Gumbel CDF (and
        // nearly so in practice), with grid values cached across the three targets. The
        // bracket, and hence the fit, is the same as with a full grid scan.
        let n = self.grid;
        let z_at = |i: usize| left + (right - left) * i as f64 / (n - 1) as f64;
        let mut cache: Vec<Option<f64>> = vec![None; n];
        cache[0] = Some(f_left);
        cache[n - 1] = Some(f_right);
        let f_at = |i: usize, cache: &mut [Option<f64>]| -> f64 {
            *cache[i].get_or_insert_with(|| cdf.cdf(z_at(i)))
        };
        let gumbel_lin = |f: f64| -(-f.max(f64::MIN_POSITIVE).ln()).max(f64::MIN_POSITIVE).ln();
        let mut q = [0.0; 3];
        let mut start = 0;
        for (slot, r) in q.iter_mut().zip([0.25, 0.5, 0.75]) {
            // Invariant: F̂(z_lo) < r ≤ F̂(z_hi) (F̂(z_0) < 0.25, F̂(z_{n−1}) ≥ 0.75).
            let (mut lo, mut hi) = (start, n - 1);
            let target = gumbel_lin(r);
            // Safeguard: after an interpolation step that did not halve the range, bisect.
            let mut bisect_next = false;
            while hi - lo > 1 {
                let width = hi - lo;
                let mid = if bisect_next {
                    (lo + hi) / 2
                } else {
                    let (g_lo, g_hi) = (
                        gumbel_lin(f_at(lo, &mut cache)),
                        gumbel_lin(f_at(hi, &mut cache)),
                    );
                    let frac = if g_hi > g_lo {
                        ((target - g_lo) / (g_hi - g_lo)).clamp(0.0, 1.0)
                    } else {
                        0.5
                    };
                    let guess = lo as f64 + frac * width as f64;
                    (guess.round() as usize).clamp(lo + 1, hi - 1)
                };
                if f_at(mid, &mut cache) >= r {
                    hi = mid;
                } else {
                    lo = mid;
                }
                bisect_next = !bisect_next && 2 * (hi - lo) > width;
            }
            start = lo;
            let (f_lo, f_hi) = (f_at(hi - 1, &mut cache), f_at(hi, &mut cache));
            debug_assert!(f_lo < r && r <= f_hi);
            *slot = self.bisect(cdf, r, z_at(hi - 1), z_at(hi));
        }
        self.finish(q)
    }

    /// Steps 4 of §2.6(c): scale and location from the quartiles `q`.
    fn finish(&self, q: [f64; 3]) -> Result<GumbelOutcome> {
        let b = (q[2] - q[0]) / quartile_denominator();
        ensure(b > 0.0 && b.is_finite(), "Gumbel scale b", || {
            format!("quartiles {q:?} give scale {b}")
        })?;
        let a = match self.location {
            GumbelLocation::Quartiles => q[0] + b * 4f64.ln().ln(),
            GumbelLocation::Median => q[1] + b * 2f64.ln().ln(),
        };
        Ok(GumbelOutcome::Fitted(GumbelFit { a, b }))
    }

    /// The quartiles by Newton's method on `log F̂(z) − log r` inside `[left, right]`
    /// (`F̂(left) < 0.25`, `F̂(right) ≥ 0.75`), each started from the interpolation of
    /// `−log(−log F̂)` (linear for a Gumbel) between the bracket ends; `None` if the slope is
    /// not positive and finite or 50 steps do not reach the tolerance.
    fn newton_quartiles(
        &self,
        cdf: &MeanFieldCdf,
        left: f64,
        right: f64,
        log_f_left: f64,
        log_f_right: f64,
    ) -> Option<[f64; 3]> {
        let lin = |log_f: f64| -(-log_f).max(1e-300).ln();
        let (g_left, g_right) = (lin(log_f_left), lin(log_f_right));
        let mut q = [0.0; 3];
        for (slot, r) in q.iter_mut().zip([0.25f64, 0.5, 0.75]) {
            let log_r = r.ln();
            let frac = ((lin(log_r) - g_left) / (g_right - g_left)).clamp(0.0, 1.0);
            let mut z = if frac.is_finite() {
                left + frac * (right - left)
            } else {
                0.5 * (left + right)
            };
            let mut done = false;
            for _ in 0..50 {
                let (log_f, slope) = cdf.log_cdf_and_slope(z);
                if (log_f.exp() - r).abs() < self.quantile_tol {
                    done = true;
                    break;
                }
                if !(slope > 0.0 && slope.is_finite() && log_f.is_finite()) {
                    return None;
                }
                z = (z - (log_f - log_r) / slope).clamp(left, right);
            }
            if !done {
                return None;
            }
            *slot = z;
        }
        Some(q)
    }

    fn bisect(&self, cdf: &MeanFieldCdf, r: f64, mut lo: f64, mut hi: f64) -> f64 {
        let mut mid = 0.5 * (lo + hi);
        for _ in 0..200 {
            let f = cdf.cdf(mid);
            if (f - r).abs() < self.quantile_tol {
                break;
            }
            if f < r {
                lo = mid;
            } else {
                hi = mid;
            }
            mid = 0.5 * (lo + hi);
        }
        mid
    }

    /// `k` samples of `y*` from `cdf` (steps 1–5 of §2.6(c)); falls back to
    /// [`ExactCdfSampler`] when the bracket fails (P14).
    pub fn sample_cdf(
        &self,
        cdf: &MeanFieldCdf,
        y_max: f64,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f64>> {
        check_k(k)?;
        let floor = self.floor.then_some(y_max + self.epsilon);
        match self.fit(cdf, y_max)? {
            GumbelOutcome::Degenerate => Ok(vec![y_max + self.epsilon; k]),
            GumbelOutcome::BracketFailed => {
                tracing::debug!("Gumbel bracket failed; exact inverse-CDF sampling instead");
                let exact = ExactCdfSampler {
                    z_tol: 1e-6,
                    floor_epsilon: self.floor.then_some(self.epsilon),
                };
                exact.sample_cdf(cdf, y_max, k, rng)
            }
            GumbelOutcome::Fitted(GumbelFit { a, b }) => {
                let mut out: Vec<f64> = (0..k)
                    .map(|_| a - b * (-open_uniform(rng).ln()).ln())
                    .collect();
                floor_at(&mut out, floor);
                Ok(out)
            }
        }
    }
}

impl<S: Surrogate + ?Sized> MaxValueSampler<S> for GumbelSampler {
    fn sample(
        &self,
        model: &S,
        ctx: &SampleContext<'_>,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f64>> {
        check_k(k)?;
        let cdf = MeanFieldCdf::from_model(model, ctx.mode, ctx.candidates)?;
        self.sample_cdf(&cdf, ctx.y_max, k, rng)
    }
}
