//! Entropy search (Hennig & Schuler 2012), the ch. 6 §2.7 baseline:
//! `α(x) = H[p_max] − E_{y ~ p(y | D, x)} H[p_max | D ∪ {(x, y)}]`, with `p_max` the
//! distribution of the argmax over `r` representer points drawn roughly in proportion to EI.
//!
//! `p_max` is approximated by Monte Carlo (the brief allows MC in place of the paper's EP):
//! `S` joint posterior draws `F_s = m_R + L_R z_s` of `f` at the representer points, fixed when
//! the acquisition is built (common random numbers for every `x`). For a query `x` the draws
//! are updated to an observation `y` by pathwise (Matheron) conditioning,
//! `F_s | y = F_s + k_t(R, x)(y − y_s)/(v(x) + σ²)`, with `y_s = f_s(x) + ε_s` drawn jointly with
//! `F_s` (`f_s(x) = m(x) + gᵀz_s + √(v(x) − gᵀg) ξ_s`, `g = L_R⁻¹ k_t(R, x)`). The expectation
//! over `y` uses the `Q` stratified nodes `y_q = m(x) + √(v(x) + σ²) Ψ⁻¹((q + ½)/Q)`; this
//! replaces the paper's local expansion in `y`. Entropies are of the discrete `p_max` over the
//! representer points (the base-measure term of the paper cancels in expectation).
//!
//! The value is piecewise constant in `x` (argmax counts), so its finite-difference gradient is
//! mostly zero and the §6.2 local run usually keeps the best candidate.

use crate::acquisition::{Acquisition, EiScore, Score};
use crate::error::{ensure, AcqError, Result};
use crate::optimize::uniform_points;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, MatRef, Par};
use gp_core::stats::norm_quantile;
use gp_core::{cholesky_with_jitter, ExactGp, JitterPolicy, Kernel, Surrogate};
use rand::{Rng, RngCore};
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

/// Settings of ES.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EsConfig {
    /// Representer points `r` (50, Hennig & Schuler).
    pub n_representers: usize,
    /// Uniform pool the representer points are drawn from, ∝ EI (1000).
    pub n_pool: usize,
    /// Joint posterior draws `S` for `p_max` (500).
    pub n_samples: usize,
    /// Quadrature nodes `Q` over `y` (10).
    pub n_y: usize,
    /// Central finite-difference step for `∇α` (1e-6).
    pub fd_step: f64,
}

impl Default for EsConfig {
    /// 50 representers from a pool of 1000, 500 draws, 10 `y` nodes, step 1e-6.
    fn default() -> Self {
        Self {
            n_representers: 50,
            n_pool: 1000,
            n_samples: 500,
            n_y: 10,
            fd_step: 1e-6,
        }
    }
}

/// Entropy of the argmax counts `counts` (summing to `total`), in nats.
fn count_entropy(counts: &[u32], total: f64) -> f64 {
    counts
        .iter()
        .filter(|&&c| c > 0)
        .map(|&c| {
            let p = c as f64 / total;
            -p * p.ln()
        })
        .sum()
}

fn argmax(v: impl Iterator<Item = f64>) -> usize {
    let mut best = (f64::NEG_INFINITY, 0);
    for (i, x) in v.enumerate() {
        if x > best.0 {
            best = (x, i);
        }
    }
    best.1
}

/// One hyperparameter sample with its representer points and draws (model units).
#[derive(Debug, Clone)]
struct EsMember<'a, K: Kernel> {
    gp: &'a ExactGp<K>,
    /// Representer points (r×d).
    reps: Mat<f64>,
    /// `L⁻¹ k(X, R)` (n×r).
    v_reps: Mat<f64>,
    /// Cholesky factor of `k_t(R, R)` (r×r).
    chol_r: Mat<f64>,
    /// Base normals `z` (r×S), draws `F = m_R + L_R z` (r×S), and `ξ_s`, `ε_s`.
    z: Mat<f64>,
    draws: Mat<f64>,
    xi: Vec<f64>,
    eps: Vec<f64>,
    /// `H[p_max]` of the unconditioned draws.
    h0: f64,
}

/// ES over an ensemble of GPs (|E| ≥ 1), averaged over members (ch. 6 §2.5). Larger is
/// better; the value approximates `I({x, y}; x* | D)` in nats.
#[derive(Debug, Clone)]
pub struct Es<'a, K: Kernel> {
    members: Vec<EsMember<'a, K>>,
    nodes: Vec<f64>,
    fd_step: f64,
}

