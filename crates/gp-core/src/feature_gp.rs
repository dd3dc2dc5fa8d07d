//! Bayesian linear regression over an arbitrary feature map: the "feature GP" of thesis ch. 8
//! §1.3.
//!
//! If `k(x, x') = φ(x)ᵀφ(x')` with `φ: R^d → R^D`, the GP with kernel `k` is the linear model
//! `y = wᵀφ(x) + ε`, `w ~ N(0, I_D)`, `ε ~ N(0, σ²)`. Its posterior costs `O(n D² + D³)` instead
//! of `O(n³)`, which is what random Fourier features (ch. 6 §1.6) and the tile features of EBO
//! (ch. 8 §3.3) buy. Everything here uses the \[C\] form of ch. 8 §1.3:
//! `A = ΦᵀΦ + σ²I`, `b = Φᵀy`, `θ = A⁻¹b`, so that the weight posterior is `N(θ, σ² A⁻¹)`.

use crate::error::{check_finite_mat, check_finite_vec, GpError, Result};
use crate::surrogate::Surrogate;
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Accum, Mat, MatMut, MatRef, Side};
use rand::Rng;
use rand_distr::StandardNormal;
use std::f64::consts::PI;
use std::sync::Arc;

/// Rows of a batch processed together by the batched predictors (bounds the `D × rows`
/// scratch matrix).
const PREDICT_CHUNK: usize = 2048;

/// A deterministic map `φ: R^d → R^D` from inputs to features, with its Jacobian.
///
/// Callers pass slices of the documented lengths (`x`: [`FeatureMap::dim`], `phi`:
/// [`FeatureMap::n_features`], `jac`: `D·d`); the models built on top ([`FeatureGp`],
/// `RffSample`) validate user input before calling in.
pub trait FeatureMap: Send + Sync {
    /// Input dimension `d`.
    fn dim(&self) -> usize;

    /// Number of features `D`.
    fn n_features(&self) -> usize;

    /// Writes `φ(x)` into `phi` (length `D`).
    fn features(&self, x: &[f64], phi: &mut [f64]);

    /// Writes `φ(x)` into `phi` and the Jacobian `∂φ_i/∂x_j` into `jac`, row-major `D × d`
    /// (entry `(i, j)` at `jac[i·d + j]`).
    fn features_jacobian(&self, x: &[f64], phi: &mut [f64], jac: &mut [f64]);

    /// The feature matrix `Φ` (n×D) of the rows of `x` (n×d): row `i` is `φ(x_i)ᵀ`.
    ///
    /// The default loops over rows; maps with a matrix-multiply form override it.
    fn feature_matrix(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let (n, d, nf) = (x.nrows(), x.ncols(), self.n_features());
        let mut out = Mat::zeros(n, nf);
        let mut xi = vec![0.0; d];
        let mut phi = vec![0.0; nf];
        for i in 0..n {
            for (j, v) in xi.iter_mut().enumerate() {
                *v = x[(i, j)];
            }
            self.features(&xi, &mut phi);
            for (k, &p) in phi.iter().enumerate() {
                out[(i, k)] = p;
            }
        }
        out
    }
}

macro_rules! forward_feature_map {
    ($($ptr:ty),*) => {$(
        impl<F: FeatureMap + ?Sized> FeatureMap for $ptr {
            fn dim(&self) -> usize {
                (**self).dim()
            }
            fn n_features(&self) -> usize {
                (**self).n_features()
            }
            fn features(&self, x: &[f64], phi: &mut [f64]) {
                (**self).features(x, phi)
            }
            fn features_jacobian(&self, x: &[f64], phi: &mut [f64], jac: &mut [f64]) {
                (**self).features_jacobian(x, phi, jac)
            }
            fn feature_matrix(&self, x: MatRef<'_, f64>) -> Mat<f64> {
                (**self).feature_matrix(x)
            }
        }
    )*};
}
forward_feature_map!(&F, Box<F>, Arc<F>);

/// Validates the data handed to a feature-space posterior: `n ≥ 1`, `D ≥ 1`, the columns of
/// `x` match the map, `y` has one entry per row, everything is finite and `σ² > 0` (the
/// feature posterior divides by `σ²`).
pub(crate) fn validate_feature_data(
    dim: usize,
    n_features: usize,
    x: MatRef<'_, f64>,
    y: &[f64],
    noise_var: f64,
) -> Result<()> {
    if n_features == 0 {
        return Err(GpError::InvalidArgument {
            what: "n_features",
            reason: "a feature map needs at least one feature (D = 0)".into(),
        });
    }
    if x.nrows() == 0 {
        return Err(GpError::NoData);
    }
    if x.ncols() != dim {
        return Err(GpError::DimensionMismatch {
            what: "columns of X vs the feature map's input dimension",
            expected: dim,
            got: x.ncols(),
        });
    }
    if y.len() != x.nrows() {
        return Err(GpError::DimensionMismatch {
            what: "length of y vs rows of X",
            expected: x.nrows(),
            got: y.len(),
        });
    }
    check_finite_mat("X", x)?;
    check_finite_vec("y", y)?;
    check_noise_var(noise_var)
}

