//! Sparse variational GP (Hensman, Fusi, Lawrence 2013, "GPs for big data") and the BO-SVI /
//! BO-Add-SVI baselines of ch. 8 §7.
//!
//! `q(u) = N(m, S)` over the function values at `M` inducing inputs `Z` (a random subset of
//! the data, fixed). Bound (§7):
//! `L = Σ_i [ln N(y_i | a_iᵀm, σ²) − (k_ii − a_iᵀk_i + a_iᵀ S a_i)/(2σ²)] − KL(q(u) ‖ p(u))`,
//! `a_i = K_mm⁻¹ k_i`. `q(u)` is fitted by natural-gradient steps on minibatches: with
//! natural parameters `θ₁ = S⁻¹m`, `Θ₂ = S⁻¹`, the minibatch estimate of the optimum is
//! `Θ̂₂ = K⁻¹ + (n/b) K⁻¹K_mb K_bm K⁻¹/σ²`, `θ̂₁ = (n/b) K⁻¹ K_mb y_b / σ²`, and a step of size
//! `ρ` is `θ ← (1 − ρ) θ + ρ θ̂` (for the Gaussian likelihood a full-batch step with `ρ = 1`
//! lands on the optimum, Titsias' bound). Prediction
//! `μ = a_*ᵀ m`, `σ² = k_** − a_*ᵀ k_* + a_*ᵀ S a_*`.
//!
//! Simplification (allowed by §7 [I]): kernel hyper-parameters are fixed (no momentum SGD on
//! their log values) and inducing inputs are not optimised; the acquisition is the
//! random-search part of §3.5 (no L-BFGS refinement of a block).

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

/// A sparse variational GP with a fixed [`AdditiveLaplace`] kernel (unit prior variance).
#[derive(Debug, Clone)]
pub struct Svgp {
    kernel: AdditiveLaplace,
    /// Inducing inputs (unit cube).
    z: Vec<Vec<f64>>,
    noise_var: f64,
    /// `L Lᵀ = K_mm + jitter I`.
    l: Mat<f64>,
    /// `K_mm⁻¹`.
    kinv: Mat<f64>,
    /// Natural parameters.
    theta1: Vec<f64>,
    prec: Mat<f64>,
    /// Moment parameters (kept in sync).
    mean: Vec<f64>,
    cov: Mat<f64>,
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

impl Svgp {
    /// A model with inducing inputs `z`, `q(u) = p(u)` (`m = 0`, `S = K_mm`).
    pub fn new(kernel: AdditiveLaplace, z: Vec<Vec<f64>>, noise_var: f64) -> Result<Self> {
        ensure(!z.is_empty(), "Svgp inducing points", || {
            "none given".into()
        })?;
        ensure(
            noise_var > 0.0 && noise_var.is_finite(),
            "Svgp noise_var",
            || format!("{noise_var} must be positive"),
        )?;
        let m = z.len();
        let jitter = 1e-8;
        let kmm = Mat::from_fn(m, m, |i, j| {
            kernel.eval(&z[i], &z[j]) + if i == j { jitter } else { 0.0 }
        });
        let l = chol(&kmm, "SVGP K_mm")?;
        let kinv = inverse_from_chol(&l);
        Ok(Self {
            kernel,
            z,
            noise_var,
            l,
            prec: kinv.clone(),
            kinv,
            theta1: vec![0.0; m],
            mean: vec![0.0; m],
            cov: kmm,
        })
    }

    /// Number of inducing points.
    pub fn n_inducing(&self) -> usize {
        self.z.len()
    }

    /// The kernel.
    pub fn kernel(&self) -> &AdditiveLaplace {
        &self.kernel
    }

    /// `K_mm⁻¹ k(Z, x)` for every `x` of `xs`, as columns (M × b).
    fn a_cols(&self, xs: &[&[f64]]) -> Mat<f64> {
        let m = self.z.len();
        let mut a = Mat::from_fn(m, xs.len(), |i, c| self.kernel.eval(&self.z[i], xs[c]));
        solve_lower_triangular_in_place(self.l.as_ref(), a.as_mut(), Par::Seq);
        solve_upper_triangular_in_place(self.l.transpose(), a.as_mut(), Par::Seq);
        a
    }

