//! The mean-field CDF of the maximum over a finite set (thesis ch. 6 §2.6(a)).

use crate::acquisition::{log_cdf_and_slope_sum, log_cdf_sum};
use crate::acquisition::{sd_for, Ensemble};
use crate::error::{ensure, AcqError, Result};
use faer::MatRef;
use gp_core::{Surrogate, VarianceMode};
use rayon::prelude::*;

/// Above this `γ`, `log Ψ(γ) > −1e-17` (see [`MeanFieldCdf::restricted_above`]).
const PRUNE_GAMMA: f64 = 8.5;

/// Candidates per parallel partial sum of [`MeanFieldCdf::log_cdf`].
const CDF_CHUNK: usize = 2048;

/// `F̂(z) = Pr̂[y* < z] = Π_{x∈X̂} Ψ((z − μ(x))/σ(x))`: the CDF of `max_{x∈X̂} f(x)` when the
/// `f(x)` are treated as independent (ch. 6 §2.6(a)), held as the means and standard
/// deviations over `X̂` and evaluated in log space.
#[derive(Debug, Clone, PartialEq)]
pub struct MeanFieldCdf {
    means: Vec<f64>,
    sds: Vec<f64>,
}

impl MeanFieldCdf {
    /// From means and standard deviations over `X̂` (same non-zero length, finite, `σ > 0`).
    pub fn new(means: Vec<f64>, sds: Vec<f64>) -> Result<Self> {
        if means.len() != sds.len() {
            return Err(AcqError::DimensionMismatch {
                what: "mean-field CDF: one sd per mean",
                expected: means.len(),
                got: sds.len(),
            });
        }
        ensure(!means.is_empty(), "mean-field CDF candidates", || {
            "the candidate set X̂ is empty".into()
        })?;
        for (i, (&m, &s)) in means.iter().zip(&sds).enumerate() {
            ensure(
                m.is_finite() && s.is_finite() && s > 0.0,
                "mean-field CDF moments",
                || format!("candidate {i} has mean {m} and sd {s}; need finite mean, sd > 0"),
            )?;
        }
        Ok(Self { means, sds })
    }

    /// Over the rows of `candidates`, under member `i` of `ensemble` (its variance mode).
    pub fn from_member(
        ensemble: &Ensemble<'_>,
        i: usize,
        candidates: MatRef<'_, f64>,
    ) -> Result<Self> {
        let (means, sds) = ensemble.moments_many(i, candidates)?;
        Self::new(means, sds)
    }

    /// Over the rows of `candidates`, under `model` with variance `mode`.
    pub fn from_model<S: Surrogate + ?Sized>(
        model: &S,
        mode: VarianceMode,
        candidates: MatRef<'_, f64>,
    ) -> Result<Self> {
        let (means, vars) = model.predict_many(candidates)?;
        let noise = model.noise_var();
        let sds = vars.iter().map(|&v| sd_for(mode, v, noise)).collect();
        Self::new(means, sds)
    }

    /// The same CDF for arguments `z ≥ left` only: drops every candidate with
    /// `(left − μ)/σ > 8.5`, whose factor `Ψ(γ_z) ≥ Ψ(8.5) = 1 − 9.5e-18` is 1 to double
    /// precision there (so `log F̂` changes by less than `1e-17` per dropped candidate). Keeps at
    /// least one candidate. Speeds up the Gumbel fit, which only looks right of `y_max`.
    pub fn restricted_above(&self, left: f64) -> Self {
        let keep: Vec<usize> = (0..self.means.len())
            .filter(|&i| (left - self.means[i]) / self.sds[i] <= PRUNE_GAMMA)
            .collect();
        if keep.is_empty() {
            let (_, i) = self.min_gamma(left);
            return Self {
                means: vec![self.means[i]],
                sds: vec![self.sds[i]],
            };
        }
        Self {
            means: keep.iter().map(|&i| self.means[i]).collect(),
            sds: keep.iter().map(|&i| self.sds[i]).collect(),
        }
    }

    /// The means and standard deviations over `X̂`.
    pub fn into_parts(self) -> (Vec<f64>, Vec<f64>) {
        (self.means, self.sds)
    }

    /// Means over `X̂`.
    pub fn means(&self) -> &[f64] {
        &self.means
    }

    /// Standard deviations over `X̂`.
    pub fn sds(&self) -> &[f64] {
        &self.sds
    }

