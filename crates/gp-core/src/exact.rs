//! Exact GP regression on one Cholesky factor: the model every chapter uses (thesis ch. 6
//! §1.2–1.3, ch. 8 §1.1, ch. 3 §3.1).
//!
//! With `K_y = K(X, X) + σ²I (+ jitter·I)`, `L Lᵀ = K_y` and `α = K_y⁻¹ y`:
//! `μ(x) = k(x)ᵀα`, `v_f(x) = k(x, x) − ‖L⁻¹k(x)‖²` and
//! `log p(y | X) = −½ yᵀα − Σ log L_ii − (n/2) log 2π`.
//!
//! Output standardisation ([`FitOptions::standardize`], off by default as ch. 6 §0 asks) works
//! like scikit-learn's `normalize_y`: the GP is fitted to `(y − mean)/scale`, the kernel and the
//! noise variance passed to [`ExactGp::fit`] describe those standardised outputs, and every
//! prediction (and [`ExactGp::noise_var`]) is mapped back to the units of `y`.

use crate::cholesky::{factor_in_place_with_jitter, JitterPolicy};
use crate::error::{check_finite_mat, check_finite_vec, GpError, Result};
use crate::kernel::{rows_of, Kernel};
use crate::surrogate::Surrogate;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::inverse::{inverse, inverse_scratch};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::prelude::{Reborrow, ReborrowMut};
use faer::{Accum, Mat, MatMut, MatRef, Par, Side};
use rand::Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// Candidate columns per blocked triangular solve in [`Surrogate::predict_many`]: bounds the
/// `n × PREDICT_CHUNK` work matrix (64 MiB at n = 4000).
pub const PREDICT_CHUNK: usize = 2048;

/// Columns per parallel task when filling the cross-covariance block. A fixed size (not one
/// derived from the thread count) keeps results independent of the number of threads.
const CROSS_TASK_COLS: usize = 256;

/// `cross_grad(x, x_i, grad)`: a cross-covariance that also writes its gradient in `x`.
type CrossGrad<'a> = dyn Fn(&[f64], &[f64], &mut [f64]) -> f64 + 'a;

/// `ln 2π`.
const LN_2PI: f64 = 1.837_877_066_409_345_5;

/// Noise variances at or below this multiple of the mean prior variance count as noise-free
/// for the duplicate-row check.
const NOISELESS_REL: f64 = 1e-12;

/// How [`ExactGp::fit`] treats the data.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct FitOptions {
    /// Fit to `(y − mean(y)) / std(y)` and map predictions back (scikit-learn's `normalize_y`).
    /// Off by default: the thesis' reference code puts a zero-mean prior on raw `y` (ch. 6 §0).
    pub standardize: bool,
    /// Jitter escalation for the Cholesky factorisation of `K + σ²I`.
    pub jitter: JitterPolicy,
}

impl FitOptions {
    /// Default options with standardisation switched on.
    pub fn standardized() -> Self {
        Self {
            standardize: true,
            ..Self::default()
        }
    }
}

/// The affine map between observations and the GP's internal outputs: `y = mean + scale · ỹ`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OutputScaling {
    /// Offset (the mean of `y` at fit time when standardising, else 0).
    pub mean: f64,
    /// Scale (the population standard deviation of `y` at fit time when standardising, 1 when
    /// that is zero or when not standardising).
    pub scale: f64,
}

impl OutputScaling {
    /// No scaling: `ỹ = y`.
    pub const IDENTITY: Self = Self {
        mean: 0.0,
        scale: 1.0,
    };

    /// Mean and population standard deviation (ddof = 0, as scikit-learn) of `y`; a zero
    /// deviation (one point, or constant data) becomes 1.
    pub fn from_data(y: &[f64]) -> Self {
        let n = y.len().max(1) as f64;
        let mean = y.iter().sum::<f64>() / n;
        let var = y.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
        let sd = var.sqrt();
        Self {
            mean,
            scale: if sd > 0.0 && sd.is_finite() { sd } else { 1.0 },
        }
    }

    /// `ỹ = (y − mean) / scale`.
    pub fn to_model(&self, y: f64) -> f64 {
        (y - self.mean) / self.scale
    }

    fn validate(&self) -> Result<()> {
        if !(self.mean.is_finite() && self.scale.is_finite() && self.scale > 0.0) {
            return Err(GpError::InvalidArgument {
                what: "OutputScaling",
                reason: format!(
                    "need finite mean and positive finite scale, got mean {} scale {}",
                    self.mean, self.scale
                ),
            });
        }
        Ok(())
    }
}

/// An exact GP posterior (zero prior mean) on observations `(X, y)` with Gaussian noise.
///
/// Holds the data, the lower Cholesky factor of `K + σ²I + jitter·I` and `α`. The kernel `K`
/// is assumed stationary where that matters (the `x`-gradient of the prior variance `k(x, x)`
/// is taken to be zero, true for SE, Matérn, Laplace and their additive sums).
#[derive(Debug, Clone)]
pub struct ExactGp<K: Kernel> {
    kernel: K,
    x: Mat<f64>,
    /// The rows of `x`, row-major, for per-point kernel evaluations.
    x_rows: Vec<f64>,
    y: Vec<f64>,
    scaling: OutputScaling,
    /// Noise variance in model (standardised) units.
    noise_var: f64,
    opts: FitOptions,
    /// Storage of the factor with spare capacity: `L` is its leading n×n block (the rest is
    /// zero), so that [`ExactGp::append`] writes one new row in place instead of copying.
    chol: Mat<f64>,
    /// `β = L⁻¹ỹ`, kept so that an append extends it by one entry.
    beta: Vec<f64>,
    alpha: Vec<f64>,
    jitter: f64,
}

/// Serialisable description of a fitted [`ExactGp`]; [`ExactGp::from_state`] refits from it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExactGpState<K> {
    /// The kernel (hyperparameters in model units).
    pub kernel: K,
    /// Inputs, one row per observation.
    pub x: Vec<Vec<f64>>,
    /// Observations in the units of `y`.
    pub y: Vec<f64>,
    /// Noise variance in model units (as passed to [`ExactGp::fit`]).
    pub noise_var: f64,
    /// Fit options.
    pub opts: FitOptions,
    /// The output scaling in force (frozen at fit time, kept across appends).
    pub scaling: OutputScaling,
}