/// `σ²` must be positive and finite for a feature-space posterior.
pub(crate) fn check_noise_var(noise_var: f64) -> Result<()> {
    if noise_var.is_finite() && noise_var > 0.0 {
        Ok(())
    } else {
        Err(GpError::InvalidHyperparameter {
            name: "noise_var".into(),
            value: noise_var,
            reason: "must be positive and finite for a feature-space (BLR) posterior",
        })
    }
}

/// Checks one query point: length `dim` and finite entries.
pub(crate) fn check_point(what: &'static str, x: &[f64], dim: usize) -> Result<()> {
    if x.len() != dim {
        return Err(GpError::DimensionMismatch {
            what,
            expected: dim,
            got: x.len(),
        });
    }
    check_finite_vec(what, x)
}

/// Checks a batch of query points (rows of `xs`).
pub(crate) fn check_points(xs: MatRef<'_, f64>, dim: usize) -> Result<()> {
    if xs.ncols() != dim {
        return Err(GpError::DimensionMismatch {
            what: "columns of the query matrix",
            expected: dim,
            got: xs.ncols(),
        });
    }
    check_finite_mat("query points", xs)
}

/// Lower Cholesky factor of a symmetric positive-definite matrix, naming the failing pivot.
pub(crate) fn cholesky_lower(a: &Mat<f64>) -> Result<Mat<f64>> {
    match a.llt(Side::Lower) {
        Ok(llt) => Ok(llt.L().to_owned()),
        Err(faer::linalg::cholesky::llt::factor::LltError::NonPositivePivot { index }) => {
            Err(GpError::NotPositiveDefinite {
                n: a.nrows(),
                pivot: index,
                retries: 0,
                last_jitter: 0.0,
            })
        }
    }
}

/// Solves `L Lᵀ z = v` in place for a lower Cholesky factor `l` and one right-hand side.
pub(crate) fn chol_solve_vec(l: MatRef<'_, f64>, v: &mut [f64]) {
    let n = v.len();
    let par = faer::get_global_parallelism();
    let mut col = MatMut::from_column_major_slice_mut(v, n, 1);
    solve_lower_triangular_in_place(l, col.as_mut(), par);
    solve_upper_triangular_in_place(l.transpose(), col.as_mut(), par);
}

/// `θᵀ φ` and friends.
#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(p, q)| p * q).sum()
}

/// Bayesian linear regression `y = wᵀφ(x) + ε`, `w ~ N(0, I)`, `ε ~ N(0, σ²)`: the feature GP
/// of thesis ch. 8 §1.3 in its \[C\] form.
///
/// With `Φ` (n×D), `A = ΦᵀΦ + σ²I`, `b = Φᵀy`, `θ = A⁻¹b`:
/// posterior mean `μ(x) = φ(x)ᵀθ`, latent variance `v_f(x) = σ² φ(x)ᵀA⁻¹φ(x)`, weight posterior
/// `N(θ, σ²A⁻¹)`, and
/// `log p(y) = ½[bᵀθ/σ² − log|A| − yᵀy/σ² − n log 2π − (n − D) log σ²]`. These equal the exact-GP
/// formulas (ch. 8 §1.1) with `K = ΦΦᵀ`.
#[derive(Debug, Clone)]
pub struct FeatureGp<F: FeatureMap> {
    features: F,
    x: Mat<f64>,
    y: Vec<f64>,
    noise_var: f64,
    /// Lower Cholesky factor of `A = ΦᵀΦ + σ²I` (D×D).
    chol_a: Mat<f64>,
    /// `θ = A⁻¹Φᵀy`, the posterior mean of the weights.
    theta: Vec<f64>,
    lml: f64,
}

