//! Product (L1) Laplace kernel: the EBO "l1" kernel (thesis ch. 8 §1.4, §3.3 `ExactLaplace`).

use super::radial::l1_grad_contract;
use super::se_ard::{check_bounds, check_log_params, check_positive, check_positive_indexed};
use super::Kernel;
use crate::error::{GpError, Result};
use faer::MatRef;
use serde::{Deserialize, Serialize};

/// `k(x, x') = s² · exp(−Σ_d λ_d |x_d − x'_d|)` (thesis ch. 8 §1.4 and §3.3).
///
/// This is the `L → ∞` limit of a Mondrian-grid TileGP component (ch. 8 §4 Lemma), with `λ_d`
/// the cut rate per unit length, and its spectral density is a product of `Cauchy(0, λ_d)`.
///
/// Log-parameters, in order: `[log s², log λ_1, …, log λ_d]` (rates, i.e. inverse
/// lengthscales). Default bounds (unit-cube inputs): `s² ∈ [1e-4, 1e4]`, `λ_d ∈ [1e-2, 1e3]`
/// (the reciprocal of SE-ARD's lengthscale box). Deserialisation validates like
/// [`Laplace::new`], and `bounds` may be omitted (defaults).
///
/// The kernel is not differentiable in `x` where `x_d = x'_d`; [`Kernel::eval_grad_a`] returns
/// the subgradient with `sign(0) = 0`, i.e. the average of the one-sided derivatives (the
/// minimum-norm element of the subdifferential of `|·|`), so coincident coordinates contribute
/// no gradient.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "LaplaceSpec")]
pub struct Laplace {
    /// Signal variance `s²`.
    pub signal_var: f64,
    /// Per-dimension rates `λ_d` (inverse lengthscales).
    pub rates: Vec<f64>,
    /// Bounds on the log-parameters, same order as [`Kernel::log_params`].
    pub bounds: Vec<(f64, f64)>,
}

/// Serialised form of [`Laplace`], validated by the constructor on load.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct LaplaceSpec {
    signal_var: f64,
    rates: Vec<f64>,
    #[serde(default)]
    bounds: Option<Vec<(f64, f64)>>,
}

impl TryFrom<LaplaceSpec> for Laplace {
    type Error = GpError;
    fn try_from(spec: LaplaceSpec) -> Result<Self> {
        let k = Self::new(spec.signal_var, spec.rates)?;
        match spec.bounds {
            Some(b) => k.with_bounds(b),
            None => Ok(k),
        }
    }
}

impl Laplace {
    /// A kernel with signal variance `signal_var` and per-dimension rates `λ_d`. Fails with
    /// [`GpError::InvalidHyperparameter`] on a non-positive or non-finite value.
    pub fn new(signal_var: f64, rates: Vec<f64>) -> Result<Self> {
        check_positive("signal_var", signal_var)?;
        for (j, &r) in rates.iter().enumerate() {
            check_positive_indexed("rate", j, r)?;
        }
        if rates.is_empty() {
            return Err(GpError::InvalidArgument {
                what: "rates",
                reason: "need at least one input dimension".into(),
            });
        }
        let d = rates.len();
        let mut bounds = vec![(1e-4f64.ln(), 1e4f64.ln())];
        bounds.extend(std::iter::repeat_n((1e-2f64.ln(), 1e3f64.ln()), d));
        Ok(Self {
            signal_var,
            rates,
            bounds,
        })
    }

    /// An isotropic kernel: the same rate in all `d` dimensions.
    pub fn isotropic(signal_var: f64, rate: f64, d: usize) -> Result<Self> {
        Self::new(signal_var, vec![rate; d])
    }

    /// Replaces the log-parameter bounds (same order as the parameters). Each bound must be
    /// finite with `lo ≤ hi`.
    pub fn with_bounds(mut self, bounds: Vec<(f64, f64)>) -> Result<Self> {
        check_bounds("Laplace bounds", &self.param_names(), &bounds)?;
        self.bounds = bounds;
        Ok(self)
    }

    /// `Σ_d λ_d |a_d − b_d|`.
    #[inline]
    fn scaled_l1(&self, a: &[f64], b: &[f64]) -> f64 {
        a.iter()
            .zip(b)
            .zip(&self.rates)
            .map(|((x, y), r)| r * (x - y).abs())
            .sum()
    }
}

/// `sign(t)` with `sign(0) = 0` (the subgradient choice documented on [`Laplace`]).
#[inline]
fn sign0(t: f64) -> f64 {
    if t > 0.0 {
        1.0
    } else if t < 0.0 {
        -1.0
    } else {
        0.0
    }
}

impl Kernel for Laplace {
    fn dim(&self) -> usize {
        self.rates.len()
    }

    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        self.signal_var * (-self.scaled_l1(a, b)).exp()
    }

    fn diag(&self, _a: &[f64]) -> f64 {
        self.signal_var
    }

    /// `∂k/∂a_d = −k λ_d sign(a_d − b_d)`, with `sign(0) = 0` at the kink.
    fn eval_grad_a(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let k = self.eval(a, b);
        for d in 0..a.len() {
            grad[d] = -k * self.rates[d] * sign0(a[d] - b[d]);
        }
        k
    }

    fn n_params(&self) -> usize {
        1 + self.rates.len()
    }

    fn log_params(&self) -> Vec<f64> {
        let mut p = vec![self.signal_var.ln()];
        p.extend(self.rates.iter().map(|r| r.ln()));
        p
    }

    fn set_log_params(&mut self, p: &[f64]) -> Result<()> {
        check_log_params(self.param_names(), p)?;
        self.signal_var = p[0].exp();
        for (r, v) in self.rates.iter_mut().zip(&p[1..]) {
            *r = v.exp();
        }
        Ok(())
    }

    fn log_param_bounds(&self) -> Vec<(f64, f64)> {
        self.bounds.clone()
    }

    fn param_names(&self) -> Vec<String> {
        let mut n = vec!["log_signal_var".to_string()];
        n.extend((0..self.dim()).map(|d| format!("log_rate[{d}]")));
        n
    }

    /// `∂k/∂log s² = k`, `∂k/∂log λ_d = −k λ_d |a_d − b_d|`.
    fn eval_grad_params(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        let k = self.eval(a, b);
        grad[0] = k;
        for d in 0..a.len() {
            grad[1 + d] = -k * self.rates[d] * (a[d] - b[d]).abs();
        }
        k
    }

    /// The fused pairwise loop of the radial kernels with `|Δ|` in place of `Δ²`: one
    /// exponential per pair `i ≥ k` and no per-pair calls (`|·|` has no matrix-product form).
    fn gram_grad_contract(&self, x: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Vec<f64> {
        l1_grad_contract(x, w, &self.rates, self.signal_var)
    }
}