/// `L` (leading block of a buffer with spare capacity), `β = L⁻¹ỹ`, `α` and the jitter of
/// one factorisation.
struct Factor {
    chol: Mat<f64>,
    beta: Vec<f64>,
    alpha: Vec<f64>,
    jitter: f64,
}

/// Spare rows/columns of factor storage for a GP of `n` points: `8 + n/16` (at most 13% more
/// memory), so appends reallocate only every `n/16` points and the copy costs O(n) amortised.
fn spare_capacity(n: usize) -> usize {
    8 + n / 16
}

impl<K: Kernel> ExactGp<K> {
    /// Fits the GP to the rows of `x` (n×d) and the observations `y` with noise variance
    /// `noise_var` (ch. 6 §1.2).
    ///
    /// Errors: [`GpError::DimensionMismatch`] (`y.len() ≠ n`, `d ≠ kernel.dim()`),
    /// [`GpError::NoData`] (n = 0), [`GpError::NonFinite`] (naming row, column and value of a
    /// NaN/∞ in `X` or `y`), [`GpError::InvalidHyperparameter`] (negative, NaN or infinite
    /// noise, or a non-finite kernel log-parameter), [`GpError::DuplicatePoints`] (identical
    /// rows while `noise_var ≤ 1e-12 ·` mean prior variance; with more noise duplicates are
    /// legitimate repeated observations) and [`GpError::NotPositiveDefinite`] after the jitter
    /// retries of `opts.jitter`.
    pub fn fit(
        kernel: K,
        x: MatRef<'_, f64>,
        y: &[f64],
        noise_var: f64,
        opts: FitOptions,
    ) -> Result<Self> {
        validate_data(&kernel, x, y, noise_var)?;
        opts.jitter.validate()?;
        let scaling = if opts.standardize {
            OutputScaling::from_data(y)
        } else {
            OutputScaling::IDENTITY
        };
        Self::fit_validated(kernel, x.to_owned(), y.to_vec(), noise_var, opts, scaling)
    }

    /// Rebuilds a GP from a serialised state: refits `L` and `α`, reusing the stored output
    /// scaling, so a GP grown by [`ExactGp::append`] comes back with the same scaling and, up
    /// to rounding, the same posterior. Validates like [`ExactGp::fit`] (plus ragged rows and
    /// an invalid scaling).
    pub fn from_state(state: ExactGpState<K>) -> Result<Self> {
        let d = state.kernel.dim();
        for row in &state.x {
            if row.len() != d {
                return Err(GpError::DimensionMismatch {
                    what: "row of ExactGpState::x (kernel input dimension)",
                    expected: d,
                    got: row.len(),
                });
            }
        }
        state.scaling.validate()?;
        if !state.opts.standardize && state.scaling != OutputScaling::IDENTITY {
            return Err(GpError::InvalidArgument {
                what: "ExactGpState::scaling",
                reason: "a non-identity scaling needs opts.standardize = true".into(),
            });
        }
        let x = Mat::from_fn(state.x.len(), d, |i, j| state.x[i][j]);
        validate_data(&state.kernel, x.as_ref(), &state.y, state.noise_var)?;
        state.opts.jitter.validate()?;
        Self::fit_validated(
            state.kernel,
            x,
            state.y,
            state.noise_var,
            state.opts,
            state.scaling,
        )
    }

    fn fit_validated(
        kernel: K,
        x: Mat<f64>,
        y: Vec<f64>,
        noise_var: f64,
        opts: FitOptions,
        scaling: OutputScaling,
    ) -> Result<Self> {
        let ys: Vec<f64> = y.iter().map(|&v| scaling.to_model(v)).collect();
        let spare = spare_capacity(x.nrows());
        let f = factorize(&kernel, x.as_ref(), &ys, noise_var, &opts.jitter, spare)?;
        let x_rows = rows_of(x.as_ref());
        Ok(Self {
            kernel,
            x,
            x_rows,
            y,
            scaling,
            noise_var,
            opts,
            chol: f.chol,
            beta: f.beta,
            alpha: f.alpha,
            jitter: f.jitter,
        })
    }

    /// The kernel (its hyperparameters describe the model, i.e. standardised, outputs).
    pub fn kernel(&self) -> &K {
        &self.kernel
    }

    /// Noise variance `σ²` in the units of `y` (`scale² ·` the model noise variance).
    pub fn noise_var(&self) -> f64 {
        self.noise_var * self.scaling.scale * self.scaling.scale
    }

    /// Noise variance in model units, as passed to [`ExactGp::fit`].
    pub fn model_noise_var(&self) -> f64 {
        self.noise_var
    }

    /// Number of observations.
    pub fn n(&self) -> usize {
        self.y.len()
    }

    /// Input dimension.
    pub fn dim(&self) -> usize {
        self.x.ncols()
    }