    /// `log F̂(z) = Σ log Ψ(γ_z(x))`: partial sums over fixed chunks of candidates, computed in
    /// parallel and added in chunk order, so the result does not depend on the thread count.
    /// `log Ψ` comes from the piecewise-polynomial kernel of `acquisition::fast_normal`
    /// (relative difference to the exact form below 1e-13), the exact form outside `[−30, 8)`.
    pub fn log_cdf(&self, z: f64) -> f64 {
        // (In order within a chunk, four candidates at a time where the CPU allows: bit for
        // bit the sequential sum.)
        let chunk_sum = |ms: &[f64], ss: &[f64]| -> f64 { log_cdf_sum(z, ms, ss) };
        if self.means.len() <= CDF_CHUNK {
            // One chunk: the same sum without a round trip through the thread pool.
            return [chunk_sum(&self.means, &self.sds)].iter().sum();
        }
        let partial: Vec<f64> = self
            .means
            .par_chunks(CDF_CHUNK)
            .zip(self.sds.par_chunks(CDF_CHUNK))
            .map(|(ms, ss)| chunk_sum(ms, ss))
            .collect();
        partial.iter().sum()
    }

    /// `(log F̂(z), d log F̂/dz)` with `d log F̂/dz = Σ_x r(γ_z(x))/σ(x)`, `r = ψ/Ψ` the inverse
    /// Mills ratio; chunked like [`MeanFieldCdf::log_cdf`] (same value, thread-count
    /// independent). `log F̂` is concave in `z`, so Newton's method on it converges from any
    /// start inside a bracket.
    pub fn log_cdf_and_slope(&self, z: f64) -> (f64, f64) {
        let chunk_sum = |ms: &[f64], ss: &[f64]| -> (f64, f64) { log_cdf_and_slope_sum(z, ms, ss) };
        let add = |(a, b): (f64, f64), &(c, d): &(f64, f64)| (a + c, b + d);
        if self.means.len() <= CDF_CHUNK {
            return [chunk_sum(&self.means, &self.sds)]
                .iter()
                .fold((0.0, 0.0), add);
        }
        let partial: Vec<(f64, f64)> = self
            .means
            .par_chunks(CDF_CHUNK)
            .zip(self.sds.par_chunks(CDF_CHUNK))
            .map(|(ms, ss)| chunk_sum(ms, ss))
            .collect();
        partial.iter().fold((0.0, 0.0), add)
    }

    /// `F̂(z)`.
    pub fn cdf(&self, z: f64) -> f64 {
        self.log_cdf(z).exp()
    }

    /// `max_x μ(x)`.
    pub fn max_mean(&self) -> f64 {
        self.means.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// `max_x σ(x)`.
    pub fn max_sd(&self) -> f64 {
        self.sds.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    }

    /// `max_x μ(x) + k σ(x)`.
    pub fn max_upper(&self, k: f64) -> f64 {
        self.means
            .iter()
            .zip(&self.sds)
            .map(|(&m, &s)| m + k * s)
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// `min_x γ_θ(x) = min_x (θ − μ(x))/σ(x)` and its argmin (first on ties).
    pub fn min_gamma(&self, theta: f64) -> (f64, usize) {
        let mut best = (f64::INFINITY, 0);
        for (i, (&m, &s)) in self.means.iter().zip(&self.sds).enumerate() {
            let g = (theta - m) / s;
            if g < best.0 {
                best = (g, i);
            }
        }
        best
    }

    /// The `p`-quantile `F̂⁻¹(p)`, `p ∈ (0, 1)`, by bracketing then bisection in `z` to
    /// absolute tolerance `z_tol` (ch. 6 §2.6(b)). `F̂` is continuous and strictly increasing.
    pub fn quantile(&self, p: f64, z_tol: f64) -> Result<f64> {
        ensure(p > 0.0 && p < 1.0, "mean-field quantile p", || {
            format!("{p} is not in (0, 1)")
        })?;
        ensure(
            z_tol > 0.0 && z_tol.is_finite(),
            "mean-field quantile z_tol",
            || format!("{z_tol} must be positive and finite"),
        )?;
        let log_p = p.ln();
        let step0 = self.max_sd();
        // F̂(max μ) ≤ 1/2 for every candidate set; walk down/up with doubling steps.
        let (mut lo, mut hi) = (self.max_mean(), self.max_upper(5.0));
        let mut step = step0;
        let mut tries = 0;
        while self.log_cdf(lo) > log_p {
            lo -= step;
            step *= 2.0;
            tries += 1;
            ensure(tries <= 200, "mean-field quantile", || {
                format!("no lower bracket for p = {p}")
            })?;
        }
        step = step0;
        tries = 0;
        while self.log_cdf(hi) < log_p {
            hi += step;
            step *= 2.0;
            tries += 1;
            ensure(tries <= 200, "mean-field quantile", || {
                format!("no upper bracket for p = {p}")
            })?;
        }
        while hi - lo > z_tol {
            let mid = 0.5 * (lo + hi);
            if mid <= lo || mid >= hi {
                break;
            }
            if self.log_cdf(mid) < log_p {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        Ok(0.5 * (lo + hi))
    }
}