impl<'a, K: Kernel> Es<'a, K> {
    /// ES with representer points drawn per member ∝ EI over `y_max` from `n_pool` uniform
    /// points of `bounds` (without replacement), and fixed posterior draws.
    pub fn new(
        members: &[&'a ExactGp<K>],
        y_max: f64,
        bounds: &[(f64, f64)],
        cfg: &EsConfig,
        rng: &mut dyn RngCore,
    ) -> Result<Self> {
        ensure(!members.is_empty(), "ES ensemble", || {
            "need at least one GP".into()
        })?;
        crate::error::ensure_finite("ES incumbent y_max", y_max)?;
        ensure(
            cfg.n_representers >= 1
                && cfg.n_pool >= cfg.n_representers
                && cfg.n_samples >= 1
                && cfg.n_y >= 1
                && cfg.fd_step > 0.0
                && cfg.fd_step.is_finite(),
            "EsConfig",
            || {
                format!(
                    "need n_representers ≥ 1, n_pool ≥ n_representers, n_samples ≥ 1, n_y ≥ 1, \
                     fd_step > 0; got {cfg:?}"
                )
            },
        )?;
        crate::optimize::check_bounds(bounds, members[0].dim())?;
        let out = members
            .iter()
            .map(|gp| {
                let pool = uniform_points(bounds, cfg.n_pool, rng);
                let (means, vars) = gp.predict_many(pool.as_ref())?;
                let rule = EiScore { theta: y_max };
                let noise = gp.noise_var();
                let weights: Vec<f64> = means
                    .iter()
                    .zip(&vars)
                    .map(|(&m, &v)| rule.value(m, (v + noise).sqrt()).max(0.0))
                    .collect();
                let idx = weighted_without_replacement(&weights, cfg.n_representers, rng);
                let reps = Mat::from_fn(idx.len(), pool.ncols(), |i, j| pool[(idx[i], j)]);
                EsMember::new(gp, reps, cfg.n_samples, rng)
            })
            .collect::<Result<Vec<_>>>()?;
        Self::assemble(out, cfg)
    }

    /// ES with the given representer points (rows of `reps`, shared by every member).
    pub fn with_representers(
        members: &[&'a ExactGp<K>],
        reps: MatRef<'_, f64>,
        cfg: &EsConfig,
        rng: &mut dyn RngCore,
    ) -> Result<Self> {
        ensure(
            !members.is_empty() && reps.nrows() >= 1,
            "ES representers",
            || "need at least one GP and one representer point".into(),
        )?;
        let out = members
            .iter()
            .map(|gp| {
                if reps.ncols() != gp.dim() {
                    return Err(AcqError::DimensionMismatch {
                        what: "ES representer points (columns)",
                        expected: gp.dim(),
                        got: reps.ncols(),
                    });
                }
                EsMember::new(gp, reps.to_owned(), cfg.n_samples, rng)
            })
            .collect::<Result<Vec<_>>>()?;
        Self::assemble(out, cfg)
    }

    fn assemble(members: Vec<EsMember<'a, K>>, cfg: &EsConfig) -> Result<Self> {
        let step_ok = cfg.fd_step > 0.0 && cfg.fd_step.is_finite();
        ensure(cfg.n_y >= 1 && step_ok, "EsConfig", || {
            format!("need n_y ≥ 1 and a finite fd_step > 0; got {cfg:?}")
        })?;
        let q = cfg.n_y as f64;
        let nodes = (0..cfg.n_y)
            .map(|i| norm_quantile((i as f64 + 0.5) / q))
            .collect();
        Ok(Self {
            members,
            nodes,
            fd_step: cfg.fd_step,
        })
    }

    /// The representer points of member `i` (rows).
    pub fn representers(&self, i: usize) -> MatRef<'_, f64> {
        self.members[i].reps.as_ref()
    }

    /// `p_max` over the representer points of member `i` from the fixed draws.
    pub fn p_max(&self, i: usize) -> Vec<f64> {
        let mem = &self.members[i];
        let (r, s) = (mem.draws.nrows(), mem.draws.ncols());
        let mut counts = vec![0.0; r];
        for c in 0..s {
            counts[argmax((0..r).map(|k| mem.draws[(k, c)]))] += 1.0;
        }
        counts.iter().map(|c| c / s as f64).collect()
    }

    fn value_one(&self, mem: &EsMember<'_, K>, x: &[f64]) -> Result<f64> {
        let gp = mem.gp;
        let kernel = gp.kernel();
        let (n, r, s) = (gp.n(), mem.reps.nrows(), mem.draws.ncols());
        let d = x.len();
        let xtr = gp.x();
        let mut row = vec![0.0; d];
        // v = L⁻¹ k(X, x).
        let mut v = Mat::zeros(n, 1);
        for i in 0..n {
            for (j, e) in row.iter_mut().enumerate() {
                *e = xtr[(i, j)];
            }
            v[(i, 0)] = kernel.eval(&row, x);
        }
        // Model units: m(x) = k(x, X) α.
        let mean: f64 = (0..n)
            .map(|i| v[(i, 0)])
            .zip(gp.alpha())
            .map(|(a, b)| a * b)
            .sum();
        solve_lower_triangular_in_place(gp.chol(), v.as_mut(), Par::Seq);
        let var = (kernel.diag(x) - (0..n).map(|i| v[(i, 0)].powi(2)).sum::<f64>()).max(0.0);
        // k_t(R, x) and g = L_R⁻¹ k_t(R, x).
        let mut k_r = vec![0.0; r];
        let mut g = Mat::zeros(r, 1);
        for (k, kr) in k_r.iter_mut().enumerate() {
            for (j, e) in row.iter_mut().enumerate() {
                *e = mem.reps[(k, j)];
            }
            let dot: f64 = (0..n).map(|i| mem.v_reps[(i, k)] * v[(i, 0)]).sum();
            *kr = kernel.eval(&row, x) - dot;
            g[(k, 0)] = *kr;
        }
        solve_lower_triangular_in_place(mem.chol_r.as_ref(), g.as_mut(), Par::Seq);
        let gg: f64 = (0..r).map(|k| g[(k, 0)].powi(2)).sum();
        let resid = (var - gg).max(0.0).sqrt();
        let noise = gp.model_noise_var();
        let sy2 = var + noise;
        let sy = sy2.sqrt();
        let mut counts = vec![0u32; r];
        let mut h = 0.0;
        let y_s: Vec<f64> = (0..s)
            .map(|c| {
                let gz: f64 = (0..r).map(|k| g[(k, 0)] * mem.z[(k, c)]).sum();
                mean + gz + resid * mem.xi[c] + noise.sqrt() * mem.eps[c]
            })
            .collect();
        for &t in &self.nodes {
            let y = mean + sy * t;
            counts.fill(0);
            for (c, &ys) in y_s.iter().enumerate() {
                let shift = (y - ys) / sy2;
                let col = mem.draws.col(c);
                let best = argmax((0..r).map(|k| col[k] + k_r[k] * shift));
                counts[best] += 1;
            }
            h += count_entropy(&counts, s as f64);
        }
        Ok(mem.h0 - h / self.nodes.len() as f64)
    }
}

/// `k` distinct indices drawn without replacement with probability ∝ `weights` (uniform when
/// every weight is zero).
fn weighted_without_replacement(weights: &[f64], k: usize, rng: &mut dyn RngCore) -> Vec<usize> {
    let mut w: Vec<f64> = weights.to_vec();
    let max = w.iter().copied().fold(0.0, f64::max);
    // A small floor keeps every point drawable (and handles an all-zero EI).
    let floor = if max > 0.0 { 1e-9 * max } else { 1.0 };
    for v in &mut w {
        *v = v.max(floor);
    }
    let mut out = Vec::with_capacity(k);
    for _ in 0..k.min(w.len()) {
        let total: f64 = w.iter().sum();
        let mut u = rng.random::<f64>() * total;
        let mut pick = w.len() - 1;
        for (i, &v) in w.iter().enumerate() {
            if v > 0.0 && u < v {
                pick = i;
                break;
            }
            u -= v;
        }
        while w[pick] == 0.0 {
            pick -= 1;
        }
        out.push(pick);
        w[pick] = 0.0;
    }
    out
}

impl<'a, K: Kernel> EsMember<'a, K> {
    fn new(
        gp: &'a ExactGp<K>,
        reps: Mat<f64>,
        n_samples: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Self> {
        let kernel = gp.kernel();
        let (n, r, d) = (gp.n(), reps.nrows(), reps.ncols());
        let xtr = gp.x();
        let rep_row = |k: usize| -> Vec<f64> { (0..d).map(|j| reps[(k, j)]).collect() };
        let rows: Vec<Vec<f64>> = (0..r).map(rep_row).collect();
        let mut v_reps = Mat::zeros(n, r);
        let mut row = vec![0.0; d];
        for i in 0..n {
            for (j, e) in row.iter_mut().enumerate() {
                *e = xtr[(i, j)];
            }
            for k in 0..r {
                v_reps[(i, k)] = kernel.eval(&row, &rows[k]);
            }
        }
        let mean: Vec<f64> = (0..r)
            .map(|k| {
                (0..n)
                    .map(|i| v_reps[(i, k)])
                    .zip(gp.alpha())
                    .map(|(a, b)| a * b)
                    .sum()
            })
            .collect();
        solve_lower_triangular_in_place(gp.chol(), v_reps.as_mut(), Par::Seq);
        let mut cov = Mat::zeros(r, r);
        for a in 0..r {
            for b in 0..=a {
                let dot: f64 = (0..n).map(|i| v_reps[(i, a)] * v_reps[(i, b)]).sum();
                let c = kernel.eval(&rows[a], &rows[b]) - dot;
                cov[(a, b)] = c;
                cov[(b, a)] = c;
            }
        }
        let (chol_r, _) = cholesky_with_jitter(cov, JitterPolicy::default())?;
        let z = Mat::from_fn(r, n_samples, |_, _| rng.sample::<f64, _>(StandardNormal));
        let mut draws = Mat::from_fn(r, n_samples, |k, _| mean[k]);
        faer::linalg::matmul::matmul(
            draws.as_mut(),
            faer::Accum::Add,
            chol_r.as_ref(),
            z.as_ref(),
            1.0,
            Par::Seq,
        );
        let xi = (0..n_samples)
            .map(|_| rng.sample::<f64, _>(StandardNormal))
            .collect();
        let eps = (0..n_samples)
            .map(|_| rng.sample::<f64, _>(StandardNormal))
            .collect();
        let mut counts = vec![0u32; r];
        for c in 0..n_samples {
            counts[argmax((0..r).map(|k| draws[(k, c)]))] += 1;
        }
        let h0 = count_entropy(&counts, n_samples as f64);
        Ok(Self {
            gp,
            reps,
            v_reps,
            chol_r,
            z,
            draws,
            xi,
            eps,
            h0,
        })
    }
}

impl<K: Kernel> Acquisition for Es<'_, K> {
    fn dim(&self) -> usize {
        self.members[0].gp.dim()
    }