    /// Inputs (n×d).
    pub fn x(&self) -> MatRef<'_, f64> {
        self.x.as_ref()
    }

    /// Observations in the units of `y`.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// The output scaling in force (identity unless standardising).
    pub fn scaling(&self) -> OutputScaling {
        self.scaling
    }

    /// The fit options.
    pub fn options(&self) -> &FitOptions {
        &self.opts
    }

    /// Lower Cholesky factor `L` of `K + σ²I + jitter·I` (model units), upper triangle zero.
    pub fn chol(&self) -> MatRef<'_, f64> {
        let n = self.n();
        self.chol.as_ref().submatrix(0, 0, n, n)
    }

    /// `α = K_y⁻¹ ỹ` in model units: `μ(x) = mean + scale · k(x)ᵀα`.
    pub fn alpha(&self) -> &[f64] {
        &self.alpha
    }

    /// The jitter that was added to the diagonal (model units; 0 when none was needed).
    pub fn jitter(&self) -> f64 {
        self.jitter
    }

    /// `log p(ỹ | X) = −½ ỹᵀα − Σ log L_ii − (n/2) log 2π` (ch. 6 §1.3, ch. 8 eq. 8.3), in the
    /// model's units: of the standardised outputs `ỹ` when standardising, like scikit-learn.
    /// See [`ExactGp::log_marginal_likelihood_y_units`] for the density of the raw `y`.
    pub fn log_marginal_likelihood(&self) -> f64 {
        let fit: f64 = self
            .y
            .iter()
            .zip(&self.alpha)
            .map(|(&y, &a)| self.scaling.to_model(y) * a)
            .sum();
        lml_from_factor(self.chol(), fit)
    }

    /// Log density of the raw observations: `log p(ỹ) − n log scale` (equal to
    /// [`ExactGp::log_marginal_likelihood`] without standardisation).
    pub fn log_marginal_likelihood_y_units(&self) -> f64 {
        self.log_marginal_likelihood() - self.n() as f64 * self.scaling.scale.ln()
    }

    /// Gradient of [`ExactGp::log_marginal_likelihood`] with respect to
    /// `[kernel.log_params()…, log σ²]` (the layout of [`ExactGp::log_params`]):
    /// `½ tr((ααᵀ − K_y⁻¹) ∂K_y/∂ξ)` via [`Kernel::gram_grad_contract`], and `½ σ² tr(ααᵀ −
    /// K_y⁻¹)` for the noise (ch. 6 §1.3). Costs one inverse from `L` (O(n³)).
    pub fn lml_grad(&self) -> Vec<f64> {
        let n = self.n();
        let par = faer::get_global_parallelism();
        let mut w = Mat::zeros(n, n);
        let mut scratch = MemBuffer::new(inverse_scratch::<f64>(n, par));
        lml_grad_from_factor(
            &self.kernel,
            self.x.as_ref(),
            self.chol(),
            &self.alpha,
            self.noise_var,
            None,
            w.as_mut(),
            &mut scratch,
            par,
        )
    }

    /// `[kernel.log_params()…, log σ²]` with `σ²` in model units (`−∞` for a noise-free GP,
    /// which [`ExactGp::refit_with_log_params`] accepts as zero noise).
    pub fn log_params(&self) -> Vec<f64> {
        let mut p = self.kernel.log_params();
        p.push(self.noise_var.ln());
        p
    }

    /// Appends one observation in O(n²): the factor grows by one border row
    /// ([`crate::cholesky_append`]'s formula, with the same noise and jitter on the new
    /// diagonal), written in place into spare capacity (reallocated, with a copy, only every
    /// `n/16` appends), `β = L⁻¹ỹ` grows by one entry and `α = L⁻ᵀβ` is one triangular
    /// solve. Two passes over `L` in all. The output scaling stays frozen at its fit-time
    /// value. If the bordered matrix is not positive definite the GP is refitted from scratch
    /// with the jitter escalation; on any error the GP is left unchanged.
    pub fn append(&mut self, x: &[f64], y: f64) -> Result<()> {
        let (n, d) = (self.n(), self.dim());
        if x.len() != d {
            return Err(GpError::DimensionMismatch {
                what: "appended point x (input dimension)",
                expected: d,
                got: x.len(),
            });
        }
        check_finite_vec("x", x)?;
        check_finite_vec("y", &[y])?;
        let prior = self.kernel.diag(x);
        if self.noise_var <= NOISELESS_REL * prior {
            if let Some(i) = (0..n).find(|&i| self.row(i) == x) {
                return Err(GpError::DuplicatePoints {
                    first: i,
                    second: n,
                    noise_var: self.noise_var,
                });
            }
        }
        let k_new: Vec<f64> = (0..n).map(|i| self.kernel.eval(self.row(i), x)).collect();
        let new_x = Mat::from_fn(n + 1, d, |i, j| if i < n { self.x[(i, j)] } else { x[j] });
        let mut new_y = self.y.clone();
        new_y.push(y);
        let k_self = prior + self.noise_var + self.jitter;
        check_finite_vec("k_new", &k_new)?;
        check_finite_vec("k_self", &[k_self])?;
        let (c, pivot_sq) = crate::cholesky::border_row(self.chol(), &k_new, k_self);
        if pivot_sq > 0.0 && pivot_sq.is_finite() {
            if self.chol.nrows() < n + 1 {
                let cap = n + 1 + spare_capacity(n + 1);
                let mut grown = Mat::<f64>::zeros(cap, cap);
                grown
                    .as_mut()
                    .submatrix_mut(0, 0, n, n)
                    .copy_from(self.chol());
                self.chol = grown;
            }
            let l_nn = pivot_sq.sqrt();
            for (j, &cj) in c.iter().enumerate() {
                self.chol[(n, j)] = cj;
            }
            self.chol[(n, n)] = l_nn;
            let y_model = self.scaling.to_model(y);
            let cb: f64 = c.iter().zip(&self.beta).map(|(a, b)| a * b).sum();
            self.beta.push((y_model - cb) / l_nn);
            let mut alpha = Mat::from_fn(n + 1, 1, |i, _| self.beta[i]);
            let l = self.chol.as_ref().submatrix(0, 0, n + 1, n + 1);
            solve_upper_triangular_in_place(l.transpose(), alpha.as_mut(), Par::Seq);
            self.alpha = alpha.col_as_slice(0).to_vec();
            self.x_rows.extend_from_slice(x);
            self.x = new_x;
            self.y = new_y;
            return Ok(());
        }
        tracing::debug!(
            n,
            "bordered factor not PD; refitting with jitter escalation"
        );
        let ys: Vec<f64> = new_y.iter().map(|&v| self.scaling.to_model(v)).collect();
        let factor = factorize(
            &self.kernel,
            new_x.as_ref(),
            &ys,
            self.noise_var,
            &self.opts.jitter,
            spare_capacity(n + 1),
        )?;
        self.x_rows.extend_from_slice(x);
        self.x = new_x;
        self.y = new_y;
        self.chol = factor.chol;
        self.beta = factor.beta;
        self.alpha = factor.alpha;
        self.jitter = factor.jitter;
        Ok(())
    }

    /// Full posterior covariance of the latent `f` at the rows of `xs` (m×m, units of `y²`):
    /// `K(X*, X*) − VᵀV` with `L V = K(X, X*)`, symmetrised, diagonal clamped at 0.
    pub fn posterior_cov(&self, xs: MatRef<'_, f64>) -> Result<Mat<f64>> {
        Ok(self.posterior_mean_cov(xs)?.1)
    }

    /// Posterior mean (units of `y`) and latent covariance (as [`ExactGp::posterior_cov`]) at
    /// the rows of `xs`.
    pub fn posterior_mean_cov(&self, xs: MatRef<'_, f64>) -> Result<(Vec<f64>, Mat<f64>)> {
        self.check_points(xs)?;
        let (n, m) = (self.n(), xs.nrows());
        let par = faer::get_global_parallelism();
        let mut v = Mat::zeros(n, m);
        self.cross_parallel(xs, v.as_mut());
        let mut mean = vec![0.0; m];
        self.mean_into(v.as_ref(), &mut mean, par);
        for mu in &mut mean {
            *mu = self.scaling.mean + self.scaling.scale * *mu;
        }
        solve_lower_triangular_in_place(self.chol(), v.as_mut(), par);
        let mut cov = self.kernel.gram(xs);
        matmul(
            cov.as_mut(),
            Accum::Add,
            v.as_ref().transpose(),
            v.as_ref(),
            -1.0,
            par,
        );
        let s2 = self.scaling.scale * self.scaling.scale;
        for j in 0..m {
            for i in j + 1..m {
                let c = 0.5 * (cov[(i, j)] + cov[(j, i)]) * s2;
                cov[(i, j)] = c;
                cov[(j, i)] = c;
            }
            cov[(j, j)] = (cov[(j, j)] * s2).max(0.0);
        }
        Ok((mean, cov))
    }

    /// `n_samples` joint draws of the latent `f` at the rows of `xs` (m×d), returned as the
    /// columns of an m × n_samples matrix in the units of `y`.
    ///
    /// Factors the posterior covariance with the jitter policy of the fit (posterior
    /// covariances are often numerically singular); if that fails it falls back to a symmetric
    /// eigendecomposition with negative eigenvalues clamped to zero.
    pub fn sample_posterior<R: Rng + ?Sized>(
        &self,
        xs: MatRef<'_, f64>,
        n_samples: usize,
        rng: &mut R,
    ) -> Result<Mat<f64>> {
        let (mean, cov) = self.posterior_mean_cov(xs)?;
        let m = mean.len();
        let root = covariance_root(cov, &self.opts.jitter)?;
        let z = Mat::from_fn(m, n_samples, |_, _| rng.sample::<f64, _>(StandardNormal));
        let mut out = Mat::from_fn(m, n_samples, |i, _| mean[i]);
        matmul(
            out.as_mut(),
            Accum::Add,
            root.as_ref(),
            z.as_ref(),
            1.0,
            faer::get_global_parallelism(),
        );
        Ok(out)
    }

    /// Posterior mean and latent variance of a process `g` jointly Gaussian with the modelled
    /// `f`, given `cross(x, x_i) = Cov(g(x), f(x_i))` and `g`'s prior variance at `x`.
    ///
    /// For an additive kernel and `g = f^{(m)}` this is the component posterior of ch. 6 §1.5 /
    /// ch. 8 §1.2 (`cross` = the component kernel, the full `K_y` in the solve). Units of `y`,
    /// without the output offset (a component has none).
    pub fn predict_component(
        &self,
        x: &[f64],
        cross: impl Fn(&[f64], &[f64]) -> f64,
        prior_var: f64,
    ) -> Result<(f64, f64)> {
        self.check_point(x)?;
        let kx: Vec<f64> = (0..self.n()).map(|i| cross(x, self.row(i))).collect();
        let (mean, var) = self.latent_from_cross(&kx, prior_var);
        let s = self.scaling.scale;
        Ok((s * mean, s * s * var))
    }

    /// Like [`ExactGp::predict_component`] with `x`-gradients: `cross_grad(x, x_i, grad)`
    /// returns `Cov(g(x), f(x_i))` and writes its gradient in `x`; `dmean`/`dvar` receive
    /// `∂μ_g/∂x` and `∂v_g/∂x` (the prior variance of `g` is taken constant in `x`).
    pub fn predict_component_grad(
        &self,
        x: &[f64],
        cross_grad: impl Fn(&[f64], &[f64], &mut [f64]) -> f64,
        prior_var: f64,
        dmean: &mut [f64],
        dvar: &mut [f64],
    ) -> Result<(f64, f64)> {
        self.check_point(x)?;
        self.check_grad_bufs(dmean, dvar)?;
        let (mean, var) = self.grad_core(x, &cross_grad, prior_var, dmean, dvar);
        Ok((mean, var))
    }

    fn row(&self, i: usize) -> &[f64] {
        let d = self.dim();
        &self.x_rows[i * d..(i + 1) * d]
    }

    fn check_point(&self, x: &[f64]) -> Result<()> {
        if x.len() != self.dim() {
            return Err(GpError::DimensionMismatch {
                what: "query point x (input dimension)",
                expected: self.dim(),
                got: x.len(),
            });
        }
        check_finite_vec("x", x)
    }

    fn check_points(&self, xs: MatRef<'_, f64>) -> Result<()> {
        if xs.ncols() != self.dim() {
            return Err(GpError::DimensionMismatch {
                what: "columns of query points xs (input dimension)",
                expected: self.dim(),
                got: xs.ncols(),
            });
        }
        check_finite_mat("xs", xs)
    }

    fn check_grad_bufs(&self, dmean: &[f64], dvar: &[f64]) -> Result<()> {
        for (what, len) in [("dmean", dmean.len()), ("dvar", dvar.len())] {
            if len != self.dim() {
                return Err(GpError::DimensionMismatch {
                    what,
                    expected: self.dim(),
                    got: len,
                });
            }
        }
        Ok(())
    }

    /// Model-unit latent mean and variance from the cross-covariance vector `kx`.
    fn latent_from_cross(&self, kx: &[f64], prior_var: f64) -> (f64, f64) {
        let mean: f64 = kx.iter().zip(&self.alpha).map(|(k, a)| k * a).sum();
        let mut v = Mat::from_fn(kx.len(), 1, |i, _| kx[i]);
        solve_lower_triangular_in_place(self.chol(), v.as_mut(), Par::Seq);
        let var = prior_var - v.col_as_slice(0).iter().map(|t| t * t).sum::<f64>();
        (mean, var.max(0.0))
    }

    /// `means[j] = (K(X, X*)ᵀ α)_j` in model units for the columns of `k_cross`.
    fn mean_into(&self, k_cross: MatRef<'_, f64>, means: &mut [f64], par: Par) {
        let (n, b) = (k_cross.nrows(), k_cross.ncols());
        matmul(
            MatMut::from_column_major_slice_mut(means, b, 1),
            Accum::Replace,
            k_cross.transpose(),
            MatRef::from_column_major_slice(&self.alpha, n, 1),
            1.0,
            par,
        );
    }

    /// Mean/variance and their `x`-gradients in y units (ch. 6 §1.2): with `J = ∂k(x)/∂x`,
    /// `∂μ = Jᵀα` and `∂v = −2 Jᵀ K_y⁻¹ k(x)`.
    fn grad_core(
        &self,
        x: &[f64],
        cross_grad: &CrossGrad<'_>,
        prior_var: f64,
        dmean: &mut [f64],
        dvar: &mut [f64],
    ) -> (f64, f64) {
        let (n, d) = (self.n(), self.dim());
        let mut jac = vec![0.0; n * d];
        let mut kx = Mat::<f64>::zeros(n, 1);
        for i in 0..n {
            kx[(i, 0)] = cross_grad(x, self.row(i), &mut jac[i * d..(i + 1) * d]);
        }
        let kx_slice = kx.col_as_slice(0);
        let mean: f64 = kx_slice.iter().zip(&self.alpha).map(|(k, a)| k * a).sum();
        solve_lower_triangular_in_place(self.chol(), kx.as_mut(), Par::Seq);
        let var = prior_var - kx.col_as_slice(0).iter().map(|t| t * t).sum::<f64>();
        // w = K_y⁻¹ k(x) = L⁻ᵀ (L⁻¹ k(x))
        solve_upper_triangular_in_place(self.chol().transpose(), kx.as_mut(), Par::Seq);
        let w = kx.col_as_slice(0);
        let s = self.scaling.scale;
        dmean.fill(0.0);
        dvar.fill(0.0);
        for i in 0..n {
            let ji = &jac[i * d..(i + 1) * d];
            let (a, wi) = (self.alpha[i] * s, -2.0 * w[i] * s * s);
            for j in 0..d {
                dmean[j] += a * ji[j];
                dvar[j] += wi * ji[j];
            }
        }
        (s * mean, s * s * var.max(0.0))
    }
}

