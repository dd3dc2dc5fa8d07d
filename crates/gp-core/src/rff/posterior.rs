//! The RFF weight posterior in primal and dual form (thesis ch. 6 §1.6).
//!
//! Notation of the spec: `Z = [φ(x_1) … φ(x_n)]` (D×n); the code holds `Φ = Zᵀ` (n×D), so
//! `ZZᵀ = ΦᵀΦ` and `ZᵀZ = ΦΦᵀ`.

use super::features::RandomFourierFeatures;
use super::sample::RffSample;
use crate::error::{GpError, Result};
use crate::feature_gp::{cholesky_lower, validate_feature_data, FeatureMap};
use faer::linalg::matmul::matmul;
use faer::linalg::triangular_solve::{
    solve_lower_triangular_in_place, solve_upper_triangular_in_place,
};
use faer::{Accum, Mat, MatMut, MatRef, Scale, Side};
use rand::Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};
use std::sync::Arc;

/// Which factorisation draws the RFF weight posterior (ch. 6 §1.6).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum RffForm {
    /// Cholesky of the D×D matrix `ZZᵀ/σ² + I` (cheaper when `n ≥ D`).
    Primal,
    /// Eigendecomposition of the n×n matrix `ZᵀZ + σ²I` (\[C\], cheaper when `n < D`).
    Dual,
    /// Dual when `n < D`, primal otherwise.
    #[default]
    Auto,
}

/// The factorisation behind an [`RffPosterior`].
#[derive(Debug, Clone)]
enum WeightFactor {
    /// Lower Cholesky factor `L` of `P = ZZᵀ/σ² + I`; a draw is `ν + L⁻ᵀe`.
    Primal { chol: Mat<f64> },
    /// `Φ` (n×D), eigenpairs `(λ_i, U)` of `ZᵀZ + σ²I` and `shrink_i = 1/(√λ_i(√λ_i + σ))`;
    /// a draw is `e − Z U diag(shrink) Uᵀ Zᵀ e + ν`.
    Dual {
        phi: Mat<f64>,
        eigvecs: Mat<f64>,
        lambda: Vec<f64>,
        shrink: Vec<f64>,
    },
}

/// The Gaussian posterior `N(ν, Σ)` of the RFF weights given data, factorised once so that many
/// function samples can be drawn cheaply (ch. 6 §1.6).
///
/// `Σ = (ZZᵀ/σ² + I)⁻¹`, `ν = Σ Z y/σ²`: the Bayesian-linear-regression posterior of ch. 8 §1.3
/// with prior `a ~ N(0, I)`. A primal draw costs `O(D²)`, a dual draw `O(nD)`.
#[derive(Debug, Clone)]
pub struct RffPosterior {
    features: Arc<RandomFourierFeatures>,
    noise_var: f64,
    form: RffForm,
    mean: Vec<f64>,
    factor: WeightFactor,
}

