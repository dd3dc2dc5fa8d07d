//! Sparse variational GP (Hensman, Fusi, Lawrence 2013, "GPs for big data") and the BO-SVI /
//! BO-Add-SVI baselines of ch. 8 §7.
//!
//! Kernel: `κ(x, x') = s² · κ_L(x, x')` with `κ_L` the additive Laplace kernel of
//! [`AdditiveLaplace`] (unit variance, per-dimension rates `k_d`), noise variance `σ²`.
//! `q(u) = N(m, S)` over the function values at `M` inducing inputs `Z` (initialised at a random
//! subset of the data, then learnt with the kernel parameters). Bound (§7):
//! `L = Σ_i [ln N(y_i | a_iᵀm, σ²) − (k_ii − a_iᵀk_i + a_iᵀ S a_i)/(2σ²)] − KL(q(u) ‖ p(u))`,
//! `a_i = K_mm⁻¹ k_i`; its minibatch estimator scales the sum over a batch of `b` by `n/b`.
//!
//! Fitting (§7 and the thesis' BO-SVI paragraph: "200 inducing points and 500 iterations to
//! optimize the data likelihood with 0.1 step rate and 0.9 momentum"; the spec allows fixed
//! inducing points as a simplification, which `SviConfig::learn_inducing = false` keeps): each
//! iteration draws a minibatch and
//! 1. takes a natural-gradient step on `q(u)`: with natural parameters `θ₁ = S⁻¹m`,
//!    `Θ₂ = S⁻¹`, the minibatch estimate of the optimum is
//!    `Θ̂₂ = K⁻¹ + (n/b) K⁻¹K_mb K_bm K⁻¹/σ²`, `θ̂₁ = (n/b) K⁻¹ K_mb y_b / σ²`, and a step of size
//!    `ρ` is `θ ← (1 − ρ) θ + ρ θ̂` (for the Gaussian likelihood a full-batch step with `ρ = 1`
//!    lands on the optimum, Titsias' bound);
//! 2. takes a momentum-SGD step (`v ← μ v + η g`, `φ ← φ + v`) on the log-parameters
//!    `φ = (ln k_1 … ln k_D, ln s², ln σ²)` along the analytic gradient `g` of the minibatch
//!    bound at fixed `(m, S)` ([`Svgp::elbo_grad`]), divided by `n` (the bound per
//!    observation \[I\]: the §7 step 0.1 on the raw sum, whose gradient grows with `n`, diverges),
//!    each coordinate's step capped at `0.5` \[I\], and the result clamped to a box.
//! 3. takes the same momentum-SGD step on the inducing inputs along `∂L/∂Z / n`
//!    ([`Svgp::elbo_grad_inducing`], at the same point as step 2), each coordinate's step
//!    capped at `0.05` \[I\] (a twentieth of the unit cube), clamped to `[0, 1]`.
//!
//! Prediction `μ = a_*ᵀ m`, `σ² = k_** − a_*ᵀ k_* + a_*ᵀ S a_*`. The acquisition is `η` with
//! `f*` minimised by §3.5's block-coordinate search over the kernel's groups (random points
//! per block, then projected L-BFGS-B from the best of them).
//!
//! ## Gradient of the bound (fixed `m`, `S`)
//! With `A = K⁻¹K_mb`, `r = y − Aᵀm`, `β = K⁻¹m`, `B = K⁻¹SA`, `c = n/b`, a kernel parameter
//! enters through `K_mb`, `K = K_mm` and `k_ii`:
//! `∂L = ⟨∂K_mb, G_mb⟩ + ⟨∂K, G_mm⟩ − (c/2σ²) Σ_i ∂k_ii`, where
//! `G_mb = (c/σ²)(β rᵀ + A − B)` and
//! `G_mm = (c/σ²)(B Aᵀ − β (A r)ᵀ − ½ A Aᵀ) − ½ (K⁻¹ − K⁻¹SK⁻¹ − ββᵀ)`;
//! `∂L/∂ln σ² = c Σ_i [−½ + (r_i² + k_ii − a_iᵀk_i + a_iᵀSa_i)/(2σ²)]`.