impl<K: Kernel + Clone> ExactGp<K> {
    /// A GP on the same data (and output scaling) with hyperparameters
    /// `[kernel log-params…, log σ²]` (the layout of [`ExactGp::log_params`]).
    pub fn refit_with_log_params(&self, log_params: &[f64]) -> Result<Self> {
        let (kernel, noise_var) = split_log_params(&self.kernel, log_params)?;
        Self::fit_validated(
            kernel,
            self.x.clone(),
            self.y.clone(),
            noise_var,
            self.opts,
            self.scaling,
        )
    }

    /// The serialisable state (data, kernel, noise, options, scaling).
    pub fn state(&self) -> ExactGpState<K> {
        ExactGpState {
            kernel: self.kernel.clone(),
            x: (0..self.n()).map(|i| self.row(i).to_vec()).collect(),
            y: self.y.clone(),
            noise_var: self.noise_var,
            opts: self.opts,
            scaling: self.scaling,
        }
    }
}

impl<K: Kernel> Surrogate for ExactGp<K> {
    fn dim(&self) -> usize {
        self.x.ncols()
    }

    fn noise_var(&self) -> f64 {
        ExactGp::noise_var(self)
    }

    fn predict(&self, x: &[f64]) -> Result<(f64, f64)> {
        self.check_point(x)?;
        let kx: Vec<f64> = (0..self.n())
            .map(|i| self.kernel.eval(self.row(i), x))
            .collect();
        let (mean, var) = self.latent_from_cross(&kx, self.kernel.diag(x));
        let s = self.scaling.scale;
        Ok((self.scaling.mean + s * mean, s * s * var))
    }