impl<F: FeatureMap> FeatureGp<F> {
    /// Fits the posterior on the rows of `x` (n×d) and targets `y` with noise variance
    /// `noise_var > 0`.
    ///
    /// Fails on `n = 0` ([`GpError::NoData`]), `D = 0`, mismatched sizes, non-finite data or
    /// features, non-positive noise, or a Cholesky failure of `A` (only possible through
    /// round-off when `σ²` is tiny next to `ΦᵀΦ`).
    pub fn fit(features: F, x: MatRef<'_, f64>, y: &[f64], noise_var: f64) -> Result<Self> {
        validate_feature_data(features.dim(), features.n_features(), x, y, noise_var)?;
        let n = x.nrows();
        let nf = features.n_features();
        let phi = features.feature_matrix(x);
        check_finite_mat("features", phi.as_ref())?;

        // A = ΦᵀΦ + σ²I, b = Φᵀy.
        let mut a = Mat::<f64>::zeros(nf, nf);
        let par = faer::get_global_parallelism();
        matmul(
            a.as_mut(),
            Accum::Replace,
            phi.transpose(),
            phi.as_ref(),
            1.0,
            par,
        );
        for i in 0..nf {
            a[(i, i)] += noise_var;
        }
        let y_col = MatRef::from_column_major_slice(y, n, 1);
        let mut b = Mat::<f64>::zeros(nf, 1);
        matmul(b.as_mut(), Accum::Replace, phi.transpose(), y_col, 1.0, par);
        let mut theta: Vec<f64> = (0..nf).map(|i| b[(i, 0)]).collect();
        let chol_a = cholesky_lower(&a)?;
        chol_solve_vec(chol_a.as_ref(), &mut theta);

        // yᵀy − bᵀθ = ‖y − Φθ‖² + σ²‖θ‖² (both terms ≥ 0): the same quantity as in the [C]
        // formula, computed without the cancellation of two large numbers when σ² is small.
        let theta_col = MatRef::from_column_major_slice(&theta, nf, 1);
        let mut fitted = Mat::<f64>::zeros(n, 1);
        matmul(
            fitted.as_mut(),
            Accum::Replace,
            phi.as_ref(),
            theta_col,
            1.0,
            par,
        );
        let resid_sq: f64 = (0..n).map(|i| (y[i] - fitted[(i, 0)]).powi(2)).sum();
        let quad = resid_sq + noise_var * dot(&theta, &theta);
        let log_det_a: f64 = 2.0 * (0..nf).map(|i| chol_a[(i, i)].ln()).sum::<f64>();
        let lml = -0.5
            * (quad / noise_var
                + log_det_a
                + n as f64 * (2.0 * PI).ln()
                + (n as f64 - nf as f64) * noise_var.ln());

        Ok(Self {
            features,
            x: x.to_owned(),
            y: y.to_vec(),
            noise_var,
            chol_a,
            theta,
            lml,
        })
    }

    /// The feature map.
    pub fn features(&self) -> &F {
        &self.features
    }

    /// Training inputs (n×d).
    pub fn x(&self) -> MatRef<'_, f64> {
        self.x.as_ref()
    }

    /// Training targets.
    pub fn y(&self) -> &[f64] {
        &self.y
    }

    /// Number of observations `n`.
    pub fn n(&self) -> usize {
        self.y.len()
    }

    /// Number of features `D`.
    pub fn n_features(&self) -> usize {
        self.theta.len()
    }

    /// Lower Cholesky factor `L` of `A = ΦᵀΦ + σ²I`.
    pub fn chol_a(&self) -> MatRef<'_, f64> {
        self.chol_a.as_ref()
    }

    /// Log marginal likelihood `log p(y | X)` (ch. 8 §1.3, \[C\] form).
    pub fn log_marginal_likelihood(&self) -> f64 {
        self.lml
    }

    /// Posterior mean of the weights, `θ = A⁻¹Φᵀy`.
    pub fn weight_mean(&self) -> &[f64] {
        &self.theta
    }

    /// Posterior covariance of the weights, `σ²A⁻¹ = (ΦᵀΦ/σ² + I)⁻¹` (D×D, dense).
    pub fn weight_cov(&self) -> Mat<f64> {
        let nf = self.n_features();
        let par = faer::get_global_parallelism();
        let mut inv = Mat::<f64>::identity(nf, nf);
        solve_lower_triangular_in_place(self.chol_a.as_ref(), inv.as_mut(), par);
        solve_upper_triangular_in_place(self.chol_a.transpose(), inv.as_mut(), par);
        Mat::from_fn(nf, nf, |i, j| {
            self.noise_var * 0.5 * (inv[(i, j)] + inv[(j, i)])
        })
    }

    /// One draw `w = θ + σ L⁻ᵀ e`, `e ~ N(0, I)`, from the weight posterior `N(θ, σ²A⁻¹)`.
    pub fn sample_weights<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f64> {
        let nf = self.n_features();
        let mut e: Vec<f64> = (0..nf).map(|_| rng.sample(StandardNormal)).collect();
        let mut col = MatMut::from_column_major_slice_mut(&mut e, nf, 1);
        solve_upper_triangular_in_place(
            self.chol_a.transpose(),
            col.as_mut(),
            faer::get_global_parallelism(),
        );
        let sigma = self.noise_var.sqrt();
        e.iter()
            .zip(&self.theta)
            .map(|(z, t)| t + sigma * z)
            .collect()
    }
}