impl RffPosterior {
    /// Factorises the weight posterior for data `x` (n×d), `y` and noise variance
    /// `noise_var > 0` in the requested `form` (`Auto` resolves to dual iff `n < D`).
    ///
    /// Fails on empty or mismatched data, non-finite values, non-positive noise, or a failed
    /// factorisation (named).
    pub fn new(
        features: impl Into<Arc<RandomFourierFeatures>>,
        x: MatRef<'_, f64>,
        y: &[f64],
        noise_var: f64,
        form: RffForm,
    ) -> Result<Self> {
        let features = features.into();
        let nf = features.n_features();
        validate_feature_data(features.dim(), nf, x, y, noise_var)?;
        let n = x.nrows();
        let form = match form {
            RffForm::Auto if n < nf => RffForm::Dual,
            RffForm::Auto => RffForm::Primal,
            f => f,
        };
        let phi = features.feature_matrix(x);
        let y_col = MatRef::from_column_major_slice(y, n, 1);
        let (mean_col, factor) = if form == RffForm::Primal {
            // P = ΦᵀΦ/σ² + I, ν = P⁻¹ Φᵀy / σ².
            let mut p = Mat::<f64>::identity(nf, nf);
            matmul(
                p.as_mut(),
                Accum::Add,
                phi.transpose(),
                phi.as_ref(),
                1.0 / noise_var,
                faer::get_global_parallelism(),
            );
            let chol = cholesky_lower(&p)?;
            let mut mean = Scale(1.0 / noise_var) * (phi.transpose() * y_col);
            chol_solve_in_place(chol.as_ref(), mean.as_mut());
            (mean, WeightFactor::Primal { chol })
        } else {
            // ZᵀZ = ΦΦᵀ = U diag(μ) Uᵀ, and ZᵀZ + σ²I has eigenvalues λ = μ + σ² with the same
            // eigenvectors. Decomposing the PSD part and clamping μ ≥ 0 keeps λ ≥ σ² exactly
            // even when round-off makes a zero eigenvalue slightly negative (n > D).
            let gram = &phi * phi.transpose();
            let evd = gram
                .self_adjoint_eigen(Side::Lower)
                .map_err(|e| GpError::Numerical {
                    what: "RFF dual-form eigendecomposition of ZᵀZ",
                    reason: format!("{e:?}"),
                })?;
            let eigvecs = evd.U().to_owned();
            let lambda: Vec<f64> = evd
                .S()
                .column_vector()
                .iter()
                .map(|&mu| mu.max(0.0) + noise_var)
                .collect();
            let sigma = noise_var.sqrt();
            let shrink = lambda
                .iter()
                .map(|&l| 1.0 / (l.sqrt() * (l.sqrt() + sigma)))
                .collect();
            // ν = Z (ZᵀZ + σ²I)⁻¹ y = Φᵀ U diag(1/λ) Uᵀ y.
            let mut t = eigvecs.transpose() * y_col;
            for (i, l) in lambda.iter().enumerate() {
                t[(i, 0)] /= l;
            }
            let mean = phi.transpose() * (&eigvecs * &t);
            let factor = WeightFactor::Dual {
                phi,
                eigvecs,
                lambda,
                shrink,
            };
            (mean, factor)
        };
        Ok(Self {
            features,
            noise_var,
            form,
            mean: mean_col.col_as_slice(0).to_vec(),
            factor,
        })
    }

    /// The features the posterior is over.
    pub fn features(&self) -> &Arc<RandomFourierFeatures> {
        &self.features
    }

    /// The form actually used (`Primal` or `Dual`, never `Auto`).
    pub fn form(&self) -> RffForm {
        self.form
    }

    /// Noise variance `σ²` the posterior was built with.
    pub fn noise_var(&self) -> f64 {
        self.noise_var
    }

    /// Posterior mean `ν` of the weights.
    pub fn weight_mean(&self) -> &[f64] {
        &self.mean
    }

    /// Posterior covariance `Σ` of the weights (D×D, dense): `P⁻¹` in the primal form,
    /// `I − Z(ZᵀZ + σ²I)⁻¹Zᵀ` in the dual form (equal by Woodbury).
    pub fn weight_cov(&self) -> Mat<f64> {
        let nf = self.features.n_features();
        match &self.factor {
            WeightFactor::Primal { chol } => {
                let mut inv = Mat::<f64>::identity(nf, nf);
                chol_solve_in_place(chol.as_ref(), inv.as_mut());
                inv
            }
            WeightFactor::Dual {
                phi,
                eigvecs,
                lambda,
                ..
            } => {
                let w = eigvecs.transpose() * phi; // Uᵀ Zᵀ, n×D
                let scaled = Mat::from_fn(w.nrows(), nf, |i, j| w[(i, j)] / lambda[i]);
                Mat::<f64>::identity(nf, nf) - w.transpose() * &scaled
            }
        }
    }

