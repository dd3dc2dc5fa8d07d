//! Matérn kernels with automatic relevance determination, ν = 3/2 and ν = 5/2.
//!
//! Matérn-5/2 ARD is the kernel of the ch. 3 score GP (thesis ch. 3 §3.1); both are standard
//! alternatives to SE-ARD in the BO chapters (ch. 6 §1.1). With the scaled distance
//! `r = sqrt(Σ_j (a_j − b_j)² / ℓ_j²)`:
//! - ν = 3/2: `k = s² (1 + √3 r) e^{−√3 r}`,
//! - ν = 5/2: `k = s² (1 + √5 r + 5r²/3) e^{−√5 r}`.
//!
//! Gradients go through `g(r) = −f'(r)/r` (`3 e^{−√3 r}` and `(5/3)(1 + √5 r) e^{−√5 r}`), which
//! is finite at `r = 0`, so `∂k/∂a` is smooth there and never NaN (both kernels are once
//! differentiable in `x` at coincident points, with zero gradient).

use super::radial::{
    radial_cross, radial_grad_contract, scaled_sqdist, ArdSpec, Matern32Profile, Matern52Profile,
    Profile,
};
use super::se_ard::{check_bounds, check_log_params, check_positive, check_positive_indexed};
use super::Kernel;
use crate::error::{GpError, Result};
use faer::{MatMut, MatRef};
use serde::{Deserialize, Serialize};

/// Default log-parameter box for ARD kernels on unit-cube inputs (same as [`super::SeArd`]):
/// `s² ∈ [1e-4, 1e4]`, `ℓ_j ∈ [1e-3, 1e2]`.
fn default_ard_bounds(d: usize) -> Vec<(f64, f64)> {
    let mut bounds = vec![(1e-4f64.ln(), 1e4f64.ln())];
    bounds.extend(std::iter::repeat_n((1e-3f64.ln(), 1e2f64.ln()), d));
    bounds
}

fn check_ard(signal_var: f64, lengthscales: &[f64]) -> Result<()> {
    check_positive("signal_var", signal_var)?;
    for (j, &l) in lengthscales.iter().enumerate() {
        check_positive_indexed("lengthscale", j, l)?;
    }
    if lengthscales.is_empty() {
        return Err(GpError::InvalidArgument {
            what: "lengthscales",
            reason: "need at least one input dimension".into(),
        });
    }
    Ok(())
}