    fn predict_grad(&self, x: &[f64], dmean: &mut [f64], dvar: &mut [f64]) -> Result<(f64, f64)> {
        self.check_point(x)?;
        self.check_grad_bufs(dmean, dvar)?;
        let kernel = &self.kernel;
        let (mean, var) = self.grad_core(
            x,
            &|a, b, g| kernel.eval_grad_a(a, b, g),
            kernel.diag(x),
            dmean,
            dvar,
        );
        Ok((self.scaling.mean + mean, var))
    }

    /// One blocked triangular solve `L V = K(X, X*)` per chunk of [`PREDICT_CHUNK`]
    /// candidates (the cross-covariance block filled in parallel, the means by one matvec),
    /// then `v_f = k** − colsum(V²)` clamped at 0.
    fn predict_many(&self, xs: MatRef<'_, f64>) -> Result<(Vec<f64>, Vec<f64>)> {
        self.check_points(xs)?;
        let (n, m, d) = (self.n(), xs.nrows(), self.dim());
        let mut means = vec![0.0; m];
        let mut vars = vec![0.0; m];
        if m == 0 {
            return Ok((means, vars));
        }
        let par = faer::get_global_parallelism();
        let chunk = PREDICT_CHUNK.min(m);
        let mut work = Mat::<f64>::zeros(n, chunk);
        let (offset, s) = (self.scaling.mean, self.scaling.scale);
        let mut start = 0;
        while start < m {
            let b = chunk.min(m - start);
            let xc = xs.subrows(start, b);
            let mut kc = work.as_mut().subcols_mut(0, b);
            self.cross_parallel(xc, kc.rb_mut());
            self.mean_into(kc.rb(), &mut means[start..start + b], par);
            solve_lower_triangular_in_place(self.chol(), kc.rb_mut(), par);
            let rows = rows_of(xc);
            let kc = kc.rb();
            vars[start..start + b]
                .par_iter_mut()
                .enumerate()
                .for_each(|(j, var)| {
                    let prior = self.kernel.diag(&rows[j * d..(j + 1) * d]);
                    *var = s * s * (prior - kc.col(j).squared_norm_l2()).max(0.0);
                });
            start += b;
        }
        for mu in &mut means {
            *mu = offset + s * *mu;
        }
        Ok((means, vars))
    }
}