use crate::acquisition::{refine_block_by_fd, select_block_rows};
use crate::config::GroupNorm;
use crate::ebo::{BatchOptimizer, Failure};
use crate::error::{check_finite, ensure, EboError, Result};
use crate::laplace::{cholesky_lower, AdditiveLaplace, LN_2PI};
use crate::rng::{stream, Purpose};
use bo_acquisition::{from_unit, to_unit};
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Mat, Par};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// Relative jitter: `K_mm = s² (C_mm + 10⁻⁸ I)`.
const JITTER: f64 = 1e-8;

/// Box of the log-parameters during SGD \[I\]: rates `k_d ∈ [10⁻², 10³]`, `s² ∈ [10⁻⁴, 10⁴]`,
/// `σ² ∈ [10⁻⁸, 10⁴]` (unit-cube inputs, `y` in its own units).
const LOG_RATE_RANGE: (f64, f64) = (-4.605_170_185_988_091, 6.907_755_278_982_137);
const LOG_SIGNAL_RANGE: (f64, f64) = (-9.210_340_371_976_184, 9.210_340_371_976_184);
const LOG_NOISE_RANGE: (f64, f64) = (-18.420_680_743_952_367, 9.210_340_371_976_184);

/// A sparse variational GP with an [`AdditiveLaplace`] kernel times a signal variance.
#[derive(Debug, Clone)]
pub struct Svgp {
    kernel: AdditiveLaplace,
    signal_var: f64,
    /// Inducing inputs (unit cube).
    z: Vec<Vec<f64>>,
    noise_var: f64,
    /// `L Lᵀ = K_mm`.
    l: Mat<f64>,
    /// `K_mm⁻¹`.
    kinv: Mat<f64>,
    /// Natural parameters.
    theta1: Vec<f64>,
    prec: Mat<f64>,
    /// Moment parameters (kept in sync).
    mean: Vec<f64>,
    cov: Mat<f64>,
    /// `ln |S|`.
    ln_det_s: f64,
}

fn chol(a: &Mat<f64>, what: &'static str) -> Result<Mat<f64>> {
    let mut l = a.clone();
    cholesky_lower(&mut l).ok_or_else(|| EboError::Numerical {
        what,
        reason: format!("{}×{} matrix not positive definite", a.nrows(), a.ncols()),
    })?;
    Ok(l)
}

/// `A⁻¹` from the lower factor `L` of `A`.
fn inverse_from_chol(l: &Mat<f64>) -> Mat<f64> {
    let m = l.nrows();
    let mut x = Mat::<f64>::identity(m, m);
    solve_lower_triangular_in_place(l.as_ref(), x.as_mut(), Par::Seq);
    solve_upper_triangular_in_place(l.transpose(), x.as_mut(), Par::Seq);
    x
}