/// Generates a Matérn-ARD kernel type around a unit radial profile (see `radial.rs`).
macro_rules! matern_ard {
    ($name:ident, $profile:expr, $label:literal, $doc:literal) => {
        #[doc = $doc]
        ///
        /// Log-parameters, in order: `[log s², log ℓ_1, …, log ℓ_d]`. Default bounds (unit-cube
        /// inputs): `s² ∈ [1e-4, 1e4]`, `ℓ_j ∈ [1e-3, 1e2]`. Deserialisation validates like
        /// `new`, and `bounds` may be omitted (defaults).
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(try_from = "ArdSpec")]
        pub struct $name {
            /// Signal variance `s²`.
            pub signal_var: f64,
            /// Per-dimension lengthscales `ℓ_j`.
            pub lengthscales: Vec<f64>,
            /// Bounds on the log-parameters, same order as [`Kernel::log_params`].
            pub bounds: Vec<(f64, f64)>,
        }

        impl $name {
            /// A kernel with signal variance `signal_var` and the given lengthscales. Fails
            /// with [`GpError::InvalidHyperparameter`] on a non-positive or non-finite value.
            pub fn new(signal_var: f64, lengthscales: Vec<f64>) -> Result<Self> {
                check_ard(signal_var, &lengthscales)?;
                let bounds = default_ard_bounds(lengthscales.len());
                Ok(Self {
                    signal_var,
                    lengthscales,
                    bounds,
                })
            }

            /// An isotropic kernel: the same lengthscale in all `d` dimensions.
            pub fn isotropic(signal_var: f64, lengthscale: f64, d: usize) -> Result<Self> {
                Self::new(signal_var, vec![lengthscale; d])
            }

            /// Replaces the log-parameter bounds (same order as the parameters). Each bound
            /// must be finite with `lo ≤ hi`.
            pub fn with_bounds(mut self, bounds: Vec<(f64, f64)>) -> Result<Self> {
                check_bounds(concat!($label, " bounds"), &self.param_names(), &bounds)?;
                self.bounds = bounds;
                Ok(self)
            }

            #[inline]
            fn profile_at(&self, a: &[f64], b: &[f64]) -> (f64, f64) {
                $profile.eval(scaled_sqdist(a, b, &self.lengthscales))
            }
        }

        impl TryFrom<ArdSpec> for $name {
            type Error = GpError;
            fn try_from(spec: ArdSpec) -> Result<Self> {
                let k = Self::new(spec.signal_var, spec.lengthscales)?;
                match spec.bounds {
                    Some(b) => k.with_bounds(b),
                    None => Ok(k),
                }
            }
        }

        impl Kernel for $name {
            fn dim(&self) -> usize {
                self.lengthscales.len()
            }

            fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
                self.signal_var * self.profile_at(a, b).0
            }

            fn diag(&self, _a: &[f64]) -> f64 {
                self.signal_var
            }

            /// `∂k/∂a_j = −s² g(r) (a_j − b_j)/ℓ_j²` with `g = −f'(r)/r` finite at `r = 0`.
            fn eval_grad_a(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
                let (f, g) = self.profile_at(a, b);
                for j in 0..a.len() {
                    let l2 = self.lengthscales[j] * self.lengthscales[j];
                    grad[j] = -self.signal_var * g * (a[j] - b[j]) / l2;
                }
                self.signal_var * f
            }

            fn n_params(&self) -> usize {
                1 + self.lengthscales.len()
            }

            fn log_params(&self) -> Vec<f64> {
                let mut p = vec![self.signal_var.ln()];
                p.extend(self.lengthscales.iter().map(|l| l.ln()));
                p
            }

            fn set_log_params(&mut self, p: &[f64]) -> Result<()> {
                check_log_params(self.param_names(), p)?;
                self.signal_var = p[0].exp();
                for (l, v) in self.lengthscales.iter_mut().zip(&p[1..]) {
                    *l = v.exp();
                }
                Ok(())
            }

            fn log_param_bounds(&self) -> Vec<(f64, f64)> {
                self.bounds.clone()
            }

            fn param_names(&self) -> Vec<String> {
                let mut n = vec!["log_signal_var".to_string()];
                n.extend((0..self.dim()).map(|j| format!("log_lengthscale[{j}]")));
                n
            }

            /// `∂k/∂log s² = k`, `∂k/∂log ℓ_j = s² g(r) (a_j − b_j)²/ℓ_j²`.
            fn eval_grad_params(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
                let (f, g) = self.profile_at(a, b);
                let k = self.signal_var * f;
                grad[0] = k;
                for j in 0..a.len() {
                    let r = (a[j] - b[j]) / self.lengthscales[j];
                    grad[1 + j] = self.signal_var * g * r * r;
                }
                k
            }

            /// GEMM distance form `‖u‖² + ‖v‖² − 2uvᵀ` on centred, scaled points (clamped at
            /// `r² ≥ 0`), then the profile elementwise.
            fn cross(&self, a: MatRef<'_, f64>, b: MatRef<'_, f64>, out: MatMut<'_, f64>) {
                radial_cross(a, b, &self.lengthscales, self.signal_var, $profile, out);
            }

            /// O(n² d), as `SeArd::gram_grad_contract` with `M = ½(W + Wᵀ) ⊙ s² g(R)`,
            /// `g = −f'(r)/r`.
            fn gram_grad_contract(&self, x: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Vec<f64> {
                radial_grad_contract(x, w, &self.lengthscales, self.signal_var, $profile)
            }
        }
    };
}

matern_ard!(
    Matern32Ard,
    Matern32Profile,
    "Matern32Ard",
    "Matérn ν = 3/2 ARD: `k(x, x') = s² (1 + √3 r) exp(−√3 r)`, `r² = Σ_j (x_j − x'_j)²/ℓ_j²`."
);

matern_ard!(
    Matern52Ard,
    Matern52Profile,
    "Matern52Ard",
    "Matérn ν = 5/2 ARD: `k(x, x') = s² (1 + √5 r + 5r²/3) exp(−√5 r)`, \
     `r² = Σ_j (x_j − x'_j)²/ℓ_j²` (thesis ch. 3 §3.1)."
);