impl<K: Kernel> ExactGp<K> {
    /// `out = K(X, xc)`, in parallel over fixed-size column blocks.
    fn cross_parallel(&self, xc: MatRef<'_, f64>, out: MatMut<'_, f64>) {
        let x = self.x.as_ref();
        let kernel = &self.kernel;
        out.par_col_chunks_mut(CROSS_TASK_COLS)
            .enumerate()
            .for_each(|(t, block)| {
                let cols = block.ncols();
                kernel.cross(x, xc.subrows(t * CROSS_TASK_COLS, cols), block);
            });
    }
}

/// Log marginal likelihood and its gradient at `log_params = [kernel log-params…, log σ²]`
/// (σ² in model units; `−∞` means zero noise) for data `(x, y)`, without building an
/// [`ExactGp`] (the ML-II inner loop): one Gram, one Cholesky, one inverse. Standardises `y`
/// from its own statistics when `opts.standardize`. Same validation and errors as
/// [`ExactGp::fit`], plus [`GpError::DimensionMismatch`] for a wrong-length `log_params`.
pub fn lml_and_grad_at<K: Kernel + Clone>(
    kernel: &K,
    x: MatRef<'_, f64>,
    y: &[f64],
    log_params: &[f64],
    opts: FitOptions,
) -> Result<(f64, Vec<f64>)> {
    let (kernel, noise_var) = split_log_params(kernel, log_params)?;
    validate_data(&kernel, x, y, noise_var)?;
    opts.jitter.validate()?;
    let scaling = if opts.standardize {
        OutputScaling::from_data(y)
    } else {
        OutputScaling::IDENTITY
    };
    let ys: Vec<f64> = y.iter().map(|&v| scaling.to_model(v)).collect();
    let mut ws = LmlWorkspace::new(x.nrows(), faer::get_global_parallelism());
    lml_and_grad_in(&kernel, noise_var, x, &ys, &opts.jitter, &mut ws)
}

/// The n×n buffers of one lml+gradient evaluation (Gram/factor, `W`, the inverse's scratch),
/// reused across the evaluations of an ML-II run so that an evaluation allocates no n×n
/// matrix.
pub(crate) struct LmlWorkspace {
    gram: Mat<f64>,
    /// `K_y⁻¹ ỹ` of the factor in `gram` (set by [`lml_in`]).
    alpha: Vec<f64>,
    w: Mat<f64>,
    /// A copy of `K(X, X)` (lower triangle) from the last [`lml_in`], kept only for kernels
    /// whose gradient contraction reads it ([`Kernel::contract_uses_gram`]); 0×0 otherwise.
    kernel_gram: Mat<f64>,
    scratch: MemBuffer,
    par: Par,
}

impl LmlWorkspace {
    /// Buffers for `n` points; faer kernels inside an evaluation run with `par` (ML-II runs
    /// its starts in parallel and passes `Par::Seq`).
    pub(crate) fn new(n: usize, par: Par) -> Self {
        Self {
            gram: Mat::zeros(n, n),
            alpha: vec![0.0; n],
            w: Mat::zeros(n, n),
            kernel_gram: Mat::zeros(0, 0),
            scratch: MemBuffer::new(inverse_scratch::<f64>(n, par)),
            par,
        }
    }
}

/// `log p(ỹ | X)` and its gradient for an already split kernel/noise and model-unit outputs
/// `ys`, in the buffers of `ws` (the body of [`lml_and_grad_at`]; validates like it).
pub(crate) fn lml_and_grad_in<K: Kernel>(
    kernel: &K,
    noise_var: f64,
    x: MatRef<'_, f64>,
    ys: &[f64],
    policy: &JitterPolicy,
    ws: &mut LmlWorkspace,
) -> Result<(f64, Vec<f64>)> {
    let lml = lml_in(kernel, noise_var, x, ys, policy, ws)?;
    Ok((lml, lml_grad_in(kernel, noise_var, x, ws)))
}

/// `log p(ỹ | X)` alone (ch. 6 §1.3: the Cholesky factor, `α` and `log|K_y|`), validated like
/// [`lml_and_grad_at`]; the factor and `α` stay in `ws` for [`lml_grad_in`].
pub(crate) fn lml_in<K: Kernel>(
    kernel: &K,
    noise_var: f64,
    x: MatRef<'_, f64>,
    ys: &[f64],
    policy: &JitterPolicy,
    ws: &mut LmlWorkspace,
) -> Result<f64> {
    validate_data(kernel, x, ys, noise_var)?;
    policy.validate()?;
    let n = x.nrows();
    if ws.gram.nrows() != n {
        *ws = LmlWorkspace::new(n, ws.par);
    }
    let keep = if kernel.contract_uses_gram() {
        if ws.kernel_gram.nrows() != n {
            ws.kernel_gram = Mat::zeros(n, n);
        }
        Some(ws.kernel_gram.as_mut())
    } else {
        None
    };
    factorize_into(kernel, x, noise_var, policy, ws.gram.as_mut(), keep)?;
    let chol = ws.gram.as_ref();
    let (_, alpha) = cho_solve(chol, ys);
    let fit: f64 = ys.iter().zip(&alpha).map(|(y, a)| y * a).sum();
    ws.alpha = alpha;
    Ok(lml_from_factor(chol, fit))
}

