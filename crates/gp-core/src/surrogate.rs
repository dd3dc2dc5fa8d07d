//! The model interface that acquisitions consume (thesis ch. 6 §1.2).
//!
//! An acquisition never knows how its surrogate was fitted: it sees posterior means, latent
//! variances and their gradients in `x`, plus the noise variance so it can form the noisy
//! predictive variance when asked to ([`VarianceMode`]).

use crate::error::Result;
use faer::MatRef;
use serde::{Deserialize, Serialize};

/// Which predictive variance an acquisition uses (ch. 6 §1.2 and pitfall P2).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum VarianceMode {
    /// `v_f(x) + σ²`, floored at `σ² + 2.2e-16`: what the thesis' reference code feeds to every
    /// acquisition (the default, for faithfulness).
    #[default]
    Noisy,
    /// The latent variance `v_f(x)` of the function itself.
    Latent,
}

impl VarianceMode {
    /// Turns a latent variance into the variance this mode asks for.
    pub fn apply(self, latent_var: f64, noise_var: f64) -> f64 {
        match self {
            VarianceMode::Noisy => (latent_var + noise_var).max(noise_var + 2.2e-16),
            VarianceMode::Latent => latent_var.max(0.0),
        }
    }
}

/// A posterior over functions `R^d → R` that can be queried pointwise and in batches.
///
/// Means and variances are in the units of the observations `y` (a model that standardises its
/// outputs internally undoes that before returning). Variances are *latent* (of `f`, not `y`)
/// and never negative.
pub trait Surrogate: Send + Sync {
    /// Input dimension.
    fn dim(&self) -> usize;

    /// Observation noise variance `σ²`, in the units of `y`.
    fn noise_var(&self) -> f64;

    /// Posterior mean `μ(x)` and latent variance `v_f(x)`.
    fn predict(&self, x: &[f64]) -> Result<(f64, f64)>;

    /// Like [`Surrogate::predict`], and writes `∂μ/∂x` into `dmean` and `∂v_f/∂x` into `dvar`
    /// (each of length `dim()`).
    fn predict_grad(&self, x: &[f64], dmean: &mut [f64], dvar: &mut [f64]) -> Result<(f64, f64)>;

    /// Means and latent variances at every row of `xs` (m×d). Implementations batch the work
    /// (one blocked triangular solve for an exact GP).
    fn predict_many(&self, xs: MatRef<'_, f64>) -> Result<(Vec<f64>, Vec<f64>)> {
        let d = xs.ncols();
        let mut x = vec![0.0; d];
        let mut means = Vec::with_capacity(xs.nrows());
        let mut vars = Vec::with_capacity(xs.nrows());
        for i in 0..xs.nrows() {
            for (j, v) in x.iter_mut().enumerate() {
                *v = xs[(i, j)];
            }
            let (m, v) = self.predict(&x)?;
            means.push(m);
            vars.push(v);
        }
        Ok((means, vars))
    }
}

/// An additive surrogate `f = Σ_m f^{(m)}(x_{A_m})` that also exposes its component
/// posteriors (thesis ch. 6 §1.5 and §9, ch. 8 §1.2), so per-group acquisitions (Add-GP-UCB,
/// Add-MES, Add-EST) can work with any additive model.
///
/// Component queries take the **sub-vector** `x_sub = x[groups()[m]]` (coordinates in the order
/// listed in the group), because those acquisitions optimise each group over its own sub-box
/// (ch. 6 §5.1). Component means carry no output offset; variances are latent (of `f^{(m)}`) and
/// in the units of `y²`. The component's noisy variance is
/// `v^{(m)} + component_noise_var(m)` (ch. 6 §1.5 [C]); use [`VarianceMode::apply`] with it.
pub trait AdditiveSurrogate: Surrogate {
    /// The groups `A_1..A_M` (disjoint, covering `0..dim()`).
    fn groups(&self) -> &[Vec<usize>];

    /// Number of groups `M`.
    fn n_groups(&self) -> usize {
        self.groups().len()
    }

    /// The noise variance `σ_m²` attributed to component `m` (units of `y²`); the model's
    /// total noise is their sum.
    fn component_noise_var(&self, m: usize) -> Result<f64>;

    /// Posterior mean `μ^{(m)}` and latent variance `v^{(m)}` of component `m` at the
    /// sub-vector `x_sub` (length `groups()[m].len()`).
    fn predict_component(&self, m: usize, x_sub: &[f64]) -> Result<(f64, f64)>;

    /// Like [`AdditiveSurrogate::predict_component`], and writes `∂μ^{(m)}/∂x_sub` into `dmean`
    /// and `∂v^{(m)}/∂x_sub` into `dvar` (each of length `groups()[m].len()`).
    fn predict_component_grad(
        &self,
        m: usize,
        x_sub: &[f64],
        dmean: &mut [f64],
        dvar: &mut [f64],
    ) -> Result<(f64, f64)>;

    /// Component means and latent variances at every row of `xs_sub` (p×|A_m|).
    /// Implementations batch the work.
    fn predict_component_many(
        &self,
        m: usize,
        xs_sub: MatRef<'_, f64>,
    ) -> Result<(Vec<f64>, Vec<f64>)> {
        let k = xs_sub.ncols();
        let mut x = vec![0.0; k];
        let mut means = Vec::with_capacity(xs_sub.nrows());
        let mut vars = Vec::with_capacity(xs_sub.nrows());
        for i in 0..xs_sub.nrows() {
            for (j, v) in x.iter_mut().enumerate() {
                *v = xs_sub[(i, j)];
            }
            let (mu, var) = self.predict_component(m, &x)?;
            means.push(mu);
            vars.push(var);
        }
        Ok((means, vars))
    }
}