fn matvec(a: &Mat<f64>, v: &[f64]) -> Vec<f64> {
    (0..a.nrows())
        .map(|i| (0..a.ncols()).map(|j| a[(i, j)] * v[j]).sum())
        .collect()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

/// `κ_L(a, b)`, adding `w · ∂κ_L(a, b)/∂ln k_d` into `rate_grad[d]`, `w · ∂κ_L(a, b)/∂a_d`
/// into `input_grad_a[d]` and `w · ∂κ_L(a, b)/∂b_d = −w · ∂κ_L(a, b)/∂a_d` (the kernel depends on
/// `a − b` only) into `input_grad_b[d]` for every `d`, each when given (the inducing-input
/// gradient; `b` is the second inducing input of a `K_mm` pair). The L1 form is not
/// differentiable in `a` where `a_d = b_d`; it takes the subgradient 0 there, as the L2 form
/// does at `a = b` within a group.
fn kernel_grads(
    k: &AdditiveLaplace,
    a: &[f64],
    b: &[f64],
    w: f64,
    mut rate_grad: Option<&mut [f64]>,
    mut input_grad_a: Option<&mut [f64]>,
    mut input_grad_b: Option<&mut [f64]>,
) -> f64 {
    let kg = k.groups.len() as f64;
    let mut value = 0.0;
    for g in &k.groups {
        match k.norm {
            GroupNorm::L1 => {
                let s: f64 = g.iter().map(|&d| k.rates[d] * (a[d] - b[d]).abs()).sum();
                let c = (-s).exp() / kg;
                value += c;
                for &d in g {
                    let diff = a[d] - b[d];
                    if let Some(gr) = rate_grad.as_deref_mut() {
                        gr[d] -= w * c * k.rates[d] * diff.abs();
                    }
                    if diff != 0.0 {
                        let t = w * c * k.rates[d] * diff.signum();
                        if let Some(ga) = input_grad_a.as_deref_mut() {
                            ga[d] -= t;
                        }
                        if let Some(gb) = input_grad_b.as_deref_mut() {
                            gb[d] += t;
                        }
                    }
                }
            }
            GroupNorm::L2 => {
                let s2: f64 = g
                    .iter()
                    .map(|&d| (k.rates[d] * (a[d] - b[d])).powi(2))
                    .sum();
                let r = s2.sqrt();
                let c = (-r).exp() / kg;
                value += c;
                if r > 0.0 {
                    for &d in g {
                        let diff = a[d] - b[d];
                        if let Some(gr) = rate_grad.as_deref_mut() {
                            gr[d] -= w * c * (k.rates[d] * diff).powi(2) / r;
                        }
                        let t = w * c * k.rates[d] * k.rates[d] * diff / r;
                        if let Some(ga) = input_grad_a.as_deref_mut() {
                            ga[d] -= t;
                        }
                        if let Some(gb) = input_grad_b.as_deref_mut() {
                            gb[d] += t;
                        }
                    }
                }
            }
        }
    }
    value
}

impl Svgp {
    /// A model with unit signal variance, inducing inputs `z`, `q(u) = p(u)` (`m = 0`,
    /// `S = K_mm`).
    pub fn new(kernel: AdditiveLaplace, z: Vec<Vec<f64>>, noise_var: f64) -> Result<Self> {
        Self::with_signal(kernel, 1.0, z, noise_var)
    }

    /// [`Svgp::new`] with signal variance `s²`.
    pub fn with_signal(
        kernel: AdditiveLaplace,
        signal_var: f64,
        z: Vec<Vec<f64>>,
        noise_var: f64,
    ) -> Result<Self> {
        ensure(!z.is_empty(), "Svgp inducing points", || {
            "none given".into()
        })?;
        ensure(
            noise_var > 0.0 && noise_var.is_finite(),
            "Svgp noise_var",
            || format!("{noise_var} must be positive"),
        )?;
        ensure(
            signal_var > 0.0 && signal_var.is_finite(),
            "Svgp signal_var",
            || format!("{signal_var} must be positive"),
        )?;
        ensure(
            kernel.rates.iter().all(|r| *r > 0.0 && r.is_finite()),
            "Svgp kernel rates",
            || format!("{:?} must be positive", kernel.rates),
        )?;
        let m = z.len();
        let mut gp = Self {
            kernel,
            signal_var,
            z,
            noise_var,
            l: Mat::zeros(m, m),
            kinv: Mat::zeros(m, m),
            theta1: vec![0.0; m],
            prec: Mat::zeros(m, m),
            mean: vec![0.0; m],
            cov: Mat::zeros(m, m),
            ln_det_s: 0.0,
        };
        let kmm = gp.refresh_kmm()?;
        gp.prec = gp.kinv.clone();
        gp.cov = kmm;
        gp.ln_det_s = (0..m).map(|i| 2.0 * gp.l[(i, i)].ln()).sum();
        Ok(gp)
    }

    /// Recomputes `L` and `K⁻¹` from the current kernel; returns `K_mm`.
    fn refresh_kmm(&mut self) -> Result<Mat<f64>> {
        let m = self.z.len();
        let mut kmm = Mat::<f64>::zeros(m, m);
        for j in 0..m {
            kmm[(j, j)] = self.signal_var * (self.kernel.eval(&self.z[j], &self.z[j]) + JITTER);
            for i in j + 1..m {
                let v = self.signal_var * self.kernel.eval(&self.z[i], &self.z[j]);
                kmm[(i, j)] = v;
                kmm[(j, i)] = v;
            }
        }
        self.l = chol(&kmm, "SVGP K_mm")?;
        self.kinv = inverse_from_chol(&self.l);
        Ok(kmm)
    }

    /// Number of inducing points.
    pub fn n_inducing(&self) -> usize {
        self.z.len()
    }

    /// The kernel (unit variance part).
    pub fn kernel(&self) -> &AdditiveLaplace {
        &self.kernel
    }

    /// Signal variance `s²`.
    pub fn signal_var(&self) -> f64 {
        self.signal_var
    }

    /// Noise variance `σ²`.
    pub fn noise_var(&self) -> f64 {
        self.noise_var
    }

    /// Variational mean `m` and covariance `S` of `q(u)`.
    pub fn q(&self) -> (&[f64], &Mat<f64>) {
        (&self.mean, &self.cov)
    }

    /// The inducing inputs `Z` (unit cube).
    pub fn inducing(&self) -> &[Vec<f64>] {
        &self.z
    }

    /// Moves the inducing inputs to `z` (same count and dimension, finite), keeping
    /// `q(u) = N(m, S)`; on a `K_mm` that is not positive definite the old inputs are kept and
    /// the error returned.
    pub fn set_inducing(&mut self, z: Vec<Vec<f64>>) -> Result<()> {
        let p = self.log_params();
        self.update(&p, Some(z))
    }

    /// Sets the log-parameters and (optionally) the inducing inputs together with one `K_mm`
    /// refresh, restoring everything when the new `K_mm` is not positive definite.
    fn update(&mut self, p: &[f64], z: Option<Vec<Vec<f64>>>) -> Result<()> {
        let d = self.kernel.rates.len();
        if p.len() != d + 2 {
            return Err(EboError::DimensionMismatch {
                what: "SVGP log-parameters",
                expected: d + 2,
                got: p.len(),
            });
        }
        check_finite("SVGP log-parameters", p)?;
        if let Some(z) = &z {
            ensure(z.len() == self.z.len(), "SVGP inducing inputs", || {
                format!("{} points given, the model has {}", z.len(), self.z.len())
            })?;
            for (j, zj) in z.iter().enumerate() {
                if zj.len() != d {
                    return Err(EboError::DimensionMismatch {
                        what: "SVGP inducing input",
                        expected: d,
                        got: zj.len(),
                    });
                }
                ensure(
                    zj.iter().all(|v| v.is_finite()),
                    "SVGP inducing inputs",
                    || format!("point {j} = {zj:?} is not finite"),
                )?;
            }
        }
        let old = (
            self.kernel.rates.clone(),
            self.signal_var,
            self.noise_var,
            z.as_ref().map(|_| self.z.clone()),
        );
        for (r, v) in self.kernel.rates.iter_mut().zip(p) {
            *r = v.exp();
        }
        self.signal_var = p[d].exp();
        self.noise_var = p[d + 1].exp();
        if let Some(z) = z {
            self.z = z;
        }
        if let Err(e) = self.refresh_kmm() {
            let (rates, signal, noise, z_old) = old;
            (self.kernel.rates, self.signal_var, self.noise_var) = (rates, signal, noise);
            if let Some(z_old) = z_old {
                self.z = z_old;
            }
            self.refresh_kmm()?;
            return Err(e);
        }
        Ok(())
    }

    /// The log-parameters `(ln k_1 … ln k_D, ln s², ln σ²)`.
    pub fn log_params(&self) -> Vec<f64> {
        let mut p: Vec<f64> = self.kernel.rates.iter().map(|r| r.ln()).collect();
        p.push(self.signal_var.ln());
        p.push(self.noise_var.ln());
        p
    }

    /// Sets the log-parameters (order of [`Svgp::log_params`]) keeping `q(u) = N(m, S)`.
    pub fn set_log_params(&mut self, p: &[f64]) -> Result<()> {
        self.update(p, None)
    }

    /// `κ(a, b) = s² κ_L(a, b)`.
    fn k(&self, a: &[f64], b: &[f64]) -> f64 {
        self.signal_var * self.kernel.eval(a, b)
    }

    /// `K_mm⁻¹ k(Z, x)` for every `x` of `xs`, as columns (M × b).
    fn a_cols(&self, xs: &[&[f64]]) -> Mat<f64> {
        self.kmb_and_a(xs).1
    }

    /// `K_mb = k(Z, xs)` and `A = K_mm⁻¹ K_mb`.
    fn kmb_and_a(&self, xs: &[&[f64]]) -> (Mat<f64>, Mat<f64>) {
        let m = self.z.len();
        let kmb = Mat::from_fn(m, xs.len(), |i, c| self.k(&self.z[i], xs[c]));
        let mut a = kmb.clone();
        solve_lower_triangular_in_place(self.l.as_ref(), a.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(self.l.transpose(), a.as_mut(), Par::Seq);
        (kmb, a)
    }

    /// One natural-gradient step of size `rho` on the minibatch `(xb, yb)` drawn from `n`
    /// observations.
    pub fn natural_step(&mut self, xb: &[&[f64]], yb: &[f64], n: usize, rho: f64) -> Result<()> {
        let b = yb.len();
        ensure(b > 0 && xb.len() == b, "Svgp minibatch", || {
            format!("{} inputs and {b} outputs", xb.len())
        })?;
        let a = self.a_cols(xb);
        self.natural_step_with(&a, yb, n, rho)
    }

    fn natural_step_with(&mut self, a: &Mat<f64>, yb: &[f64], n: usize, rho: f64) -> Result<()> {
        let m = self.z.len();
        let b = yb.len();
        let scale = n as f64 / b as f64 / self.noise_var;
        for i in 0..m {
            let t1: f64 = (0..b).map(|c| a[(i, c)] * yb[c]).sum::<f64>() * scale;
            self.theta1[i] = (1.0 - rho) * self.theta1[i] + rho * t1;
        }
        let aat = a * a.transpose();
        for i in 0..m {
            for j in 0..m {
                let target = self.kinv[(i, j)] + scale * aat[(i, j)];
                self.prec[(i, j)] = (1.0 - rho) * self.prec[(i, j)] + rho * target;
            }
        }
        let lp = chol(&self.prec, "SVGP S⁻¹")?;
        self.cov = inverse_from_chol(&lp);
        self.ln_det_s = -(0..m).map(|i| 2.0 * lp[(i, i)].ln()).sum::<f64>();
        self.mean = matvec(&self.cov, &self.theta1);
        Ok(())
    }

    /// `KL(q(u) ‖ p(u)) = ½[tr(K⁻¹S) + mᵀK⁻¹m − M + ln|K| − ln|S|]`.
    pub fn kl(&self) -> Result<f64> {
        let m = self.z.len();
        let mut tr = 0.0;
        for i in 0..m {
            for j in 0..m {
                tr += self.kinv[(i, j)] * self.cov[(j, i)];
            }
        }
        let quad = dot(&self.mean, &matvec(&self.kinv, &self.mean));
        let ldk: f64 = (0..m).map(|i| 2.0 * self.l[(i, i)].ln()).sum();
        Ok(0.5 * (tr + quad - m as f64 + ldk - self.ln_det_s))
    }

    /// The bound of §7 on all of `(x, y)`.
    pub fn elbo(&self, x: &[Vec<f64>], y: &[f64]) -> Result<f64> {
        let xs: Vec<&[f64]> = x.iter().map(|v| v.as_slice()).collect();
        let a = self.a_cols(&xs);
        let s = self.noise_var;
        let mut sum = 0.0;
        for (c, xi) in x.iter().enumerate() {
            let ac: Vec<f64> = a.col(c).iter().copied().collect();
            let mu = dot(&ac, &self.mean);
            let ki: Vec<f64> = self.z.iter().map(|zj| self.k(zj, xi)).collect();
            let kii = self.k(xi, xi);
            let qii = dot(&ac, &ki);
            let sa = matvec(&self.cov, &ac);
            let r = y[c] - mu;
            sum += -0.5 * (LN_2PI + s.ln())
                - r * r / (2.0 * s)
                - ((kii - qii).max(0.0) + dot(&ac, &sa)) / (2.0 * s);
        }
        Ok(sum - self.kl()?)
    }

    /// The minibatch estimate of the bound, `(n/b) Σ_{i∈batch} ℓ_i − KL`, and its analytic
    /// gradient with respect to [`Svgp::log_params`] at fixed `q(u)` (module docs). With the
    /// whole data set and `n = b` it is the bound itself.
    pub fn elbo_grad(&self, xb: &[&[f64]], yb: &[f64], n: usize) -> Result<(f64, Vec<f64>)> {
        let b = yb.len();
        ensure(b > 0 && xb.len() == b, "Svgp minibatch", || {
            format!("{} inputs and {b} outputs", xb.len())
        })?;
        let (kmb, a) = self.kmb_and_a(xb);
        self.elbo_grad_with(&kmb, &a, xb, yb, n, None)
    }

    /// [`Svgp::elbo_grad`] and the gradient with respect to the inducing inputs at fixed
    /// `q(u)`, row-major `M × D` (`∂L/∂z_j = Σ_i G_mb[j,i] ∂k(z_j, x_i)/∂z_j +
    /// Σ_{l≠j} (G_mm[j,l] + G_mm[l,j]) ∂k(z_j, z_l)/∂z_j`; `k_ii` does not depend on `Z`).
    pub fn elbo_grad_inducing(
        &self,
        xb: &[&[f64]],
        yb: &[f64],
        n: usize,
    ) -> Result<(f64, Vec<f64>, Vec<f64>)> {
        let b = yb.len();
        ensure(b > 0 && xb.len() == b, "Svgp minibatch", || {
            format!("{} inputs and {b} outputs", xb.len())
        })?;
        let (kmb, a) = self.kmb_and_a(xb);
        let mut gz = vec![0.0; self.z.len() * self.kernel.rates.len()];
        let (value, grad) = self.elbo_grad_with(&kmb, &a, xb, yb, n, Some(&mut gz))?;
        Ok((value, grad, gz))
    }

    /// The bound, its log-parameter gradient and, into `gz` (row-major `M × D`) when given,
    /// its inducing-input gradient.
    fn elbo_grad_with(
        &self,
        kmb: &Mat<f64>,
        a: &Mat<f64>,
        xb: &[&[f64]],
        yb: &[f64],
        n: usize,
        mut gz: Option<&mut [f64]>,
    ) -> Result<(f64, Vec<f64>)> {
        let m = self.z.len();
        let b = yb.len();
        let d = self.kernel.rates.len();
        let s2n = self.noise_var;
        let c = n as f64 / b as f64;
        let beta = matvec(&self.kinv, &self.mean);
        let sa = &self.cov * a;
        let bm = &self.kinv * &sa;
        // Per-point terms.
        let mut value = 0.0;
        let mut dnoise = 0.0;
        let mut r = vec![0.0; b];
        for i in 0..b {
            let (mut mu, mut q, mut asa) = (0.0, 0.0, 0.0);
            for j in 0..m {
                mu += a[(j, i)] * self.mean[j];
                q += a[(j, i)] * kmb[(j, i)];
                asa += a[(j, i)] * sa[(j, i)];
            }
            r[i] = yb[i] - mu;
            let rest = r[i] * r[i] + self.signal_var - q + asa;
            value += -0.5 * (LN_2PI + s2n.ln()) - rest / (2.0 * s2n);
            dnoise += -0.5 + rest / (2.0 * s2n);
        }
        value = c * value - self.kl()?;
        dnoise *= c;
        // G_mb = (c/σ²)(β rᵀ + A − B).
        let g_mb = Mat::from_fn(m, b, |j, i| {
            c / s2n * (beta[j] * r[i] + a[(j, i)] - bm[(j, i)])
        });
        // G_mm = (c/σ²)(B Aᵀ − β (A r)ᵀ − ½ A Aᵀ) − ½ (K⁻¹ − K⁻¹SK⁻¹ − ββᵀ).
        let ar = matvec(a, &r);
        let bat = &bm * a.transpose();
        let aat = a * a.transpose();
        let ksk = &self.kinv * &self.cov * &self.kinv;
        let g_mm = Mat::from_fn(m, m, |j, l| {
            c / s2n * (bat[(j, l)] - beta[j] * ar[l] - 0.5 * aat[(j, l)])
                - 0.5 * (self.kinv[(j, l)] - ksk[(j, l)] - beta[j] * beta[l])
        });
        let mut grad = vec![0.0; d + 2];
        // Rates: ∂K = s² ∂C (the jitter does not depend on k). Signal variance: ∂K_mb = K_mb,
        // ∂K = K_mm (jitter included), ∂k_ii = k_ii.
        let mut gr = vec![0.0; d];
        let mut gs = 0.0;
        for i in 0..b {
            for j in 0..m {
                let w = g_mb[(j, i)] * self.signal_var;
                let row = gz.as_deref_mut().map(|g| &mut g[j * d..(j + 1) * d]);
                gs +=
                    w * kernel_grads(&self.kernel, &self.z[j], xb[i], w, Some(&mut gr), row, None);
            }
        }
        // ∂K is symmetric with a constant diagonal: pairs j < l count G_jl + G_lj.
        for j in 0..m {
            gs += g_mm[(j, j)] * self.signal_var * (1.0 + JITTER);
            for l in j + 1..m {
                let w = (g_mm[(j, l)] + g_mm[(l, j)]) * self.signal_var;
                // Rows j < l of the inducing gradient, from one kernel evaluation.
                let (row_j, row_l) = match gz.as_deref_mut() {
                    Some(g) => {
                        let (lo, hi) = g.split_at_mut(l * d);
                        (Some(&mut lo[j * d..(j + 1) * d]), Some(&mut hi[..d]))
                    }
                    None => (None, None),
                };
                let (zj, zl) = (&self.z[j], &self.z[l]);
                gs += w * kernel_grads(&self.kernel, zj, zl, w, Some(&mut gr), row_j, row_l);
            }
        }
        grad[..d].copy_from_slice(&gr);
        grad[d] = gs - c / (2.0 * s2n) * b as f64 * self.signal_var;
        grad[d + 1] = dnoise;
        Ok((value, grad))
    }

    /// One iteration of §7's fit on the minibatch `(xb, yb)` of `n` observations: a
    /// natural-gradient step of size `rho` on `q(u)`, then momentum-SGD steps along `∇L/n`
    /// (module docs) on the log-parameters (if `hyper` is given; clamped to the parameter box)
    /// and on the inducing inputs (if `inducing` is given; clamped to the unit cube), both
    /// gradients taken at the same point. A step whose `K_mm` is not positive definite is
    /// rejected: parameters and inputs kept, velocities zeroed. Returns the minibatch bound
    /// estimate before the SGD step (`None` without one).
    pub fn svi_step(
        &mut self,
        xb: &[&[f64]],
        yb: &[f64],
        n: usize,
        rho: f64,
        mut hyper: Option<&mut Momentum>,
        mut inducing: Option<&mut Momentum>,
    ) -> Result<Option<f64>> {
        let b = yb.len();
        ensure(b > 0 && xb.len() == b, "Svgp minibatch", || {
            format!("{} inputs and {b} outputs", xb.len())
        })?;
        let (kmb, a) = self.kmb_and_a(xb);
        self.natural_step_with(&a, yb, n, rho)?;
        if hyper.is_none() && inducing.is_none() {
            return Ok(None);
        }
        let d = self.kernel.rates.len();
        let m = self.z.len();
        let mut gz = inducing.as_ref().map(|_| vec![0.0; m * d]);
        let (value, grad) = self.elbo_grad_with(&kmb, &a, xb, yb, n, gz.as_deref_mut())?;
        let mut p = self.log_params();
        if let Some(mom) = hyper.as_deref_mut() {
            if mom.velocity.len() != d + 2 {
                mom.velocity = vec![0.0; d + 2];
            }
            for (k, (pk, gk)) in p.iter_mut().zip(&grad).enumerate() {
                let (lo, hi) = if k < d {
                    LOG_RATE_RANGE
                } else if k == d {
                    LOG_SIGNAL_RANGE
                } else {
                    LOG_NOISE_RANGE
                };
                mom.advance(k, pk, *gk / n as f64, (lo, hi));
            }
        }
        let new_z = match (inducing.as_deref_mut(), &gz) {
            (Some(mom), Some(gz)) => {
                if mom.velocity.len() != m * d {
                    mom.velocity = vec![0.0; m * d];
                }
                let mut z = self.z.clone();
                for (j, zj) in z.iter_mut().enumerate() {
                    for (c, v) in zj.iter_mut().enumerate() {
                        mom.advance(j * d + c, v, gz[j * d + c] / n as f64, (0.0, 1.0));
                    }
                }
                Some(z)
            }
            _ => None,
        };
        if let Err(e) = self.update(&p, new_z) {
            // K_mm of the proposed step is numerically singular (e.g. all rates tiny, or two
            // inducing inputs merged): keep the current state and restart the momentum.
            tracing::debug!(error = %e, "SVGP SGD step rejected");
            for mom in [hyper, inducing].into_iter().flatten() {
                mom.velocity.fill(0.0);
            }
        }
        Ok(Some(value))
    }

    /// Posterior mean and latent variance of `f(x)`.
    pub fn predict(&self, x: &[f64]) -> (f64, f64) {
        let a = self.a_cols(&[x]);
        let ac: Vec<f64> = a.col(0).iter().copied().collect();
        let k: Vec<f64> = self.z.iter().map(|zj| self.k(zj, x)).collect();
        let mu = dot(&ac, &self.mean);
        let var = self.k(x, x) - dot(&ac, &k) + dot(&ac, &matvec(&self.cov, &ac));
        (mu, var.max(0.0))
    }

    /// `η = (f* − μ)/sqrt(σ² + σ_n²)` at each point (§3.5 with noise, §9 item 14).
    pub fn eta_many(&self, xs: &[Vec<f64>], f_star: f64) -> Vec<f64> {
        let refs: Vec<&[f64]> = xs.iter().map(|v| v.as_slice()).collect();
        let a = self.a_cols(&refs);
        let sa = &self.cov * &a;
        xs.iter()
            .enumerate()
            .map(|(c, x)| {
                let (mut mu, mut q, mut asa) = (0.0, 0.0, 0.0);
                for j in 0..self.z.len() {
                    mu += a[(j, c)] * self.mean[j];
                    q += a[(j, c)] * self.k(&self.z[j], x);
                    asa += a[(j, c)] * sa[(j, c)];
                }
                let var = (self.k(x, x) - q + asa).max(0.0);
                (f_star - mu) / (var + self.noise_var).sqrt()
            })
            .collect()
    }
}

/// Momentum-SGD state for the kernel log-parameters (§7: step 0.1, momentum 0.9).
#[derive(Debug, Clone, PartialEq)]
pub struct Momentum {
    /// Step size `η`.
    pub step: f64,
    /// Momentum `μ`.
    pub momentum: f64,
    /// Velocity `v` (resized to the parameter count on first use).
    pub velocity: Vec<f64>,
    /// Largest change of one log-parameter per step, `|v_k| ≤ max_step` \[I\] (0.5: the
    /// minibatch gradients of a bound far from its optimum are large, and without a cap the
    /// first steps throw `σ²` and `s²` orders of magnitude away).
    pub max_step: f64,
}

impl Momentum {
    /// One momentum step of coordinate `k` along the ascent direction `g`: `v ← μ v + η g`
    /// capped at `±max_step`, `x ← x + v` clamped to `range` (a clamped step zeroes `v`).
    fn advance(&mut self, k: usize, x: &mut f64, g: f64, range: (f64, f64)) {
        let v =
            (self.momentum * self.velocity[k] + self.step * g).clamp(-self.max_step, self.max_step);
        self.velocity[k] = v;
        let new = (*x + v).clamp(range.0, range.1);
        if new != *x + v {
            self.velocity[k] = 0.0;
        }
        *x = new;
    }

    /// Zero velocity.
    pub fn new(step: f64, momentum: f64) -> Self {
        Self {
            step,
            momentum,
            velocity: Vec::new(),
            max_step: 0.5,
        }
    }
}

impl Svgp {
    /// The minibatch estimate `(n/b) Σ_{i∈batch} ℓ_i − KL` of the bound on `(x, y)` drawn from
    /// `n` observations (the bound itself when `(x, y)` is all of the data and `n = b`).
    pub fn elbo_estimate(&self, x: &[Vec<f64>], y: &[f64], n: usize) -> Result<f64> {
        ensure(
            !y.is_empty() && x.len() == y.len(),
            "Svgp minibatch",
            || format!("{} inputs and {} outputs", x.len(), y.len()),
        )?;
        let kl = self.kl()?;
        let data = self.elbo(x, y)? + kl;
        Ok(n as f64 / y.len() as f64 * data - kl)
    }
}

mod optimizer;
pub use optimizer::{svgp_block_batch, SviConfig, SviOptimizer};