    /// One natural-gradient step of size `rho` on the minibatch `(xb, yb)` drawn from `n`
    /// observations.
    pub fn natural_step(&mut self, xb: &[&[f64]], yb: &[f64], n: usize, rho: f64) -> Result<()> {
        let m = self.z.len();
        let b = yb.len();
        ensure(b > 0 && xb.len() == b, "Svgp minibatch", || {
            format!("{} inputs and {b} outputs", xb.len())
        })?;
        let scale = n as f64 / b as f64 / self.noise_var;
        // K_mb: A = K⁻¹ K_mb, then K⁻¹ K_mb K_bm K⁻¹ = A Aᵀ.
        let a = self.a_cols(xb);
        for i in 0..m {
            let t1: f64 = (0..b).map(|c| a[(i, c)] * yb[c]).sum::<f64>() * scale;
            self.theta1[i] = (1.0 - rho) * self.theta1[i] + rho * t1;
        }
        let aat = &a * a.transpose();
        for i in 0..m {
            for j in 0..m {
                let target = self.kinv[(i, j)] + scale * aat[(i, j)];
                self.prec[(i, j)] = (1.0 - rho) * self.prec[(i, j)] + rho * target;
            }
        }
        let lp = chol(&self.prec, "SVGP S⁻¹")?;
        self.cov = inverse_from_chol(&lp);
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
        let ls = chol(&self.cov, "SVGP S")?;
        let lds: f64 = (0..m).map(|i| 2.0 * ls[(i, i)].ln()).sum();
        Ok(0.5 * (tr + quad - m as f64 + ldk - lds))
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
            let ki: Vec<f64> = self.z.iter().map(|zj| self.kernel.eval(zj, xi)).collect();
            let kii = self.kernel.eval(xi, xi);
            let qii = dot(&ac, &ki);
            let sa = matvec(&self.cov, &ac);
            let r = y[c] - mu;
            sum += -0.5 * (LN_2PI + s.ln())
                - r * r / (2.0 * s)
                - ((kii - qii).max(0.0) + dot(&ac, &sa)) / (2.0 * s);
        }
        Ok(sum - self.kl()?)
    }

    /// Posterior mean and latent variance of `f(x)`.
    pub fn predict(&self, x: &[f64]) -> (f64, f64) {
        let a = self.a_cols(&[x]);
        let ac: Vec<f64> = a.col(0).iter().copied().collect();
        let k: Vec<f64> = self.z.iter().map(|zj| self.kernel.eval(zj, x)).collect();
        let mu = dot(&ac, &self.mean);
        let var = self.kernel.eval(x, x) - dot(&ac, &k) + dot(&ac, &matvec(&self.cov, &ac));
        (mu, var.max(0.0))
    }

    /// `η = (f* − μ)/sqrt(σ² + σ_n²)` at each point (§3.5 with noise, §9 item 14).
    pub fn eta_many(&self, xs: &[Vec<f64>], f_star: f64) -> Vec<f64> {
        let refs: Vec<&[f64]> = xs.iter().map(|v| v.as_slice()).collect();
        let a = self.a_cols(&refs);
        xs.iter()
            .enumerate()
            .map(|(c, x)| {
                let ac: Vec<f64> = a.col(c).iter().copied().collect();
                let k: Vec<f64> = self.z.iter().map(|zj| self.kernel.eval(zj, x)).collect();
                let mu = dot(&ac, &self.mean);
                let var = (self.kernel.eval(x, x) - dot(&ac, &k)
                    + dot(&ac, &matvec(&self.cov, &ac)))
                .max(0.0);
                (f_star - mu) / (var + self.noise_var).sqrt()
            })
            .collect()
    }
}

/// BO-SVI / BO-Add-SVI settings (ch. 8 §7; E5 uses 100 iterations, push/rover 500).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SviConfig {
    /// Additive kernel with a random grouping per outer loop (BO-Add-SVI) or one isotropic
    /// group (BO-SVI).
    pub additive: bool,
    /// Inducing points (200), a random subset of the data.
    pub n_inducing: usize,
    /// Minibatch size (100).
    pub minibatch: usize,
    /// Natural-gradient iterations per BO step (BO-SVI: 500, or 100 in E5).
    pub iterations: usize,
    /// BO-Add-SVI: random groupings tried per BO step (3), each with `inner_iterations`.
    pub outer_loops: usize,
    /// BO-Add-SVI: iterations per grouping (50).
    pub inner_iterations: usize,
    /// Natural-gradient step size (0.1).
    pub step: f64,
    /// Laplace rate per dimension of the kernel [I] (fixed).
    pub rate: u32,
    /// Largest group of the random groupings (3).
    pub dim_limit: usize,
    /// Observation noise sd.
    pub noise_sd: f64,
    /// `f*` of `η`.
    pub f_star: f64,
    /// Random points per block of the acquisition.
    pub opt_n: usize,
    /// Seed.
    pub seed: u64,
}

