//! Predictive entropy search (Hernández-Lobato, Hoffman & Ghahramani 2014), the ch. 6 §2.7
//! baseline: `α(x) = ½ log(v_f(x) + σ²) − (1/M) Σ_i ½ log(v_i(x) + σ²)`, where `v_i(x)` is the
//! variance of `f(x)` under a Gaussian approximation of `p(f(x) | D, x*_i)` and the `x*_i` are
//! argmaxes of random-feature posterior samples (§2.6(d), keeping the argmax).
//!
//! The approximation of `p(f(x) | D, x*)` follows the paper's construction:
//! 1. condition the GP exactly on `∇f(x*) = 0` (derivative observations of the SE-ARD kernel);
//! 2. the factor `Φ((f(x*) − y_max)/σ)` ("`f(x*)` exceeds the observed maximum", soft through
//!    the noise) is moment-matched on the marginal of `f(x*)` — with this single factor on
//!    `f(x*)` the EP fixed point is reached in one update;
//! 3. the factor `𝟙[f(x) < f(x*)]` is moment-matched on the pair `(f(x), f(x*))` (the paper's
//!    one-step EP for the test point), giving
//!    `v_i(x) = v' − β(β + α)(v' − c')²/s`, `α = (m*' − m')/√s`, `β = ψ(α)/Ψ(α)`,
//!    `s = v*' + v' − 2c'`.
//!
//! **Not implemented:** the paper's Hessian constraints at `x*` (diagonal negative, off-diagonal
//! zero); this PES conditions on the gradient only. Gradients in `x` are central finite
//! differences, not analytic.

use crate::acquisition::Acquisition;
use crate::error::{ensure, AcqError, Result};
use crate::max_value::{RffMaxSampler, SampleContext};
use crate::optimize::maximize;
use faer::linalg::triangular_solve::solve_lower_triangular_in_place;
use faer::{Mat, MatRef, Par};
use gp_core::stats::inv_mills;
use gp_core::{cholesky_with_jitter, ExactGp, JitterPolicy, Kernel, SeArd, Surrogate};
use rand::RngCore;
use serde::{Deserialize, Serialize};

/// Floor on variances (relative to the signal variance) that the EP steps divide by.
const VAR_FLOOR: f64 = 1e-12;

/// Settings of PES.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PesConfig {
    /// How each `x*` is drawn: an RFF posterior sample (1000 features) maximised by the §6.2
    /// optimiser seeded with the observed inputs.
    pub sampler: RffMaxSampler,
    /// Central finite-difference step for `∇α` (unit-cube units, 1e-6).
    pub fd_step: f64,
}

impl Default for PesConfig {
    /// 1000 random features per `x*` sample, the §6.2 optimiser, step 1e-6.
    fn default() -> Self {
        Self {
            sampler: RffMaxSampler::default(),
            fd_step: 1e-6,
        }
    }
}

/// The GP conditioned on one `x*` (model units).
#[derive(Debug, Clone)]
struct StarPosterior {
    x_star: Vec<f64>,
    /// Cholesky factor of the covariance of `[y(X); ∇f(x*)]` ((n+d)²).
    chol: Mat<f64>,
    /// `L⁻¹ [y; 0]`.
    r: Vec<f64>,
    /// `L⁻¹ Cov([y; ∇f(x*)], f(x*))`.
    u_star: Vec<f64>,
    /// `f(x*)` given `D` and `∇f(x*) = 0`: mean and variance.
    m0: f64,
    v0: f64,
    /// ... and after the factor `Φ((f(x*) − y_max)/σ)`.
    m1: f64,
    v1: f64,
}

/// One hyperparameter sample with its `x*` samples.
#[derive(Debug, Clone)]
struct PesMember<'a> {
    gp: &'a ExactGp<SeArd>,
    stars: Vec<StarPosterior>,
}

/// PES over an ensemble of SE-ARD GPs (|E| ≥ 1), each with its own `x*` samples; the value is
/// averaged over members like every acquisition here (ch. 6 §2.5). Larger is better; the
/// value is the approximate mutual information `I({x, y}; x* | D)` in nats (≥ 0).
#[derive(Debug, Clone)]
pub struct Pes<'a> {
    members: Vec<PesMember<'a>>,
    fd_step: f64,
}

/// `Cov(f(a), ∂f(b)/∂b_p) = k(a, b)(a_p − b_p)/ℓ_p²` for SE-ARD.
fn cross_grad(kernel: &SeArd, a: &[f64], b: &[f64], out: &mut [f64]) -> f64 {
    let k = kernel.eval(a, b);
    for (p, o) in out.iter_mut().enumerate() {
        let l = kernel.lengthscales[p];
        *o = k * (a[p] - b[p]) / (l * l);
    }
    k
}

