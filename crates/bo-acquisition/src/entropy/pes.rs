//! Predictive entropy search (Hernández-Lobato, Hoffman & Ghahramani 2014), the ch. 6 §2.7
//! baseline: `α(x) = ½ log(v_f(x) + σ²) − (1/M) Σ_i ½ log(v_i(x) + σ²)`, where `v_i(x)` is the
//! variance of `f(x)` under a Gaussian approximation of `p(f(x) | D, x*_i)` and the `x*_i` are
//! argmaxes of random-feature posterior samples (§2.6(d), keeping the argmax).
//!
//! The approximation of `p(f(x) | D, x*)` follows the paper's construction (spec §2.7:
//! "`∇f(x*) = 0`; the Hessian at `x*` is diagonal and negative; `f(x*)` exceeds the observed
//! maximum; `f(x) < f(x*)`"):
//! 1. condition the GP exactly on `∇f(x*) = 0` and on the off-diagonal Hessian entries
//!    `∂²f(x*)/∂x_p∂x_q = 0`, `p < q` (derivative observations of the SE-ARD kernel);
//! 2. on `z = (f(x*), ∂²f(x*)/∂x_1², …, ∂²f(x*)/∂x_d²)` — Gaussian `N(μ₀, Σ₀)` after step 1 —
//!    run EP with the factors `Φ((f(x*) − y_max)/σ)` ("`f(x*)` exceeds the observed maximum",
//!    soft through the noise) and `𝟙[∂²f(x*)/∂x_p² < 0]` ("the diagonal is negative"), giving
//!    `q(z) = N(μ, Σ)`; every `f(x)` follows `z` through the Gaussian conditional
//!    `f(x) | z` of step 1, so `q(f(x), z)` is Gaussian with
//!    `E f(x) = m(x) + cᵀΣ₀⁻¹(μ − μ₀)`, `Var f(x) = v(x) + cᵀ(Σ₀⁻¹ΣΣ₀⁻¹ − Σ₀⁻¹)c`,
//!    `Cov(f(x), f(x*)) = cᵀΣ₀⁻¹Σe₀`, `c = Cov(f(x), z)` after step 1;
//! 3. the factor `𝟙[f(x) < f(x*)]` is moment-matched on the pair `(f(x), f(x*))` (the paper's
//!    one-step EP for the test point), giving
//!    `v_i(x) = v' − β(β + α)(v' − c')²/s`, `α = (m*' − m')/√s`, `β = ψ(α)/Ψ(α)`,
//!    `s = v*' + v' − 2c'`.
//!
//! [`PesConfig::hessian`] = `false` drops the Hessian conditions (then `z = f(x*)` alone and
//! the EP of step 2 is one exact moment match). The gradient in `x` is analytic: everything
//! fixed by `D` and `x*` (the Cholesky factor of the conditions, `μ₀`, `Σ₀`, the EP moments)
//! is held, and only the cross-covariances of `f(x)` with the conditions and with `z` move
//! with `x` (reverse mode, one extra back substitution per `x*`; `Pes::value_grad`).

use crate::acquisition::Acquisition;
use crate::error::{ensure, AcqError, Result};
use crate::max_value::{RffMaxSampler, SampleContext};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, MatRef, Par};
use gp_core::stats::inv_mills;
use gp_core::{cholesky_with_jitter, ExactGp, JitterPolicy, Kernel, SeArd, Surrogate};
use rand::RngCore;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Floor on variances (relative to the signal variance) that the EP steps divide by.
const VAR_FLOOR: f64 = 1e-12;
/// EP sweeps over the factors on `z` at most, and the convergence tolerance on the site
/// parameters (relative to the cavity scale).
const EP_MAX_SWEEPS: usize = 200;
const EP_TOL: f64 = 1e-10;

fn yes() -> bool {
    true
}

/// Settings of PES.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PesConfig {
    /// How each `x*` is drawn: an RFF posterior sample (1000 features) maximised by the §6.2
    /// optimiser seeded with the observed inputs.
    pub sampler: RffMaxSampler,
    /// Condition on the Hessian at `x*` being diagonal (off-diagonal entries = 0) and negative
    /// (EP factors on the diagonal), as the paper does (true).
    #[serde(default = "yes")]
    pub hessian: bool,
}

impl Default for PesConfig {
    /// 1000 random features per `x*` sample, the §6.2 optimiser, Hessian conditions on.
    fn default() -> Self {
        Self {
            sampler: RffMaxSampler::default(),
            hessian: true,
        }
    }
}

/// Moments of `z = (f(x*), diag ∇²f(x*))` for one `x*` (model units): after the exact
/// conditions (step 1 of the module docs) and after EP (step 2).
#[derive(Debug, Clone, PartialEq)]
pub struct StarMoments {
    /// `μ₀`: given `D`, `∇f(x*) = 0` and the off-diagonal Hessian `= 0`.
    pub prior_mean: Vec<f64>,
    /// `Σ₀` (row-major, `(1+d)²`, or `1` without Hessian conditions).
    pub prior_cov: Vec<f64>,
    /// `μ` of the EP approximation `q(z)`.
    pub mean: Vec<f64>,
    /// `Σ` of `q(z)` (row-major).
    pub cov: Vec<f64>,
    /// EP sweeps used.
    pub sweeps: usize,
}