impl SviConfig {
    /// The §7 settings: 200 inducing points, minibatch 100, 500 iterations (BO-SVI) or
    /// 3 × 50 (BO-Add-SVI), step 0.1.
    pub fn new(additive: bool, noise_sd: f64, f_star: f64) -> Self {
        Self {
            additive,
            n_inducing: 200,
            minibatch: 100,
            iterations: 500,
            outer_loops: 3,
            inner_iterations: 50,
            step: 0.1,
            rate: 10,
            dim_limit: 3,
            noise_sd,
            f_star,
            opt_n: 1000,
            seed: 0,
        }
    }
}

/// BO-SVI / BO-Add-SVI as an ask/tell batch optimiser (ch. 8 §7).
#[derive(Debug, Clone)]
pub struct SviOptimizer {
    config: SviConfig,
    bounds: Vec<(f64, f64)>,
    x: Vec<Vec<f64>>,
    y: Vec<f64>,
    iteration: u64,
    pending: Vec<Vec<f64>>,
    failures: Vec<Failure>,
}

/// A random grouping with groups of at most `limit` dims.
fn random_groups(d: usize, limit: usize, rng: &mut impl Rng) -> Vec<usize> {
    let mut perm: Vec<usize> = (0..d).collect();
    for i in (1..d).rev() {
        perm.swap(i, rng.random_range(0..=i));
    }
    let mut z = vec![0; d];
    let (mut label, mut i) = (0, 0);
    while i < d {
        let size = rng.random_range(1..=limit.max(1)).min(d - i);
        for &j in &perm[i..i + size] {
            z[j] = label;
        }
        label += 1;
        i += size;
    }
    z
}

impl SviOptimizer {
    /// A fresh run.
    pub fn new(bounds: Vec<(f64, f64)>, config: SviConfig) -> Result<Self> {
        ensure(
            config.n_inducing >= 1 && config.minibatch >= 1,
            "SviConfig",
            || "n_inducing and minibatch must be ≥ 1".into(),
        )?;
        ensure(
            config.step > 0.0 && config.step <= 1.0,
            "SviConfig::step",
            || format!("{} must lie in (0, 1]", config.step),
        )?;
        Ok(Self {
            config,
            bounds,
            x: Vec::new(),
            y: Vec::new(),
            iteration: 0,
            pending: Vec::new(),
            failures: Vec::new(),
        })
    }

    fn fit(&self, z: &[usize], iterations: usize, rng: &mut impl Rng) -> Result<Svgp> {
        let d = self.bounds.len();
        let n = self.x.len();
        let norm = if self.config.additive {
            GroupNorm::L1
        } else {
            GroupNorm::L2
        };
        let kernel = AdditiveLaplace::new(z, &vec![self.config.rate; d], norm);
        let mut idx: Vec<usize> = (0..n).collect();
        let m = self.config.n_inducing.min(n);
        for i in 0..m {
            let j = rng.random_range(i..n);
            idx.swap(i, j);
        }
        let inducing: Vec<Vec<f64>> = idx[..m].iter().map(|&i| self.x[i].clone()).collect();
        let noise = self.config.noise_sd * self.config.noise_sd;
        let mut gp = Svgp::new(kernel, inducing, noise)?;
        let b = self.config.minibatch.min(n);
        for _ in 0..iterations {
            let batch: Vec<usize> = (0..b).map(|_| rng.random_range(0..n)).collect();
            let xb: Vec<&[f64]> = batch.iter().map(|&i| self.x[i].as_slice()).collect();
            let yb: Vec<f64> = batch.iter().map(|&i| self.y[i]).collect();
            gp.natural_step(&xb, &yb, n, self.config.step)?;
        }
        Ok(gp)
    }

    /// The model of the next BO step: BO-SVI fits one isotropic model; BO-Add-SVI draws
    /// `outer_loops` random groupings and keeps the one with the best bound.
    pub fn model(&self, rng: &mut impl Rng) -> Result<Svgp> {
        let d = self.bounds.len();
        if !self.config.additive {
            return self.fit(&vec![0; d], self.config.iterations, rng);
        }
        let mut best: Option<(f64, Svgp)> = None;
        for _ in 0..self.config.outer_loops.max(1) {
            let z = random_groups(d, self.config.dim_limit, rng);
            let gp = self.fit(&z, self.config.inner_iterations, rng)?;
            let sub: Vec<usize> = (0..self.config.minibatch.min(self.x.len()) * 5)
                .map(|_| rng.random_range(0..self.x.len()))
                .collect();
            let xs: Vec<Vec<f64>> = sub.iter().map(|&i| self.x[i].clone()).collect();
            let ys: Vec<f64> = sub.iter().map(|&i| self.y[i]).collect();
            let e = gp.elbo(&xs, &ys)?;
            if best.as_ref().is_none_or(|(b, _)| e > *b) {
                best = Some((e, gp));
            }
        }
        Ok(best.expect("at least one loop").1)
    }
}

