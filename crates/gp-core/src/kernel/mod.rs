//! Covariance functions.
//!
//! Every kernel works on points given as `&[f64]` slices of length [`Kernel::dim`] and keeps its
//! hyperparameters in **log space** (`ξ = log θ`), which is where ML-II, slice sampling and
//! bounds live (thesis ch. 6 §1.3–1.4). Each kernel documents its parameter order.
//!
//! Batched entry points ([`Kernel::cross`], [`Kernel::gram`], [`Kernel::gram_grad_contract`])
//! take point sets as faer matrices with one point per row. Their default implementations loop
//! over pairs; kernels override them where a matrix-multiply formulation is faster (SE-ARD and
//! Matérn: GEMM distance form and an O(n² d) gradient contraction; additive: per component).

mod additive;
mod any;
mod laplace;
mod matern;
mod radial;
mod se_ard;

pub use additive::Additive;
pub use any::AnyKernel;
pub use laplace::Laplace;
pub use matern::{Matern32Ard, Matern52Ard};
pub use se_ard::SeArd;

/// See [`radial::clear_avx_upper_state`]: call it before scalar hot loops that follow faer
/// calls (the batched defaults below do).
pub(crate) use radial::clear_avx_upper_state;

use crate::error::Result;
use faer::{Mat, MatMut, MatRef};

/// A positive-definite covariance function with log-space hyperparameters.
pub trait Kernel: Send + Sync + std::fmt::Debug {
    /// Input dimension `d`.
    fn dim(&self) -> usize;

    /// `k(a, b)`.
    fn eval(&self, a: &[f64], b: &[f64]) -> f64;

    /// `k(a, a)` (the prior variance at `a`).
    fn diag(&self, a: &[f64]) -> f64 {
        self.eval(a, a)
    }

    /// Returns `k(a, b)` and writes `∂k(a, b)/∂a` into `grad` (length `d`).
    fn eval_grad_a(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64;

    /// Number of hyperparameters.
    fn n_params(&self) -> usize;

    /// Hyperparameters in log space, in the kernel's documented order.
    fn log_params(&self) -> Vec<f64>;

    /// Sets the hyperparameters from log space. Fails (naming the value) on a non-finite entry
    /// or a wrong length.
    fn set_log_params(&mut self, log_params: &[f64]) -> Result<()>;

    /// Box bounds for each log-parameter (used by ML-II and as slice-sampler support).
    fn log_param_bounds(&self) -> Vec<(f64, f64)>;

    /// Human-readable names of the hyperparameters, in order (e.g. `"log_lengthscale[3]"`).
    fn param_names(&self) -> Vec<String>;

    /// Returns `k(a, b)` and writes `∂k(a, b)/∂ξ_p` for every log-parameter `ξ_p` into `grad`.
    fn eval_grad_params(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64;

    /// Fills `out[i, j] = k(a_i, b_j)` for the rows of `a` (m×d) and `b` (n×d).
    fn cross(&self, a: MatRef<'_, f64>, b: MatRef<'_, f64>, mut out: MatMut<'_, f64>) {
        clear_avx_upper_state();
        let (ra, rb) = (rows_of(a), rows_of(b));
        let d = a.ncols();
        for j in 0..b.nrows() {
            let bj = &rb[j * d..(j + 1) * d];
            for i in 0..a.nrows() {
                out[(i, j)] = self.eval(&ra[i * d..(i + 1) * d], bj);
            }
        }
    }

    /// The Gram matrix `K_ij = k(x_i, x_j)` of the rows of `x` (no noise, no jitter).
    fn gram(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        let n = x.nrows();
        let d = x.ncols();
        clear_avx_upper_state();
        let rx = rows_of(x);
        let mut k = Mat::zeros(n, n);
        for j in 0..n {
            let xj = &rx[j * d..(j + 1) * d];
            for i in j..n {
                let v = self.eval(&rx[i * d..(i + 1) * d], xj);
                k[(i, j)] = v;
                k[(j, i)] = v;
            }
        }
        k
    }

    /// `out_p = Σ_ij w_ij ∂K_ij/∂ξ_p` for a symmetric weight matrix `w` (n×n).
    ///
    /// This is the contraction that the marginal-likelihood gradient needs
    /// (`½ tr((ααᵀ − K_y⁻¹) ∂K/∂ξ)`, thesis eq. 8.3 and ch. 6 §1.3) without storing one n×n
    /// matrix per hyperparameter.
    fn gram_grad_contract(&self, x: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Vec<f64> {
        let n = x.nrows();
        let d = x.ncols();
        let p = self.n_params();
        clear_avx_upper_state();
        let rx = rows_of(x);
        let mut acc = vec![0.0; p];
        let mut g = vec![0.0; p];
        for j in 0..n {
            let xj = &rx[j * d..(j + 1) * d];
            for i in j..n {
                self.eval_grad_params(&rx[i * d..(i + 1) * d], xj, &mut g);
                let wij = if i == j {
                    w[(i, i)]
                } else {
                    w[(i, j)] + w[(j, i)]
                };
                for (a, gp) in acc.iter_mut().zip(&g) {
                    *a += wij * gp;
                }
            }
        }
        acc
    }

    /// Whether [`Kernel::gram_grad_contract_given_gram`] has a fast form, i.e. whether a
    /// caller that will need the contraction should keep a copy of the Gram matrix it
    /// factorises (default `false`).
    fn contract_uses_gram(&self) -> bool {
        false
    }

    /// [`Kernel::gram_grad_contract`] for a symmetric `w` of which only the lower triangle
    /// (diagonal included) is read, given the kernel's own Gram matrix `gram = K(X, X)` (lower
    /// triangle read, no noise or jitter). Kernels whose parameter derivatives are `K` times
    /// a per-pair factor (SE-ARD) need no exponential this way. `None` (the default) when the
    /// kernel has no such form; the caller then mirrors `w` and calls `gram_grad_contract`.
    fn gram_grad_contract_given_gram(
        &self,
        _x: MatRef<'_, f64>,
        _w_lower: MatRef<'_, f64>,
        _gram_lower: MatRef<'_, f64>,
    ) -> Option<Vec<f64>> {
        None
    }
}

/// Copies the rows of a faer matrix into one row-major buffer (point `i` at `[i*d..(i+1)*d]`).
pub fn rows_of(x: MatRef<'_, f64>) -> Vec<f64> {
    let (n, d) = (x.nrows(), x.ncols());
    let mut out = vec![0.0; n * d];
    for i in 0..n {
        for j in 0..d {
            out[i * d + j] = x[(i, j)];
        }
    }
    out
}