    fn value(&self, x: &[f64]) -> Result<f64> {
        if x.len() != self.dim() {
            return Err(AcqError::DimensionMismatch {
                what: "ES query point",
                expected: self.dim(),
                got: x.len(),
            });
        }
        let mut total = 0.0;
        for mem in &self.members {
            total += self.value_one(mem, x)?;
        }
        Ok(total / self.members.len() as f64)
    }

    /// Central finite differences of [`Acquisition::value`] (step `fd_step`).
    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        if grad.len() != self.dim() {
            return Err(AcqError::DimensionMismatch {
                what: "ES gradient buffer",
                expected: self.dim(),
                got: grad.len(),
            });
        }
        let v = self.value(x)?;
        let mut p = x.to_vec();
        for j in 0..x.len() {
            p[j] = x[j] + self.fd_step;
            let up = self.value(&p)?;
            p[j] = x[j] - self.fd_step;
            let down = self.value(&p)?;
            p[j] = x[j];
            grad[j] = (up - down) / (2.0 * self.fd_step);
        }
        Ok(v)
    }

    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        use rayon::prelude::*;
        if xs.ncols() != self.dim() {
            return Err(AcqError::DimensionMismatch {
                what: "ES query points (columns)",
                expected: self.dim(),
                got: xs.ncols(),
            });
        }
        // Each candidate is independent of the others: the parallel split changes nothing.
        (0..xs.nrows())
            .into_par_iter()
            .map(|i| {
                let x: Vec<f64> = (0..xs.ncols()).map(|j| xs[(i, j)]).collect();
                self.value(&x)
            })
            .collect()
    }
}