impl StarPosterior {
    fn new(gp: &ExactGp<SeArd>, x_star: Vec<f64>, y_max_model: f64) -> Result<Self> {
        let kernel = gp.kernel();
        let (n, d) = (gp.n(), gp.dim());
        let noise = gp.model_noise_var();
        let s2 = kernel.signal_var;
        let x = gp.x();
        let row = |i: usize| -> Vec<f64> { (0..d).map(|j| x[(i, j)]).collect() };
        let rows: Vec<Vec<f64>> = (0..n).map(row).collect();
        let na = n + d;
        let mut a = Mat::zeros(na, na);
        let mut g = vec![0.0; d];
        let mut c_star = vec![0.0; na];
        for i in 0..n {
            for j in 0..=i {
                let k = kernel.eval(&rows[i], &rows[j]);
                a[(i, j)] = k;
                a[(j, i)] = k;
            }
            a[(i, i)] += noise;
            c_star[i] = cross_grad(kernel, &rows[i], &x_star, &mut g);
            for p in 0..d {
                a[(i, n + p)] = g[p];
                a[(n + p, i)] = g[p];
            }
        }
        for p in 0..d {
            let l = kernel.lengthscales[p];
            a[(n + p, n + p)] = s2 / (l * l);
        }
        let (chol, _) = cholesky_with_jitter(a, JitterPolicy::default())?;
        let scaling = gp.scaling();
        let mut rhs = Mat::zeros(na, 2);
        for (i, &y) in gp.y().iter().enumerate() {
            rhs[(i, 0)] = scaling.to_model(y);
        }
        for (i, &c) in c_star.iter().enumerate() {
            rhs[(i, 1)] = c;
        }
        solve_lower_triangular_in_place(chol.as_ref(), rhs.as_mut(), Par::Seq);
        let r: Vec<f64> = (0..na).map(|i| rhs[(i, 0)]).collect();
        let u_star: Vec<f64> = (0..na).map(|i| rhs[(i, 1)]).collect();
        let m0: f64 = r.iter().zip(&u_star).map(|(a, b)| a * b).sum();
        let v0 = (s2 - u_star.iter().map(|u| u * u).sum::<f64>()).max(VAR_FLOOR * s2);
        let (m1, v1) = soft_exceed(m0, v0, y_max_model, noise);
        ensure(
            m0.is_finite() && m1.is_finite() && v1.is_finite(),
            "PES x* posterior",
            || format!("non-finite moments at x* = {x_star:?}: m0 {m0}, m1 {m1}, v1 {v1}"),
        )?;
        Ok(Self {
            x_star,
            chol,
            r,
            u_star,
            m0,
            v0,
            m1,
            v1: v1.max(VAR_FLOOR * s2),
        })
    }
}

/// Moments of `N(f; m, v) Φ((f − η)/σ)` (normalised): the EP update for "`f(x*)` exceeds the
/// observed maximum `η`" (PES paper, constraint B). `s = √(v + σ²)`, `α = (m − η)/s`,
/// `β = ψ(α)/Ψ(α)`: mean `m + vβ/s`, variance `v − v²β(β + α)/s²`.
pub fn soft_exceed(m: f64, v: f64, eta: f64, noise_var: f64) -> (f64, f64) {
    let s2 = v + noise_var;
    let s = s2.sqrt();
    let alpha = (m - eta) / s;
    let beta = inv_mills(alpha);
    (m + v * beta / s, v - v * v * beta * (beta + alpha) / s2)
}

/// Variance of `f` under `(f, f*) ~ N((m, m*), [[v, c], [c, v*]])` restricted to `f < f*`:
/// `v − β(β + α)(v − c)²/s` with `s = v + v* − 2c`, `α = (m* − m)/√s`, `β = ψ(α)/Ψ(α)` (the
/// PES paper's test-point constraint, moment matching of a truncation on `f* − f`).
pub fn truncated_below_star_var(m: f64, v: f64, m_star: f64, v_star: f64, c: f64) -> f64 {
    let s = (v + v_star - 2.0 * c).max(VAR_FLOOR * (v + v_star).max(f64::MIN_POSITIVE));
    let alpha = (m_star - m) / s.sqrt();
    let beta = inv_mills(alpha);
    (v - beta * (beta + alpha) * (v - c) * (v - c) / s).max(0.0)
}