/// The GP conditioned on one `x*` (model units).
#[derive(Debug, Clone)]
struct StarPosterior {
    x_star: Vec<f64>,
    /// Cholesky factor of the covariance of the exact conditions
    /// `A = [y(X); ∇f(x*); ∂²f(x*)/∂x_p∂x_q (p < q)]`.
    chol: Mat<f64>,
    /// `L⁻¹ [y; 0]`.
    r: Vec<f64>,
    /// `L⁻¹ Cov(A, z)` (`na × nz`).
    u: Mat<f64>,
    /// `Σ₀⁻¹(μ − μ₀)`.
    g: Vec<f64>,
    /// `Σ₀⁻¹ΣΣ₀⁻¹ − Σ₀⁻¹` (`nz × nz`).
    dmat: Mat<f64>,
    /// `Σ₀⁻¹ Σ e₀`.
    h: Vec<f64>,
    moments: StarMoments,
}

/// One hyperparameter sample with its `x*` samples.
#[derive(Debug, Clone)]
struct PesMember<'a> {
    gp: &'a ExactGp<SeArd>,
    /// The observed inputs, row-major (`n × d`), for [`data_cross`].
    rows: Vec<f64>,
    stars: Vec<StarPosterior>,
}

/// PES over an ensemble of SE-ARD GPs (|E| ≥ 1), each with its own `x*` samples; the value is
/// averaged over members like every acquisition here (ch. 6 §2.5). Larger is better; the
/// value is the approximate mutual information `I({x, y}; x* | D)` in nats (≥ 0).
#[derive(Debug, Clone)]
pub struct Pes<'a> {
    members: Vec<PesMember<'a>>,
}

/// The index pairs `p < q` of the off-diagonal Hessian conditions (none without Hessian).
fn off_pairs(d: usize, hessian: bool) -> Vec<(usize, usize)> {
    if !hessian {
        return Vec::new();
    }
    (0..d)
        .flat_map(|p| (p + 1..d).map(move |q| (p, q)))
        .collect()
}

/// For a point `a ≠ x*` (or any point): `Cov(f(a), ·)` of the derivative conditions
/// `[∂_p f(x*); ∂²f(x*)/∂x_p∂x_q (p < q)]` into `extra`, and of `z = [f(x*); ∂²f(x*)/∂x_p²]`
/// into `zc`. SE-ARD with `k = k(a, x*)`, `r_p = (a_p − x*_p)/ℓ_p²`:
/// `Cov(f(a), ∂_p f(x*)) = k r_p`, `Cov(f(a), ∂²_{pq} f(x*)) = k (r_p r_q − δ_pq/ℓ_p²)`.
fn point_covs(
    kernel: &SeArd,
    a: &[f64],
    x_star: &[f64],
    pairs: &[(usize, usize)],
    hessian: bool,
    extra: &mut [f64],
    zc: &mut [f64],
) {
    let d = a.len();
    let k = kernel.eval(a, x_star);
    let mut r = [0.0f64; 64];
    let mut rv = Vec::new();
    let r: &mut [f64] = if d <= 64 {
        &mut r[..d]
    } else {
        rv.resize(d, 0.0);
        &mut rv
    };
    for p in 0..d {
        let l2 = kernel.lengthscales[p] * kernel.lengthscales[p];
        r[p] = (a[p] - x_star[p]) / l2;
        extra[p] = k * r[p];
    }
    for (e, &(p, q)) in extra[d..].iter_mut().zip(pairs) {
        *e = k * r[p] * r[q];
    }
    zc[0] = k;
    if hessian {
        for p in 0..d {
            let l2 = kernel.lengthscales[p] * kernel.lengthscales[p];
            zc[1 + p] = k * (r[p] * r[p] - 1.0 / l2);
        }
    }
}

/// Inverse of a small symmetric positive definite matrix (Cholesky with jitter).
fn spd_inverse(a: &Mat<f64>, what: &'static str) -> Result<Mat<f64>> {
    let n = a.nrows();
    let (l, _) = cholesky_with_jitter(a.clone(), JitterPolicy::default()).map_err(|e| {
        AcqError::Numerical {
            what,
            reason: format!("{e}"),
        }
    })?;
    let mut inv = Mat::<f64>::identity(n, n);
    solve_lower_triangular_in_place(l.as_ref(), inv.as_mut(), Par::Seq);
    // (L Lᵀ)⁻¹ = L⁻ᵀ L⁻¹.
    Ok(inv.transpose() * &inv)
}