/// `n` candidates by one block-coordinate pass of random search on `η` over the kernel's
/// groups (§3.5 without the L-BFGS refinement): the best `ceil(n/2)` values of each block
/// and random others.
fn block_random_batch(
    gp: &Svgp,
    d: usize,
    n: usize,
    f_star: f64,
    opt_n: usize,
    rng: &mut impl Rng,
) -> Vec<Vec<f64>> {
    let anchor: Vec<f64> = (0..d).map(|_| rng.random::<f64>()).collect();
    let mut rows = vec![anchor.clone(); n];
    let mut anchor = anchor;
    let groups = gp.kernel().groups.clone();
    let mut order: Vec<usize> = (0..groups.len()).collect();
    for i in (1..order.len()).rev() {
        order.swap(i, rng.random_range(0..=i));
    }
    let keep = n.div_ceil(2);
    let opt_n = opt_n.max(2 * n);
    for &m in &order {
        let dims = &groups[m];
        let pts: Vec<Vec<f64>> = (0..opt_n)
            .map(|_| {
                let mut p = anchor.clone();
                for &j in dims {
                    p[j] = rng.random::<f64>();
                }
                p
            })
            .collect();
        let eta = gp.eta_many(&pts, f_star);
        let mut idx: Vec<usize> = (0..opt_n).collect();
        idx.sort_by(|&a, &b| eta[a].total_cmp(&eta[b]).then(a.cmp(&b)));
        let mut chosen: Vec<usize> = idx[..keep].to_vec();
        let mut rest = idx[keep..].to_vec();
        for i in 0..(n - keep).min(rest.len()) {
            let j = rng.random_range(i..rest.len());
            rest.swap(i, j);
        }
        chosen.extend(rest.into_iter().take(n - keep));
        for (r, row) in rows.iter_mut().enumerate() {
            for &j in dims {
                row[j] = pts[chosen[r % chosen.len()]][j];
            }
        }
        for &j in dims {
            anchor[j] = rows[0][j];
        }
    }
    rows
}

impl BatchOptimizer for SviOptimizer {
    fn ask(&mut self, n: usize) -> Result<Vec<Vec<f64>>> {
        ensure(n >= 1, "batch size", || {
            "0: ask for at least one point".into()
        })?;
        if !self.pending.is_empty() {
            return Ok(self.pending.clone());
        }
        let d = self.bounds.len();
        let t = self.iteration + 1;
        let mut rng = stream(self.config.seed, t, 7, Purpose::Baseline);
        let unit: Vec<Vec<f64>> = if self.x.is_empty() {
            (0..n)
                .map(|_| (0..d).map(|_| rng.random::<f64>()).collect())
                .collect()
        } else {
            let gp = self.model(&mut rng)?;
            block_random_batch(&gp, d, n, self.config.f_star, self.config.opt_n, &mut rng)
        };
        self.pending = unit.iter().map(|u| from_unit(&self.bounds, u)).collect();
        Ok(self.pending.clone())
    }

    fn tell(&mut self, x: &[f64], y: f64) -> Result<()> {
        if x.len() != self.bounds.len() {
            return Err(EboError::DimensionMismatch {
                what: "told point",
                expected: self.bounds.len(),
                got: x.len(),
            });
        }
        check_finite("told point x", x)?;
        if !y.is_finite() {
            return Err(EboError::NonFinite {
                what: "observation y (record it with tell_failure instead)",
                index: self.y.len(),
                value: y,
            });
        }
        self.x.push(
            to_unit(&self.bounds, x)
                .into_iter()
                .map(|v| v.clamp(0.0, 1.0))
                .collect(),
        );
        self.y.push(y);
        self.done(x);
        Ok(())
    }

    fn tell_failure(&mut self, x: &[f64], reason: &str) -> Result<()> {
        self.failures.push(Failure {
            x: x.to_vec(),
            iteration: self.iteration + 1,
            reason: reason.into(),
        });
        self.done(x);
        Ok(())
    }

    fn n_obs(&self) -> usize {
        self.y.len()
    }

    fn best(&self) -> Option<(Vec<f64>, f64)> {
        let i = (0..self.y.len()).max_by(|&a, &b| self.y[a].total_cmp(&self.y[b]))?;
        Some((from_unit(&self.bounds, &self.x[i]), self.y[i]))
    }
}

impl SviOptimizer {
    fn done(&mut self, x: &[f64]) {
        if let Some(i) = self.pending.iter().position(|p| p == x) {
            self.pending.remove(i);
            if self.pending.is_empty() {
                self.iteration += 1;
            }
        }
    }
}