/// The gradient of `log p(ỹ | X)` in the log-parameters at the `(kernel, noise_var)` of the
/// last successful [`lml_in`] on `ws` (its factor and `α`; the caller keeps them paired).
pub(crate) fn lml_grad_in<K: Kernel>(
    kernel: &K,
    noise_var: f64,
    x: MatRef<'_, f64>,
    ws: &mut LmlWorkspace,
) -> Vec<f64> {
    let kernel_gram = (ws.kernel_gram.nrows() == x.nrows()).then(|| ws.kernel_gram.as_ref());
    lml_grad_from_factor(
        kernel,
        x,
        ws.gram.as_ref(),
        &ws.alpha,
        noise_var,
        kernel_gram,
        ws.w.as_mut(),
        &mut ws.scratch,
        ws.par,
    )
}

/// A copy of `kernel` with the leading log-parameters set, and the noise variance from the last.
pub(crate) fn split_log_params<K: Kernel + Clone>(
    kernel: &K,
    log_params: &[f64],
) -> Result<(K, f64)> {
    let np = kernel.n_params();
    if log_params.len() != np + 1 {
        return Err(GpError::DimensionMismatch {
            what: "log_params ([kernel log-params…, log noise_var])",
            expected: np + 1,
            got: log_params.len(),
        });
    }
    let mut k = kernel.clone();
    k.set_log_params(&log_params[..np])?;
    let log_noise = log_params[np];
    let noise_var = log_noise.exp();
    if log_noise.is_nan() || !noise_var.is_finite() {
        return Err(GpError::InvalidHyperparameter {
            name: "log_noise_var".into(),
            value: log_noise,
            reason: "log noise variance must be finite (or −∞ for zero noise)",
        });
    }
    Ok((k, noise_var))
}

/// Checks sizes, finiteness, the noise variance and the kernel's log-parameters.
fn validate_data<K: Kernel>(
    kernel: &K,
    x: MatRef<'_, f64>,
    y: &[f64],
    noise_var: f64,
) -> Result<()> {
    if y.len() != x.nrows() {
        return Err(GpError::DimensionMismatch {
            what: "y (one observation per row of X)",
            expected: x.nrows(),
            got: y.len(),
        });
    }
    if x.nrows() == 0 {
        return Err(GpError::NoData);
    }
    if x.ncols() != kernel.dim() {
        return Err(GpError::DimensionMismatch {
            what: "columns of X (kernel input dimension)",
            expected: kernel.dim(),
            got: x.ncols(),
        });
    }
    check_finite_mat("X", x)?;
    check_finite_vec("y", y)?;
    if !(noise_var.is_finite() && noise_var >= 0.0) {
        return Err(GpError::InvalidHyperparameter {
            name: "noise_var".into(),
            value: noise_var,
            reason: "noise variance must be finite and non-negative",
        });
    }
    for (name, p) in kernel.param_names().into_iter().zip(kernel.log_params()) {
        if !p.is_finite() {
            return Err(GpError::InvalidHyperparameter {
                name,
                value: p,
                reason: "kernel log-parameter must be finite",
            });
        }
    }
    Ok(())
}

/// Gram + noise, duplicate check, jittered Cholesky, `β` and `α` (inputs already validated).
/// The factor is the leading n×n block of a zero-initialised `(n + spare)²` buffer.
fn factorize<K: Kernel>(
    kernel: &K,
    x: MatRef<'_, f64>,
    ys: &[f64],
    noise_var: f64,
    policy: &JitterPolicy,
    spare: usize,
) -> Result<Factor> {
    let n = x.nrows();
    let mut buf = Mat::zeros(n + spare, n + spare);
    let gram = buf.as_mut().submatrix_mut(0, 0, n, n);
    let jitter = factorize_into(kernel, x, noise_var, policy, gram, None)?;
    let (beta, alpha) = cho_solve(buf.as_ref().submatrix(0, 0, n, n), ys);
    Ok(Factor {
        chol: buf,
        beta,
        alpha,
        jitter,
    })
}

/// Gram + noise into `gram` (n×n), the duplicate check, and the jittered Cholesky in place;
/// returns the jitter. With `keep`, the lower triangle of the noise-free `K(X, X)` is also
/// copied there (for [`Kernel::gram_grad_contract_given_gram`]).
fn factorize_into<K: Kernel>(
    kernel: &K,
    x: MatRef<'_, f64>,
    noise_var: f64,
    policy: &JitterPolicy,
    mut gram: MatMut<'_, f64>,
    keep: Option<MatMut<'_, f64>>,
) -> Result<f64> {
    let n = x.nrows();
    fill_gram_lower(kernel, x, gram.rb_mut());
    if let Some(mut keep) = keep {
        for j in 0..n {
            keep.rb_mut()
                .col_mut(j)
                .subrows_mut(j, n - j)
                .copy_from(gram.rb().col(j).subrows(j, n - j));
        }
    }
    let mean_prior_var = (0..n).map(|i| gram[(i, i)]).sum::<f64>() / n as f64;
    if noise_var <= NOISELESS_REL * mean_prior_var {
        if let Some((first, second)) = find_duplicate_rows(x) {
            return Err(GpError::DuplicatePoints {
                first,
                second,
                noise_var,
            });
        }
    }
    add_diag(gram.rb_mut(), noise_var);
    factor_in_place_with_jitter(
        gram,
        policy,
        "Gram matrix K(X, X) + noise_var·I",
        |mut dst| {
            fill_gram_lower(kernel, x, dst.rb_mut());
            add_diag(dst, noise_var);
        },
    )
}

