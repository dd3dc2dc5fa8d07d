//! Squared-exponential kernel with automatic relevance determination (thesis ch. 6 §1.1).

use super::radial::{
    radial_cross, radial_grad_contract, se_contract_given_gram, ArdSpec, SeProfile,
};
use super::Kernel;
use crate::error::{GpError, Result};
use faer::{MatMut, MatRef};
use serde::{Deserialize, Serialize};

/// `k(x, x') = s² · exp(−½ Σ_j (x_j − x'_j)² / ℓ_j²)` (thesis ch. 6 §1.1).
///
/// Log-parameters, in order: `[log s², log ℓ_1, …, log ℓ_d]`. Default bounds (unit-cube
/// inputs): `s² ∈ [1e-4, 1e4]`, `ℓ_j ∈ [1e-3, 1e2]`.
///
/// Deserialisation validates like [`SeArd::new`] and `bounds` may be omitted (defaults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "ArdSpec")]
pub struct SeArd {
    /// Signal variance `s²`.
    pub signal_var: f64,
    /// Per-dimension lengthscales `ℓ_j`.
    pub lengthscales: Vec<f64>,
    /// Bounds on the log-parameters, same order as [`Kernel::log_params`].
    pub bounds: Vec<(f64, f64)>,
}

impl SeArd {
    /// A kernel with signal variance `signal_var` and the given lengthscales. Fails with
    /// [`GpError::InvalidHyperparameter`] on a non-positive or non-finite value.
    pub fn new(signal_var: f64, lengthscales: Vec<f64>) -> Result<Self> {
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
        let d = lengthscales.len();
        let mut bounds = vec![(1e-4f64.ln(), 1e4f64.ln())];
        bounds.extend(std::iter::repeat_n((1e-3f64.ln(), 1e2f64.ln()), d));
        Ok(Self {
            signal_var,
            lengthscales,
            bounds,
        })
    }

    /// `new` followed by `with_bounds` when `bounds` is given (the deserialisation path).
    fn from_spec(spec: ArdSpec) -> Result<Self> {
        let k = Self::new(spec.signal_var, spec.lengthscales)?;
        match spec.bounds {
            Some(b) => k.with_bounds(b),
            None => Ok(k),
        }
    }

    /// An isotropic kernel: the same lengthscale in all `d` dimensions.
    pub fn isotropic(signal_var: f64, lengthscale: f64, d: usize) -> Result<Self> {
        Self::new(signal_var, vec![lengthscale; d])
    }

    /// Replaces the log-parameter bounds (same order as the parameters).
    pub fn with_bounds(mut self, bounds: Vec<(f64, f64)>) -> Result<Self> {
        check_bounds("SeArd bounds", &self.param_names(), &bounds)?;
        self.bounds = bounds;
        Ok(self)
    }

    #[inline]
    fn scaled_sqdist(&self, a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .zip(&self.lengthscales)
            .map(|((x, y), l)| {
                let r = (x - y) / l;
                r * r
            })
            .sum()
    }
}

pub(crate) fn check_positive(name: &str, v: f64) -> Result<()> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(GpError::InvalidHyperparameter {
            name: name.to_string(),
            value: v,
            reason: "must be positive and finite",
        })
    }
}

pub(crate) fn check_positive_indexed(name: &str, j: usize, v: f64) -> Result<()> {
    check_positive(&format!("{name}[{j}]"), v)
}

/// Checks a log-parameter box: one `(lo, hi)` per parameter, both finite, `lo ≤ hi`.
pub(crate) fn check_bounds(
    what: &'static str,
    names: &[String],
    bounds: &[(f64, f64)],
) -> Result<()> {
    if bounds.len() != names.len() {
        return Err(GpError::DimensionMismatch {
            what,
            expected: names.len(),
            got: bounds.len(),
        });
    }
    for (name, &(lo, hi)) in names.iter().zip(bounds) {
        if !(lo.is_finite() && hi.is_finite() && lo <= hi) {
            return Err(GpError::InvalidArgument {
                what,
                reason: format!("bounds of {name} are ({lo}, {hi}); need finite lo <= hi"),
            });
        }
    }
    Ok(())
}