    /// Draws one weight vector `a ~ N(ν, Σ)` from `e ~ N(0, I_D)` (D standard normals drawn
    /// from `rng` in order).
    pub fn sample_weights<R: Rng + ?Sized>(&self, rng: &mut R) -> Vec<f64> {
        let nf = self.features.n_features();
        let e: Vec<f64> = (0..nf).map(|_| rng.sample(StandardNormal)).collect();
        self.weights_from_normals(e)
    }

    /// The weight draw for given standard normals `e`: primal `ν + L⁻ᵀe`, dual
    /// `e − Z U diag(1/(√λ_i(√λ_i + σ))) Uᵀ Zᵀ e + ν` (ch. 6 §1.6).
    fn weights_from_normals(&self, mut e: Vec<f64>) -> Vec<f64> {
        let nf = e.len();
        match &self.factor {
            WeightFactor::Primal { chol } => {
                let col = MatMut::from_column_major_slice_mut(&mut e, nf, 1);
                solve_upper_triangular_in_place(
                    chol.transpose(),
                    col,
                    faer::get_global_parallelism(),
                );
            }
            WeightFactor::Dual {
                phi,
                eigvecs,
                shrink,
                ..
            } => {
                let e_col = MatRef::from_column_major_slice(&e, nf, 1);
                let mut s = eigvecs.transpose() * (phi * e_col);
                for (i, c) in shrink.iter().enumerate() {
                    s[(i, 0)] *= c;
                }
                let r = eigvecs * &s;
                let col = MatMut::from_column_major_slice_mut(&mut e, nf, 1);
                matmul(
                    col,
                    Accum::Add,
                    phi.transpose(),
                    r.as_ref(),
                    -1.0,
                    faer::get_global_parallelism(),
                );
            }
        }
        for (a, m) in e.iter_mut().zip(&self.mean) {
            *a += m;
        }
        e
    }

    /// One posterior function sample `f̃ = aᵀφ`.
    pub fn sample<R: Rng + ?Sized>(&self, rng: &mut R) -> RffSample {
        RffSample {
            features: Arc::clone(&self.features),
            weights: self.sample_weights(rng),
        }
    }
}

/// Solves `L Lᵀ Z = B` in place for a lower Cholesky factor `l`.
fn chol_solve_in_place(l: MatRef<'_, f64>, mut b: MatMut<'_, f64>) {
    let par = faer::get_global_parallelism();
    solve_lower_triangular_in_place(l, b.as_mut(), par);
    solve_upper_triangular_in_place(l.transpose(), b.as_mut(), par);
}

/// Draws one posterior function sample `f̃(x) = aᵀφ(x)`, `a ~ N(ν, Σ)` (ch. 6 §1.6, the MES-R
/// sampler of §2.6(d) and, with additive features, Add-MES-R of §5.2). For many samples over
/// the same features build an [`RffPosterior`] once and call [`RffPosterior::sample`].
pub fn sample_posterior_rff<R: Rng + ?Sized>(
    features: impl Into<Arc<RandomFourierFeatures>>,
    x: MatRef<'_, f64>,
    y: &[f64],
    noise_var: f64,
    form: RffForm,
    rng: &mut R,
) -> Result<RffSample> {
    Ok(RffPosterior::new(features, x, y, noise_var, form)?.sample(rng))
}

#[cfg(test)]
mod tests {
    use super::*;
    use faer::linalg::solvers::{DenseSolveCore, Solve};
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    fn max_abs_diff(a: MatRef<'_, f64>, b: MatRef<'_, f64>) -> f64 {
        let mut m = 0.0f64;
        for j in 0..a.ncols() {
            for i in 0..a.nrows() {
                m = m.max((a[(i, j)] - b[(i, j)]).abs());
            }
        }
        m
    }

    /// The linear part `T` of the sampling map `e ↦ T e + ν`, column by column.
    fn sampling_matrix(post: &RffPosterior) -> Mat<f64> {
        let nf = post.features.n_features();
        let mut t = Mat::<f64>::zeros(nf, nf);
        for j in 0..nf {
            let mut e = vec![0.0; nf];
            e[j] = 1.0;
            let a = post.weights_from_normals(e);
            for i in 0..nf {
                t[(i, j)] = a[i] - post.weight_mean()[i];
            }
        }
        t
    }