impl<'a> Pes<'a> {
    /// PES with `x_stars[η]` = the argmax samples of member `η` (each a point of the GP's
    /// input space, at least one per member). `y_max` is the best noisy observation.
    pub fn new(
        members: &[&'a ExactGp<SeArd>],
        x_stars: Vec<Vec<Vec<f64>>>,
        y_max: f64,
        cfg: &PesConfig,
    ) -> Result<Self> {
        ensure(!members.is_empty(), "PES ensemble", || {
            "need at least one GP".into()
        })?;
        if x_stars.len() != members.len() {
            return Err(AcqError::DimensionMismatch {
                what: "PES x* sample sets (one per ensemble member)",
                expected: members.len(),
                got: x_stars.len(),
            });
        }
        crate::error::ensure_finite("PES incumbent y_max", y_max)?;
        ensure(
            cfg.fd_step > 0.0 && cfg.fd_step.is_finite(),
            "PesConfig::fd_step",
            || format!("{} must be positive and finite", cfg.fd_step),
        )?;
        let d = members[0].dim();
        let mut out = Vec::with_capacity(members.len());
        for (gp, stars) in members.iter().zip(x_stars) {
            ensure(!stars.is_empty(), "PES x* samples", || {
                "K = 0: PES needs at least one x* sample per ensemble member".into()
            })?;
            if gp.dim() != d {
                return Err(AcqError::DimensionMismatch {
                    what: "PES ensemble member input dimension",
                    expected: d,
                    got: gp.dim(),
                });
            }
            let y_max_model = gp.scaling().to_model(y_max);
            let stars = stars
                .into_iter()
                .map(|xs| {
                    if xs.len() != d {
                        return Err(AcqError::DimensionMismatch {
                            what: "PES x* sample",
                            expected: d,
                            got: xs.len(),
                        });
                    }
                    StarPosterior::new(gp, xs, y_max_model)
                })
                .collect::<Result<Vec<_>>>()?;
            out.push(PesMember { gp, stars });
        }
        Ok(Self {
            members: out,
            fd_step: cfg.fd_step,
        })
    }

    /// Draws `k ≥ 1` argmax samples `x*` of `gp` (ch. 6 §2.7 [X]): per sample a fresh RFF
    /// posterior sample maximised by the §6.2 optimiser seeded with the observed inputs.
    pub fn sample_x_stars(
        gp: &ExactGp<SeArd>,
        ctx: &SampleContext<'_>,
        k: usize,
        cfg: &PesConfig,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<Vec<f64>>> {
        ensure(k >= 1, "PES number of x* samples K", || {
            "K = 0: need at least one sample".into()
        })?;
        let seeds: Vec<Vec<f64>> = (0..ctx.x_obs.nrows())
            .map(|i| (0..ctx.x_obs.ncols()).map(|j| ctx.x_obs[(i, j)]).collect())
            .collect();
        (0..k)
            .map(|_| {
                let f = cfg.sampler.draw_function(gp, rng)?;
                Ok(maximize(&f, ctx.bounds, &seeds, &cfg.sampler.optimizer, rng)?.x)
            })
            .collect()
    }

    /// The `x*` samples of member `i`.
    pub fn x_stars(&self, i: usize) -> Vec<&[f64]> {
        self.members[i]
            .stars
            .iter()
            .map(|s| s.x_star.as_slice())
            .collect()
    }

    /// Mean and variance of `f(x)` given `D` and `∇f(x*) = 0` for member `i`, sample `j`
    /// (model units; exposed for tests of the derivative conditioning).
    pub fn gradient_conditioned(&self, i: usize, j: usize, x: &[f64]) -> Result<(f64, f64)> {
        let mem = &self.members[i];
        let xs = Mat::from_fn(1, x.len(), |_, c| x[c]);
        let (m, v, _) = star_moments(mem.gp, &mem.stars[j], xs.as_ref())?;
        Ok((m[0], v[0]))
    }

    /// `v_j(x)` of the module docs for member `i`, sample `j` (model units).
    pub fn constrained_var(&self, i: usize, j: usize, x: &[f64]) -> Result<f64> {
        let mem = &self.members[i];
        let xs = Mat::from_fn(1, x.len(), |_, c| x[c]);
        Ok(constrained_vars(mem.gp, &mem.stars[j], xs.as_ref())?[0])
    }

    fn check_cols(&self, n: usize) -> Result<()> {
        if n == self.dim() {
            Ok(())
        } else {
            Err(AcqError::DimensionMismatch {
                what: "PES query point",
                expected: self.dim(),
                got: n,
            })
        }
    }
}

/// For each row `x` of `xs`: `(m_x, v_x, c_x)` = mean and variance of `f(x)` and its covariance
/// with `f(x*)`, given `D` and `∇f(x*) = 0` (model units).
fn star_moments(
    gp: &ExactGp<SeArd>,
    star: &StarPosterior,
    xs: MatRef<'_, f64>,
) -> Result<(Vec<f64>, Vec<f64>, Vec<f64>)> {
    let kernel = gp.kernel();
    let (n, d, m) = (gp.n(), gp.dim(), xs.nrows());
    let na = n + d;
    let x = gp.x();
    let mut cross = Mat::zeros(na, m);
    let mut xi = vec![0.0; d];
    let mut row = vec![0.0; d];
    let mut g = vec![0.0; d];
    let mut k_star = vec![0.0; m];
    for c in 0..m {
        for (j, v) in xi.iter_mut().enumerate() {
            *v = xs[(c, j)];
        }
        for i in 0..n {
            for (j, v) in row.iter_mut().enumerate() {
                *v = x[(i, j)];
            }
            cross[(i, c)] = kernel.eval(&row, &xi);
        }
        k_star[c] = cross_grad(kernel, &xi, &star.x_star, &mut g);
        for p in 0..d {
            cross[(n + p, c)] = g[p];
        }
    }
    solve_lower_triangular_in_place(star.chol.as_ref(), cross.as_mut(), Par::Seq);
    let s2 = kernel.signal_var;
    let mut means = Vec::with_capacity(m);
    let mut vars = Vec::with_capacity(m);
    let mut covs = Vec::with_capacity(m);
    for (c, &ks) in k_star.iter().enumerate() {
        let col = cross.col(c);
        let (mut mean, mut ww, mut wu) = (0.0, 0.0, 0.0);
        for i in 0..na {
            let w = col[i];
            mean += w * star.r[i];
            ww += w * w;
            wu += w * star.u_star[i];
        }
        means.push(mean);
        vars.push((s2 - ww).max(0.0));
        covs.push(ks - wu);
    }
    Ok((means, vars, covs))
}

/// `v_j(x)` at every row of `xs`: the three PES steps of the module docs (model units).
fn constrained_vars(
    gp: &ExactGp<SeArd>,
    star: &StarPosterior,
    xs: MatRef<'_, f64>,
) -> Result<Vec<f64>> {
    let (means, vars, covs) = star_moments(gp, star, xs)?;
    Ok(means
        .iter()
        .zip(&vars)
        .zip(&covs)
        .map(|((&m, &v), &c)| {
            // Update (f(x), f(x*)) for the moment-matched factor on f(x*) (step 2).
            let b = c / star.v0;
            let m_x = m + b * (star.m1 - star.m0);
            let v_x = (v - b * c + b * b * star.v1).max(0.0);
            let c_x = b * star.v1;
            truncated_below_star_var(m_x, v_x, star.m1, star.v1, c_x)
        })
        .collect())
}

impl Acquisition for Pes<'_> {
    fn dim(&self) -> usize {
        self.members[0].gp.dim()
    }

    fn value(&self, x: &[f64]) -> Result<f64> {
        self.check_cols(x.len())?;
        let xs = Mat::from_fn(1, x.len(), |_, c| x[c]);
        Ok(self.values_many(xs.as_ref())?[0])
    }

    /// Central finite differences of [`Acquisition::value`] (step `fd_step`).
    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        self.check_cols(x.len())?;
        self.check_cols(grad.len())?;
        let d = x.len();
        let h = self.fd_step;
        let pts = Mat::from_fn(2 * d + 1, d, |r, c| {
            let shift = if r == 2 * d {
                0.0
            } else if r / 2 == c {
                if r % 2 == 0 {
                    h
                } else {
                    -h
                }
            } else {
                0.0
            };
            x[c] + shift
        });
        let v = self.values_many(pts.as_ref())?;
        for (c, g) in grad.iter_mut().enumerate() {
            *g = (v[2 * c] - v[2 * c + 1]) / (2.0 * h);
        }
        Ok(v[2 * d])
    }

    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        self.check_cols(xs.ncols())?;
        let m = xs.nrows();
        let mut out = vec![0.0; m];
        let w = 1.0 / self.members.len() as f64;
        for mem in &self.members {
            let noise = mem.gp.model_noise_var();
            let s = mem.gp.scaling().scale;
            let (_, latent) = mem.gp.predict_many(xs)?;
            let k = mem.stars.len() as f64;
            let mut total = vec![0.0; m];
            for star in &mem.stars {
                for (t, v) in total.iter_mut().zip(constrained_vars(mem.gp, star, xs)?) {
                    *t += 0.5 * (v + noise).ln();
                }
            }
            for ((o, &lat), t) in out.iter_mut().zip(&latent).zip(&total) {
                let v_model = lat / (s * s);
                *o += w * (0.5 * (v_model + noise).ln() - t / k);
            }
        }
        Ok(out)
    }
}