/// Fills (at least) the lower triangle of `out` with `K(X, X)`: [`Kernel::cross`] on the
/// lower trapezoid of each fixed-size column block, blocks in parallel (the kernel's fast
/// cross-covariance, e.g. SE-ARD's GEMM, at half the work of a full `cross(X, X)`; results do
/// not depend on the thread count). The strict upper triangle is left as the caller had it,
/// apart from entries inside the diagonal blocks.
fn fill_gram_lower<K: Kernel>(kernel: &K, x: MatRef<'_, f64>, out: MatMut<'_, f64>) {
    let n = x.nrows();
    out.par_col_chunks_mut(CROSS_TASK_COLS)
        .enumerate()
        .for_each(|(t, block)| {
            let (c0, b) = (t * CROSS_TASK_COLS, block.ncols());
            kernel.cross(
                x.subrows(c0, n - c0),
                x.subrows(c0, b),
                block.subrows_mut(c0, n - c0),
            );
        });
}

fn add_diag(mut a: MatMut<'_, f64>, v: f64) {
    for i in 0..a.nrows() {
        a[(i, i)] += v;
    }
}

/// `(L⁻¹b, K_y⁻¹ b)` from the lower factor by two triangular solves.
fn cho_solve(chol: MatRef<'_, f64>, b: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut v = Mat::from_fn(b.len(), 1, |i, _| b[i]);
    solve_lower_triangular_in_place(chol, v.as_mut(), Par::Seq);
    let half = v.col_as_slice(0).to_vec();
    solve_upper_triangular_in_place(chol.transpose(), v.as_mut(), Par::Seq);
    (half, v.col_as_slice(0).to_vec())
}

/// `−½ fit − Σ log L_ii − (n/2) log 2π` with `fit = ỹᵀα`.
fn lml_from_factor(chol: MatRef<'_, f64>, fit: f64) -> f64 {
    let n = chol.nrows();
    let half_logdet: f64 = (0..n).map(|i| chol[(i, i)].ln()).sum();
    -0.5 * fit - half_logdet - 0.5 * n as f64 * LN_2PI
}

/// `½ gram_grad_contract(X, W)` and `½ σ² tr W` with `W = ααᵀ − K_y⁻¹` (ch. 6 §1.3), `W`
/// formed once in the caller's n×n buffer `w`: faer's inverse from `L` writes the lower
/// triangle of `K_y⁻¹`, one pass turns it into `W`, and a tiled pass mirrors it to the upper
/// triangle.
#[allow(clippy::too_many_arguments)]
fn lml_grad_from_factor<K: Kernel>(
    kernel: &K,
    x: MatRef<'_, f64>,
    chol: MatRef<'_, f64>,
    alpha: &[f64],
    noise_var: f64,
    kernel_gram: Option<MatRef<'_, f64>>,
    mut w: MatMut<'_, f64>,
    scratch: &mut MemBuffer,
    par: Par,
) -> Vec<f64> {
    let n = chol.nrows();
    // Writes the lower triangle of K_y⁻¹.
    inverse(w.rb_mut(), chol, par, MemStack::new(scratch));
    let mut trace = 0.0;
    for j in 0..n {
        let aj = alpha[j];
        let col = &mut w
            .rb_mut()
            .col_mut(j)
            .try_as_col_major_mut()
            .expect("contiguous")
            .as_slice_mut()[j..];
        for (c, &ai) in col.iter_mut().zip(&alpha[j..]) {
            *c = ai * aj - *c;
        }
        trace += col[0];
    }
    let given_gram = kernel_gram.and_then(|g| kernel.gram_grad_contract_given_gram(x, w.rb(), g));
    let mut grad = given_gram.unwrap_or_else(|| {
        mirror_lower_to_upper(w.rb_mut());
        kernel.gram_grad_contract(x, w.rb())
    });
    for g in &mut grad {
        *g *= 0.5;
    }
    grad.push(0.5 * noise_var * trace);
    grad
}

/// Copies the strict lower triangle of the square `a` onto its upper triangle, in 32×32
/// tiles so that the strided writes stay in cache.
fn mirror_lower_to_upper(mut a: MatMut<'_, f64>) {
    const TILE: usize = 32;
    let n = a.nrows();
    for j0 in (0..n).step_by(TILE) {
        let j1 = (j0 + TILE).min(n);
        for i0 in (j0..n).step_by(TILE) {
            let i1 = (i0 + TILE).min(n);
            for j in j0..j1 {
                for i in i0.max(j + 1)..i1 {
                    a[(j, i)] = a[(i, j)];
                }
            }
        }
    }
}

/// First pair `(i, j)`, `i < j`, of identical rows (−0.0 equals 0.0), by a lexicographic sort.
fn find_duplicate_rows(x: MatRef<'_, f64>) -> Option<(usize, usize)> {
    let (n, d) = (x.nrows(), x.ncols());
    let rows = rows_of(x);
    let row = |i: usize| &rows[i * d..(i + 1) * d];
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| {
        row(a)
            .iter()
            .zip(row(b))
            .map(|(u, v)| u.partial_cmp(v).unwrap_or(std::cmp::Ordering::Equal))
            .find(|o| o.is_ne())
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    order
        .windows(2)
        .filter(|w| row(w[0]) == row(w[1]))
        .map(|w| (w[0].min(w[1]), w[0].max(w[1])))
        .min()
}

/// A matrix `R` with `R Rᵀ ≈ cov`: jittered Cholesky, else a clamped eigendecomposition.
fn covariance_root(cov: Mat<f64>, policy: &JitterPolicy) -> Result<Mat<f64>> {
    let mut work = cov.clone();
    match factor_in_place_with_jitter(work.as_mut(), policy, "posterior covariance", |mut dst| {
        dst.copy_from(cov.as_ref())
    }) {
        Ok(_) => Ok(work),
        Err(GpError::NotPositiveDefinite { .. }) => {
            let eig = cov
                .self_adjoint_eigen(Side::Lower)
                .map_err(|e| GpError::Numerical {
                    what: "posterior covariance eigendecomposition",
                    reason: format!("{e:?}"),
                })?;
            let (u, s) = (eig.U(), eig.S());
            let m = cov.nrows();
            Ok(Mat::from_fn(m, m, |i, j| {
                u[(i, j)] * s.column_vector()[j].max(0.0).sqrt()
            }))
        }
        Err(e) => Err(e),
    }
}