/// EP (step 2 of the module docs) on `z ~ N(μ₀, Σ₀)` with the factor
/// `Φ((z₀ − η)/σ)` and, for `j ≥ 1`, `𝟙[z_j < 0]`: sequential site updates in natural
/// parameters until the sites move less than [`EP_TOL`]. Returns `(μ, Σ, sweeps)`.
fn ep_on_z(
    mu0: &[f64],
    sigma0: &Mat<f64>,
    p0: &Mat<f64>,
    eta: f64,
    noise_var: f64,
) -> Result<(Vec<f64>, Mat<f64>, usize)> {
    let nz = mu0.len();
    let p0mu0: Vec<f64> = (0..nz)
        .map(|i| (0..nz).map(|j| p0[(i, j)] * mu0[j]).sum())
        .collect();
    let mut tau = vec![0.0; nz];
    let mut nu = vec![0.0; nz];
    let posterior = |tau: &[f64], nu: &[f64]| -> Result<(Vec<f64>, Mat<f64>)> {
        let prec = Mat::from_fn(nz, nz, |i, j| {
            p0[(i, j)] + if i == j { tau[i] } else { 0.0 }
        });
        let cov = spd_inverse(&prec, "PES EP posterior of (f(x*), diag Hessian)")?;
        let mean = (0..nz)
            .map(|i| (0..nz).map(|j| cov[(i, j)] * (p0mu0[j] + nu[j])).sum())
            .collect();
        Ok((mean, cov))
    };
    let (mut mu, mut cov) = (mu0.to_vec(), sigma0.clone());
    for sweep in 1..=EP_MAX_SWEEPS {
        let mut change = 0.0f64;
        for j in 0..nz {
            let vjj = cov[(j, j)];
            let tau_c = 1.0 / vjj - tau[j];
            let nu_c = mu[j] / vjj - nu[j];
            if tau_c.is_nan() || tau_c <= 0.0 {
                // A cavity without positive precision: leave this site as it is.
                continue;
            }
            let (m_c, v_c) = (nu_c / tau_c, 1.0 / tau_c);
            let (m_new, v_new) = if j == 0 {
                soft_exceed(m_c, v_c, eta, noise_var)
            } else {
                // z_j < 0: the truncation of −z_j at 0 (soft_exceed without noise).
                let (m, v) = soft_exceed(-m_c, v_c, 0.0, 0.0);
                (-m, v)
            };
            let v_new = v_new.max(VAR_FLOOR * v_c);
            let tau_new = (1.0 / v_new - tau_c).max(0.0);
            let nu_new = m_new / v_new - nu_c;
            change = change
                .max((tau_new - tau[j]).abs() * v_c)
                .max((nu_new - nu[j]).abs() * v_c.sqrt());
            tau[j] = tau_new;
            nu[j] = nu_new;
            (mu, cov) = posterior(&tau, &nu)?;
        }
        ensure(
            mu.iter().all(|v| v.is_finite()),
            "PES EP on (f(x*), diag Hessian)",
            || format!("non-finite EP mean {mu:?}"),
        )?;
        if change < EP_TOL {
            return Ok((mu, cov, sweep));
        }
    }
    Ok((mu, cov, EP_MAX_SWEEPS))
}