impl<F: FeatureMap> Surrogate for FeatureGp<F> {
    fn dim(&self) -> usize {
        self.features.dim()
    }

    fn noise_var(&self) -> f64 {
        self.noise_var
    }

    /// `μ = φᵀθ`, `v_f = σ²‖L⁻¹φ‖²`.
    fn predict(&self, x: &[f64]) -> Result<(f64, f64)> {
        check_point("x", x, self.dim())?;
        let mut phi = vec![0.0; self.n_features()];
        self.features.features(x, &mut phi);
        let mean = dot(&phi, &self.theta);
        let nf = phi.len();
        let mut col = MatMut::from_column_major_slice_mut(&mut phi, nf, 1);
        solve_lower_triangular_in_place(
            self.chol_a.as_ref(),
            col.as_mut(),
            faer::get_global_parallelism(),
        );
        let var = self.noise_var * dot(&phi, &phi);
        Ok((mean, var))
    }

    /// `∂μ = Jᵀθ`, `∂v_f = 2σ² Jᵀ A⁻¹ φ` with `J = ∂φ/∂x` (D×d).
    fn predict_grad(&self, x: &[f64], dmean: &mut [f64], dvar: &mut [f64]) -> Result<(f64, f64)> {
        let d = self.dim();
        check_point("x", x, d)?;
        check_point_len("dmean", dmean.len(), d)?;
        check_point_len("dvar", dvar.len(), d)?;
        let nf = self.n_features();
        let mut phi = vec![0.0; nf];
        let mut jac = vec![0.0; nf * d];
        self.features.features_jacobian(x, &mut phi, &mut jac);
        let mean = dot(&phi, &self.theta);
        // u = L⁻¹φ gives the variance; s = L⁻ᵀu = A⁻¹φ gives its gradient.
        let par = faer::get_global_parallelism();
        let mut col = MatMut::from_column_major_slice_mut(&mut phi, nf, 1);
        solve_lower_triangular_in_place(self.chol_a.as_ref(), col.as_mut(), par);
        let var = self.noise_var * dot(&phi, &phi);
        let mut col = MatMut::from_column_major_slice_mut(&mut phi, nf, 1);
        solve_upper_triangular_in_place(self.chol_a.transpose(), col.as_mut(), par);
        dmean.fill(0.0);
        dvar.fill(0.0);
        for i in 0..nf {
            let row = &jac[i * d..(i + 1) * d];
            let (t, s) = (self.theta[i], 2.0 * self.noise_var * phi[i]);
            for j in 0..d {
                dmean[j] += row[j] * t;
                dvar[j] += row[j] * s;
            }
        }
        Ok((mean, var))
    }

    /// One feature matrix and one blocked triangular solve per chunk of 2048 rows.
    fn predict_many(&self, xs: MatRef<'_, f64>) -> Result<(Vec<f64>, Vec<f64>)> {
        check_points(xs, self.dim())?;
        let m = xs.nrows();
        let nf = self.n_features();
        let par = faer::get_global_parallelism();
        let theta = MatRef::from_column_major_slice(&self.theta, nf, 1);
        let mut means = Vec::with_capacity(m);
        let mut vars = Vec::with_capacity(m);
        let mut start = 0;
        while start < m {
            let rows = PREDICT_CHUNK.min(m - start);
            let phi = self.features.feature_matrix(xs.subrows(start, rows));
            let mut mu = Mat::<f64>::zeros(rows, 1);
            matmul(mu.as_mut(), Accum::Replace, phi.as_ref(), theta, 1.0, par);
            let mut v = phi.transpose().to_owned();
            solve_lower_triangular_in_place(self.chol_a.as_ref(), v.as_mut(), par);
            for r in 0..rows {
                means.push(mu[(r, 0)]);
                let col = v.col_as_slice(r);
                vars.push(self.noise_var * dot(col, col));
            }
            start += rows;
        }
        Ok((means, vars))
    }
}

/// Output buffers must have the input dimension's length.
pub(crate) fn check_point_len(what: &'static str, got: usize, expected: usize) -> Result<()> {
    if got == expected {
        Ok(())
    } else {
        Err(GpError::DimensionMismatch {
            what,
            expected,
            got,
        })
    }
}