pub(crate) fn check_log_params(names: Vec<String>, p: &[f64]) -> Result<()> {
    if p.len() != names.len() {
        return Err(GpError::DimensionMismatch {
            what: "log_params",
            expected: names.len(),
            got: p.len(),
        });
    }
    for (name, &v) in names.into_iter().zip(p) {
        if !v.is_finite() || v.exp() == 0.0 || !v.exp().is_finite() {
            return Err(GpError::InvalidHyperparameter {
                name,
                value: v,
                reason: "log-parameter must be finite and its exponential positive and finite",
            });
        }
    }
    Ok(())
}

impl Kernel for SeArd {
    fn dim(&self) -> usize {
        self.lengthscales.len()
    }

    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        self.signal_var * (-0.5 * self.scaled_sqdist(a, b)).exp()
    }

    fn diag(&self, _a: &[f64]) -> f64 {
        self.signal_var
    }

    fn eval_grad_a(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let k = self.eval(a, b);
        for j in 0..a.len() {
            let l2 = self.lengthscales[j] * self.lengthscales[j];
            grad[j] = -k * (a[j] - b[j]) / l2;
        }
        k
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

    /// `∂k/∂log s² = k`, `∂k/∂log ℓ_j = k · (a_j − b_j)² / ℓ_j²` (ch. 6 §1.3).
    fn eval_grad_params(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let k = self.eval(a, b);
        grad[0] = k;
        for j in 0..a.len() {
            let r = (a[j] - b[j]) / self.lengthscales[j];
            grad[1 + j] = k * r * r;
        }
        k
    }

    /// O(n² d) with one exponential per pair `i ≥ k` and no per-pair calls (ch. 6 §1.3; the
    /// ML-II hot path). For `d ≥ 16` it is the matrix form: with `M = ½(W + Wᵀ) ⊙ K`,
    /// `Σ_ik M_ik (x_ij − x_kj)²/ℓ_j² = (2 Σ_i x_ij² (M1)_i − 2 x_jᵀ M x_j)/ℓ_j²` on centred
    /// inputs, with two GEMMs; below that a fused pairwise loop, which is as fast there.
    fn gram_grad_contract(&self, x: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Vec<f64> {
        radial_grad_contract(x, w, &self.lengthscales, self.signal_var, SeProfile)
    }

    fn contract_uses_gram(&self) -> bool {
        true
    }

    /// `∂K/∂log s² = K` and `∂K_ik/∂log ℓ_j = K_ik (x_ij − x_kj)²/ℓ_j²` (ch. 6 §1.3) with `K`
    /// read from `gram`: one pass over the lower triangles, no exponential.
    fn gram_grad_contract_given_gram(
        &self,
        x: MatRef<'_, f64>,
        w_lower: MatRef<'_, f64>,
        gram_lower: MatRef<'_, f64>,
    ) -> Option<Vec<f64>> {
        Some(se_contract_given_gram(
            x,
            w_lower,
            gram_lower,
            &self.lengthscales,
        ))
    }

    /// Matrix-multiply form: `‖a/ℓ − b/ℓ‖² = ‖a/ℓ‖² + ‖b/ℓ‖² − 2 (a/ℓ)(b/ℓ)ᵀ`, so the cost is
    /// one GEMM of `m×d` by `d×n` plus an elementwise exponential. The points are first
    /// centred on their common mean (differences are unchanged, and the cancellation error of
    /// the expansion shrinks from `ε‖a/ℓ‖²` to `ε‖(a − c)/ℓ‖²`).
    fn cross(&self, a: MatRef<'_, f64>, b: MatRef<'_, f64>, out: MatMut<'_, f64>) {
        radial_cross(a, b, &self.lengthscales, self.signal_var, SeProfile, out);
    }
}

impl TryFrom<ArdSpec> for SeArd {
    type Error = GpError;
    fn try_from(spec: ArdSpec) -> Result<Self> {
        Self::from_spec(spec)
    }
}