impl StarPosterior {
    fn new(gp: &ExactGp<SeArd>, x_star: Vec<f64>, y_max_model: f64, hessian: bool) -> Result<Self> {
        let kernel = gp.kernel();
        let (n, d) = (gp.n(), gp.dim());
        let noise = gp.model_noise_var();
        let s2 = kernel.signal_var;
        let pairs = off_pairs(d, hessian);
        let ne = d + pairs.len();
        let na = n + ne;
        let nz = if hessian { 1 + d } else { 1 };
        let x = gp.x();
        let rows: Vec<Vec<f64>> = (0..n)
            .map(|i| (0..d).map(|j| x[(i, j)]).collect())
            .collect();
        let inv_l2: Vec<f64> = kernel.lengthscales.iter().map(|l| 1.0 / (l * l)).collect();
        let mut a = Mat::zeros(na, na);
        let mut kaz = Mat::zeros(na, nz);
        let mut extra = vec![0.0; ne];
        let mut zc = vec![0.0; nz];
        for i in 0..n {
            for j in 0..=i {
                let k = kernel.eval(&rows[i], &rows[j]);
                a[(i, j)] = k;
                a[(j, i)] = k;
            }
            a[(i, i)] += noise;
            point_covs(
                kernel, &rows[i], &x_star, &pairs, hessian, &mut extra, &mut zc,
            );
            for (e, &v) in extra.iter().enumerate() {
                a[(i, n + e)] = v;
                a[(n + e, i)] = v;
            }
            for (c, &v) in zc.iter().enumerate() {
                kaz[(i, c)] = v;
            }
        }
        // Derivative conditions among themselves: Var ∂_p f = s²/ℓ_p²,
        // Var ∂²_{pq} f = s²/(ℓ_p² ℓ_q²) (p ≠ q), all other covariances 0 at one point.
        for p in 0..d {
            a[(n + p, n + p)] = s2 * inv_l2[p];
        }
        for (e, &(p, q)) in pairs.iter().enumerate() {
            a[(n + d + e, n + d + e)] = s2 * inv_l2[p] * inv_l2[q];
        }
        // Cov(z, z): Var f = s², Cov(f, ∂²_pp f) = −s²/ℓ_p²,
        // Cov(∂²_pp f, ∂²_qq f) = s²(1/(ℓ_p² ℓ_q²) + 2δ_pq/ℓ_p⁴).
        let kzz = Mat::from_fn(nz, nz, |i, j| match (i, j) {
            (0, 0) => s2,
            (0, q) | (q, 0) => -s2 * inv_l2[q - 1],
            (p, q) => {
                let (p, q) = (p - 1, q - 1);
                s2 * (inv_l2[p] * inv_l2[q]
                    + if p == q {
                        2.0 * inv_l2[p] * inv_l2[p]
                    } else {
                        0.0
                    })
            }
        });
        let (chol, _) = cholesky_with_jitter(a, JitterPolicy::default())?;
        let scaling = gp.scaling();
        let mut rhs = Mat::zeros(na, 1 + nz);
        for (i, &y) in gp.y().iter().enumerate() {
            rhs[(i, 0)] = scaling.to_model(y);
        }
        for i in 0..na {
            for c in 0..nz {
                rhs[(i, 1 + c)] = kaz[(i, c)];
            }
        }
        solve_lower_triangular_in_place(chol.as_ref(), rhs.as_mut(), Par::Seq);
        let r: Vec<f64> = (0..na).map(|i| rhs[(i, 0)]).collect();
        let u = Mat::from_fn(na, nz, |i, c| rhs[(i, 1 + c)]);
        let mu0: Vec<f64> = (0..nz)
            .map(|c| (0..na).map(|i| u[(i, c)] * r[i]).sum())
            .collect();
        let mut sigma0 = Mat::from_fn(nz, nz, |p, q| {
            kzz[(p, q)] - (0..na).map(|i| u[(i, p)] * u[(i, q)]).sum::<f64>()
        });
        for p in 0..nz {
            let floor = VAR_FLOOR * kzz[(p, p)];
            if sigma0[(p, p)] < floor {
                sigma0[(p, p)] = floor;
            }
        }
        let p0 = spd_inverse(&sigma0, "PES covariance of (f(x*), diag Hessian) given D")?;
        let (mu, cov, sweeps) = ep_on_z(&mu0, &sigma0, &p0, y_max_model, noise)?;
        ensure(
            mu0.iter().chain(&mu).all(|v| v.is_finite()),
            "PES x* posterior",
            || format!("non-finite moments at x* = {x_star:?}: μ₀ {mu0:?}, μ {mu:?}"),
        )?;
        let diff: Vec<f64> = mu.iter().zip(&mu0).map(|(a, b)| a - b).collect();
        let g: Vec<f64> = (0..nz)
            .map(|i| (0..nz).map(|j| p0[(i, j)] * diff[j]).sum())
            .collect();
        let p0s = &p0 * &cov;
        let dmat = &p0s * &p0 - &p0;
        let h: Vec<f64> = (0..nz).map(|i| p0s[(i, 0)]).collect();
        let flat = |m: &Mat<f64>| -> Vec<f64> {
            (0..nz)
                .flat_map(|i| (0..nz).map(move |j| m[(i, j)]))
                .collect()
        };
        let moments = StarMoments {
            prior_mean: mu0,
            prior_cov: flat(&sigma0),
            mean: mu,
            cov: flat(&cov),
            sweeps,
        };
        Ok(Self {
            x_star,
            chol,
            r,
            u,
            g,
            dmat,
            h,
            moments,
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

/// Partials `(∂/∂m, ∂/∂v, ∂/∂c)` of [`truncated_below_star_var`] (all zero where it is
/// clamped at 0). With `φ = β(β + α)`, `A = v − c` and `T = φA²/s` the value is `v − T`;
/// `dβ/dα = −φ`, so `dφ/dα = β − φ(2β + α)`, and `∂α/∂m = −1/√s`, `∂α/∂s = −α/(2s)`,
/// `∂s/∂v = 1`, `∂s/∂c = −2` (`s` at its floor: `∂s/∂v` = the floor's factor, `∂s/∂c = 0`).
pub(super) fn truncated_below_star_var_partials(
    m: f64,
    v: f64,
    m_star: f64,
    v_star: f64,
    c: f64,
) -> [f64; 3] {
    let s_raw = v + v_star - 2.0 * c;
    let floor = VAR_FLOOR * (v + v_star).max(f64::MIN_POSITIVE);
    let (s, ds_dv, ds_dc) = if s_raw >= floor {
        (s_raw, 1.0, -2.0)
    } else if v + v_star > f64::MIN_POSITIVE {
        (floor, VAR_FLOOR, 0.0)
    } else {
        (floor, 0.0, 0.0)
    };
    let rs = s.sqrt();
    let alpha = (m_star - m) / rs;
    let beta = inv_mills(alpha);
    let phi = beta * (beta + alpha);
    let a = v - c;
    if v - phi * a * a / s <= 0.0 {
        return [0.0; 3];
    }
    let dphi = beta - phi * (2.0 * beta + alpha);
    // ∂T/∂s through α and directly.
    let t_s = -dphi * a * a * alpha / (2.0 * s * s) - phi * a * a / (s * s);
    [
        dphi * a * a / (s * rs),
        1.0 - 2.0 * phi * a / s - t_s * ds_dv,
        2.0 * phi * a / s - t_s * ds_dc,
    ]
}

/// Per query point: moments of `f(x)` for one `x*` (model units).
struct TestMoments {
    /// Mean and variance after the exact conditions (step 1).
    m_a: Vec<f64>,
    v_a: Vec<f64>,
    /// Mean, variance and covariance with `f(x*)` under `q` (step 2).
    mean: Vec<f64>,
    var: Vec<f64>,
    cov: Vec<f64>,
    /// `L⁻¹ Cov(A, f(x))` (`na × m`, the columns the moments above are reductions of).
    w: Mat<f64>,
    /// `Cov(z, f(x)) − Uᵀ w` (`nz × m`): `Cov(f(x), z)` after step 1.
    cz: Mat<f64>,
}

/// The rows of `gp`'s inputs, row-major (`n × d`).
fn input_rows(gp: &ExactGp<SeArd>) -> Vec<f64> {
    let x = gp.x();
    (0..gp.n())
        .flat_map(|i| (0..gp.dim()).map(move |j| x[(i, j)]))
        .collect()
}

/// `K(X, xs)` (`n × m`), shared by all `x*` of a member; `rows` = [`input_rows`].
fn data_cross(gp: &ExactGp<SeArd>, rows: &[f64], xs: MatRef<'_, f64>) -> Mat<f64> {
    let kernel = gp.kernel();
    let (n, d) = (gp.n(), gp.dim());
    let mut out = Mat::zeros(n, xs.nrows());
    let mut xi = vec![0.0; d];
    for c in 0..xs.nrows() {
        for (j, v) in xi.iter_mut().enumerate() {
            *v = xs[(c, j)];
        }
        for (i, row) in rows.chunks_exact(d.max(1)).take(n).enumerate() {
            out[(i, c)] = kernel.eval(row, &xi);
        }
    }
    out
}

/// The moments of `f(x)` at every row of `xs` given one `x*` (steps 1–2 of the module docs);
/// `kx = K(X, xs)` from [`data_cross`].
fn test_moments(
    gp: &ExactGp<SeArd>,
    star: &StarPosterior,
    kx: MatRef<'_, f64>,
    xs: MatRef<'_, f64>,
) -> TestMoments {
    let kernel = gp.kernel();
    let (n, d, m) = (gp.n(), gp.dim(), xs.nrows());
    let na = star.r.len();
    let nz = star.g.len();
    let hessian = nz > 1;
    let pairs = off_pairs(d, hessian);
    let mut cross = Mat::zeros(na, m);
    let mut kz = Mat::zeros(nz, m);
    let mut xi = vec![0.0; d];
    let mut extra = vec![0.0; na - n];
    let mut zc = vec![0.0; nz];
    for c in 0..m {
        for (j, v) in xi.iter_mut().enumerate() {
            *v = xs[(c, j)];
        }
        for i in 0..n {
            cross[(i, c)] = kx[(i, c)];
        }
        point_covs(
            kernel,
            &xi,
            &star.x_star,
            &pairs,
            hessian,
            &mut extra,
            &mut zc,
        );
        for (e, &v) in extra.iter().enumerate() {
            cross[(n + e, c)] = v;
        }
        for (p, &v) in zc.iter().enumerate() {
            kz[(p, c)] = v;
        }
    }
    solve_lower_triangular_in_place(star.chol.as_ref(), cross.as_mut(), Par::Seq);
    let s2 = kernel.signal_var;
    let mut out = TestMoments {
        m_a: Vec::with_capacity(m),
        v_a: Vec::with_capacity(m),
        mean: Vec::with_capacity(m),
        var: Vec::with_capacity(m),
        cov: Vec::with_capacity(m),
        w: Mat::zeros(0, 0),
        cz: Mat::zeros(0, 0),
    };
    let mut cz = vec![0.0; nz];
    for c in 0..m {
        let col = cross.col(c);
        let (mut mean, mut ww) = (0.0, 0.0);
        for p in 0..nz {
            cz[p] = kz[(p, c)];
        }
        for i in 0..na {
            let w = col[i];
            mean += w * star.r[i];
            ww += w * w;
            for (p, z) in cz.iter_mut().enumerate() {
                *z -= w * star.u[(i, p)];
            }
        }
        let var = (s2 - ww).max(0.0);
        let mut quad = 0.0;
        for p in 0..nz {
            let row: f64 = (0..nz).map(|q| star.dmat[(p, q)] * cz[q]).sum();
            quad += cz[p] * row;
        }
        let dot = |v: &[f64]| -> f64 { cz.iter().zip(v).map(|(a, b)| a * b).sum() };
        out.m_a.push(mean);
        out.v_a.push(var);
        out.mean.push(mean + dot(&star.g));
        out.var.push((var + quad).max(0.0));
        out.cov.push(dot(&star.h));
        for (p, &z) in cz.iter().enumerate() {
            kz[(p, c)] = z;
        }
    }
    out.w = cross;
    out.cz = kz;
    out
}

/// `∂K(X, x)/∂x` (row-major `n × d`) from `kx = K(X, x)` ([`data_cross`] of the one row
/// `x`): SE-ARD, `∂k(x, x_i)/∂x_j = −k(x, x_i)(x_j − x_ij)/ℓ_j²`.
fn data_cross_grad(gp: &ExactGp<SeArd>, kx: MatRef<'_, f64>, x: &[f64]) -> Vec<f64> {
    let (n, d) = (gp.n(), gp.dim());
    let ls = &gp.kernel().lengthscales;
    let xd = gp.x();
    let mut jac = vec![0.0; n * d];
    for i in 0..n {
        for j in 0..d {
            jac[i * d + j] = -kx[(i, 0)] * (x[j] - xd[(i, j)]) / (ls[j] * ls[j]);
        }
    }
    jac
}

/// `b ← L⁻ᵀ b` for the lower-triangular `L` (`n × n`, column-major): back substitution,
/// `b_i ← (b_i − Σ_{j>i} L_ji b_j)/L_ii`, over the contiguous columns of `L` (one
/// right-hand side: per PES gradient about 10 % fewer instructions than faer's blocked solver
/// at `n ≈ 50`, 3 % more at `n ≈ 200`).
fn solve_transposed_in_place(l: &Mat<f64>, b: &mut [f64]) {
    let n = b.len();
    debug_assert!(l.nrows() == n && l.ncols() == n);
    for i in (0..n).rev() {
        let col = l.col_as_slice(i);
        let s: f64 = col[i + 1..n]
            .iter()
            .zip(&b[i + 1..])
            .map(|(a, x)| a * x)
            .sum();
        b[i] = (b[i] - s) / col[i];
    }
}

/// `v_j(x)` at the one row `x` of `xs` (the bits of [`constrained_vars`]) and its gradient
/// `∂v_j/∂x` into `dv`, in reverse mode through the three steps of the module docs. Only the
/// cross-covariances `c = Cov(A, f(x))` and `k_z = Cov(z, f(x))` depend on `x` (`L`, `r`,
/// `U`, `g`, `D`, `h` and the moments of `f(x*)` are fixed by `D` and `x*`): with
/// `w = L⁻¹c`, `m_a = wᵀr`, `v_a = s² − wᵀw`, `c_z = k_z − Uᵀw`, the moments are
/// `m = m_a + c_zᵀg`, `v = v_a + c_zᵀDc_z`, `c' = c_zᵀh`; the partials of
/// [`truncated_below_star_var`] in `(m, v, c')` give `∂v_j/∂c_z` and `∂v_j/∂w`, and
/// `∂v_j/∂c = L⁻ᵀ ∂v_j/∂w` (one back substitution). `kx = K(X, x)`, `jac` from
/// [`data_cross_grad`]; `∂c/∂x` of the derivative rows and `∂k_z/∂x` follow from
/// [`point_covs`]: each entry is `k(x, x*)·φ(r)` with `r_p = (x_p − x*_p)/ℓ_p²`, so
/// `∂_j = −k r_j φ + k ∂φ/∂r_j / ℓ_j²`.
fn constrained_var_grad(
    gp: &ExactGp<SeArd>,
    star: &StarPosterior,
    kx: MatRef<'_, f64>,
    jac: &[f64],
    xs: MatRef<'_, f64>,
    dv: &mut [f64],
) -> f64 {
    let kernel = gp.kernel();
    let (n, d) = (gp.n(), gp.dim());
    let na = star.r.len();
    let nz = star.g.len();
    let hessian = nz > 1;
    let t = test_moments(gp, star, kx, xs);
    let (m_star, v_star) = (star.moments.mean[0], star.moments.cov[0].max(0.0));
    let (mean, var, cov) = (t.mean[0], t.var[0], t.cov[0]);
    let value = truncated_below_star_var(mean, var, m_star, v_star, cov);
    let [f_mean, f_var, f_cov] = truncated_below_star_var_partials(mean, var, m_star, v_star, cov);
    // The clamps `v = max(v_a + quad, 0)` and `v_a = max(s² − wᵀw, 0)`.
    let f_var = if var > 0.0 { f_var } else { 0.0 };
    let f_va = if t.v_a[0] > 0.0 { f_var } else { 0.0 };
    let cz = t.cz.col(0);
    // ∂v_j/∂c_z = f_m g + f_v (D + Dᵀ) c_z + f_c h.
    let fz: Vec<f64> = (0..nz)
        .map(|p| {
            let dcz: f64 = (0..nz)
                .map(|q| (star.dmat[(p, q)] + star.dmat[(q, p)]) * cz[q])
                .sum();
            f_mean * star.g[p] + f_var * dcz + f_cov * star.h[p]
        })
        .collect();
    // ∂v_j/∂w = f_m r − 2 f_va w − U ∂v_j/∂c_z, then ∂v_j/∂c = L⁻ᵀ ∂v_j/∂w.
    let w = t.w.col(0);
    let mut cbar: Vec<f64> = (0..na)
        .map(|i| {
            let uz: f64 = (0..nz).map(|p| star.u[(i, p)] * fz[p]).sum();
            f_mean * star.r[i] - 2.0 * f_va * w[i] - uz
        })
        .collect();
    solve_transposed_in_place(&star.chol, &mut cbar);
    dv.fill(0.0);
    for i in 0..n {
        let ci = cbar[i];
        for (g, &jv) in dv.iter_mut().zip(&jac[i * d..(i + 1) * d]) {
            *g += ci * jv;
        }
    }
    // The rows of ∇f(x*), the off-diagonal Hessian and z.
    let x: Vec<f64> = (0..d).map(|j| xs[(0, j)]).collect();
    let k = kernel.eval(&x, &star.x_star);
    let il2: Vec<f64> = kernel.lengthscales.iter().map(|l| 1.0 / (l * l)).collect();
    let r: Vec<f64> = (0..d).map(|p| (x[p] - star.x_star[p]) * il2[p]).collect();
    let pairs = off_pairs(d, hessian);
    // Σ_e c̄_e φ_e(r) over all entries, and ∂/∂r_j of the same sum.
    let mut phi_sum = fz[0];
    let mut dphi: Vec<f64> = (0..d).map(|p| cbar[n + p]).collect();
    for p in 0..d {
        phi_sum += cbar[n + p] * r[p];
    }
    for (e, &(p, q)) in pairs.iter().enumerate() {
        let cb = cbar[n + d + e];
        phi_sum += cb * r[p] * r[q];
        dphi[p] += cb * r[q];
        dphi[q] += cb * r[p];
    }
    if hessian {
        for p in 0..d {
            phi_sum += fz[1 + p] * (r[p] * r[p] - il2[p]);
            dphi[p] += 2.0 * fz[1 + p] * r[p];
        }
    }
    for j in 0..d {
        dv[j] += k * (il2[j] * dphi[j] - r[j] * phi_sum);
    }
    value
}

/// `v_j(x)` at every row of `xs`: the three PES steps of the module docs (model units).
fn constrained_vars(
    gp: &ExactGp<SeArd>,
    star: &StarPosterior,
    kx: MatRef<'_, f64>,
    xs: MatRef<'_, f64>,
) -> Vec<f64> {
    let t = test_moments(gp, star, kx, xs);
    let (m_star, v_star) = (star.moments.mean[0], star.moments.cov[0].max(0.0));
    (0..xs.nrows())
        .map(|c| truncated_below_star_var(t.mean[c], t.var[c], m_star, v_star, t.cov[c]))
        .collect()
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
            for xs in &stars {
                if xs.len() != d {
                    return Err(AcqError::DimensionMismatch {
                        what: "PES x* sample",
                        expected: d,
                        got: xs.len(),
                    });
                }
                for &v in xs {
                    crate::error::ensure_finite("PES x* sample", v)?;
                }
            }
            let y_max_model = gp.scaling().to_model(y_max);
            let stars = stars
                .into_par_iter()
                .map(|xs| StarPosterior::new(gp, xs, y_max_model, cfg.hessian))
                .collect::<Result<Vec<_>>>()?;
            out.push(PesMember {
                gp,
                rows: input_rows(gp),
                stars,
            });
        }
        Ok(Self { members: out })
    }

    /// Draws `k ≥ 1` argmax samples `x*` of `gp` (ch. 6 §2.7 [X]): per sample a fresh RFF
    /// posterior sample maximised by the §6.2 optimiser seeded with the observed inputs
    /// ([`RffMaxSampler::sample_maxima`]: one stream per sample, in parallel).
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
        Ok(cfg
            .sampler
            .sample_maxima(gp, ctx, k, rng)?
            .into_iter()
            .map(|m| m.x)
            .collect())
    }

    /// The `x*` samples of member `i`.
    pub fn x_stars(&self, i: usize) -> Vec<&[f64]> {
        self.members[i]
            .stars
            .iter()
            .map(|s| s.x_star.as_slice())
            .collect()
    }

    /// Moments of `z = (f(x*), diag ∇²f(x*))` for member `i`, sample `j`, before and after
    /// EP (model units; exposed for tests of the Hessian conditions).
    pub fn star_moments(&self, i: usize, j: usize) -> &StarMoments {
        &self.members[i].stars[j].moments
    }

    /// Mean and variance of `f(x)` given `D`, `∇f(x*) = 0` and (with Hessian conditions) the
    /// off-diagonal Hessian `= 0`, for member `i`, sample `j` (step 1; model units).
    pub fn gradient_conditioned(&self, i: usize, j: usize, x: &[f64]) -> Result<(f64, f64)> {
        let t = self.point_moments(i, j, x)?;
        Ok((t.m_a[0], t.v_a[0]))
    }

    /// Mean and variance of `f(x)` under the EP approximation of step 2 (all conditions on
    /// `x*`, before `f(x) < f(x*)`), member `i`, sample `j` (model units).
    pub fn ep_conditioned(&self, i: usize, j: usize, x: &[f64]) -> Result<(f64, f64)> {
        let t = self.point_moments(i, j, x)?;
        Ok((t.mean[0], t.var[0]))
    }

    /// `v_j(x)` of the module docs for member `i`, sample `j` (model units).
    pub fn constrained_var(&self, i: usize, j: usize, x: &[f64]) -> Result<f64> {
        self.check_cols(x.len())?;
        let mem = &self.members[i];
        let xs = Mat::from_fn(1, x.len(), |_, c| x[c]);
        let kx = data_cross(mem.gp, &mem.rows, xs.as_ref());
        Ok(constrained_vars(mem.gp, &mem.stars[j], kx.as_ref(), xs.as_ref())[0])
    }

    fn point_moments(&self, i: usize, j: usize, x: &[f64]) -> Result<TestMoments> {
        self.check_cols(x.len())?;
        let mem = &self.members[i];
        let xs = Mat::from_fn(1, x.len(), |_, c| x[c]);
        let kx = data_cross(mem.gp, &mem.rows, xs.as_ref());
        Ok(test_moments(
            mem.gp,
            &mem.stars[j],
            kx.as_ref(),
            xs.as_ref(),
        ))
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

impl Acquisition for Pes<'_> {
    fn dim(&self) -> usize {
        self.members[0].gp.dim()
    }

    fn value(&self, x: &[f64]) -> Result<f64> {
        self.check_cols(x.len())?;
        let xs = Mat::from_fn(1, x.len(), |_, c| x[c]);
        Ok(self.values_many(xs.as_ref())?[0])
    }

    /// The analytic gradient (chain rule of [`Acquisition::values_many`]'s formula, PES of
    /// ch. 6 §2.7): per member `½ ∂v_f/(v_f + σ²) − (1/K) Σ_j ½ ∂v_j/(v_j + σ²)` in model
    /// units (`v_f = v_latent/scale²`), with `∂v_f = −2 (K_y⁻¹k(x))ᵀ ∂k(x)/∂x` (`K_y = LLᵀ`,
    /// the GP's factor) and each `∂v_j` in reverse mode through the three steps of the module
    /// docs. The value has the bits of [`Acquisition::value`]; the `x*` samples run in
    /// parallel and are summed in sample order (thread-count independent).
    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        self.check_cols(x.len())?;
        self.check_cols(grad.len())?;
        let d = x.len();
        let xs = Mat::from_fn(1, d, |_, c| x[c]);
        let mut out = 0.0;
        grad.fill(0.0);
        let w = 1.0 / self.members.len() as f64;
        let mut dvf = vec![0.0; d];
        for mem in &self.members {
            let noise = mem.gp.model_noise_var();
            let s = mem.gp.scaling().scale;
            let n = mem.gp.n();
            let (_, latent) = mem.gp.predict_many(xs.as_ref())?;
            let kx = data_cross(mem.gp, &mem.rows, xs.as_ref());
            let jac = data_cross_grad(mem.gp, kx.as_ref(), x);
            // ∂v_f/∂x with b = L⁻ᵀL⁻¹k(x).
            let mut b = kx.clone();
            solve_lower_triangular_in_place(mem.gp.chol(), b.as_mut(), Par::Seq);
            solve_upper_triangular_in_place(mem.gp.chol().transpose(), b.as_mut(), Par::Seq);
            dvf.fill(0.0);
            for i in 0..n {
                let bi = -2.0 * b[(i, 0)];
                for (g, &jv) in dvf.iter_mut().zip(&jac[i * d..(i + 1) * d]) {
                    *g += bi * jv;
                }
            }
            let terms: Vec<(f64, Vec<f64>)> = mem
                .stars
                .par_iter()
                .map(|star| {
                    let mut dv = vec![0.0; d];
                    let v =
                        constrained_var_grad(mem.gp, star, kx.as_ref(), &jac, xs.as_ref(), &mut dv);
                    let scale = 0.5 / (v + noise);
                    for g in &mut dv {
                        *g *= scale;
                    }
                    (0.5 * (v + noise).ln(), dv)
                })
                .collect();
            let k = mem.stars.len() as f64;
            let (mut total, mut gtotal) = (0.0, vec![0.0; d]);
            for (t, dv) in &terms {
                total += t;
                for (a, b) in gtotal.iter_mut().zip(dv) {
                    *a += b;
                }
            }
            let lat = latent[0];
            let v_model = lat / (s * s);
            out += w * (0.5 * (v_model + noise).ln() - total / k);
            // v_f is clamped at 0 where the latent variance is.
            let f_vf = if lat > 0.0 {
                0.5 / (v_model + noise)
            } else {
                0.0
            };
            for ((g, &dv), &gt) in grad.iter_mut().zip(&dvf).zip(&gtotal) {
                *g += w * (f_vf * dv - gt / k);
            }
        }
        Ok(out)
    }

    /// The `x*` samples of a member in parallel (rayon); their terms are summed in sample
    /// order, so the value does not depend on the number of threads.
    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        self.check_cols(xs.ncols())?;
        let m = xs.nrows();
        let mut out = vec![0.0; m];
        let w = 1.0 / self.members.len() as f64;
        for mem in &self.members {
            let noise = mem.gp.model_noise_var();
            let s = mem.gp.scaling().scale;
            let (_, latent) = mem.gp.predict_many(xs)?;
            let kx = data_cross(mem.gp, &mem.rows, xs);
            let terms: Vec<Vec<f64>> = mem
                .stars
                .par_iter()
                .map(|star| {
                    constrained_vars(mem.gp, star, kx.as_ref(), xs)
                        .into_iter()
                        .map(|v| 0.5 * (v + noise).ln())
                        .collect()
                })
                .collect();
            let k = mem.stars.len() as f64;
            let mut total = vec![0.0; m];
            for t in &terms {
                for (a, b) in total.iter_mut().zip(t) {
                    *a += b;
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