    /// ch. 6 §1.6: the dual map `e ↦ T e + ν`, `T = I − Z U diag(1/(√λ(√λ+σ))) Uᵀ Zᵀ`, has
    /// exactly mean `Z(ZᵀZ+σ²I)⁻¹y` and covariance `T Tᵀ = I − Z(ZᵀZ+σ²I)⁻¹Zᵀ`, which equal the
    /// primal `Σ Z y/σ²` and `Σ = (ZZᵀ/σ² + I)⁻¹`. Checked as matrix identities (no sampling),
    /// for n < D and for n > D (where ZᵀZ is singular).
    #[test]
    fn dual_formula_mean_and_covariance_identities_hold_exactly() {
        for (n, nf) in [(12, 40), (50, 20)] {
            let mut rng = ChaCha8Rng::seed_from_u64(11 + n as u64);
            let d = 3;
            let noise_var = 0.07;
            let feats = Arc::new(
                RandomFourierFeatures::se_ard(1.3, &[0.4, 0.7, 1.1], nf, &mut rng).unwrap(),
            );
            let x = Mat::from_fn(n, d, |_, _| rng.random::<f64>());
            let y: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).sin()).collect();
            let dual =
                RffPosterior::new(feats.clone(), x.as_ref(), &y, noise_var, RffForm::Dual).unwrap();
            let primal =
                RffPosterior::new(feats.clone(), x.as_ref(), &y, noise_var, RffForm::Primal)
                    .unwrap();
            assert_eq!(dual.form(), RffForm::Dual);
            assert_eq!(primal.form(), RffForm::Primal);

            // Independent references: Σ by inverting P = ΦᵀΦ/σ² + I, and I − Φᵀ G⁻¹ Φ by a
            // Cholesky solve with G = ΦΦᵀ + σ²I.
            let phi = feats.feature_matrix(x.as_ref());
            let p =
                Mat::<f64>::identity(nf, nf) + Scale(1.0 / noise_var) * (phi.transpose() * &phi);
            let sigma_primal = p.llt(Side::Lower).unwrap().inverse();
            let g = &phi * phi.transpose() + Scale(noise_var) * Mat::<f64>::identity(n, n);
            let g_llt = g.llt(Side::Lower).unwrap();
            let sigma_dual = Mat::<f64>::identity(nf, nf) - phi.transpose() * g_llt.solve(&phi);

            let t = sampling_matrix(&dual);
            let ttt = &t * t.transpose();
            assert!(max_abs_diff(ttt.as_ref(), sigma_dual.as_ref()) < 1e-10);
            assert!(max_abs_diff(sigma_dual.as_ref(), sigma_primal.as_ref()) < 1e-10);
            assert!(max_abs_diff(dual.weight_cov().as_ref(), sigma_primal.as_ref()) < 1e-10);
            assert!(max_abs_diff(primal.weight_cov().as_ref(), sigma_primal.as_ref()) < 1e-10);
            let tp = sampling_matrix(&primal);
            let tpt = &tp * tp.transpose();
            assert!(max_abs_diff(tpt.as_ref(), sigma_primal.as_ref()) < 1e-10);

            // Means: Z G⁻¹ y (dual) vs Σ Z y / σ² (primal).
            let ycol = MatRef::from_column_major_slice(&y, n, 1);
            let mean_dual_ref = phi.transpose() * g_llt.solve(ycol);
            let mean_primal_ref =
                Scale(1.0 / noise_var) * (&sigma_primal * (phi.transpose() * ycol));
            for i in 0..nf {
                assert!((dual.weight_mean()[i] - mean_dual_ref[(i, 0)]).abs() < 1e-10);
                assert!((primal.weight_mean()[i] - mean_primal_ref[(i, 0)]).abs() < 1e-10);
                assert!((mean_dual_ref[(i, 0)] - mean_primal_ref[(i, 0)]).abs() < 1e-10);
            }
        }
    }
}
