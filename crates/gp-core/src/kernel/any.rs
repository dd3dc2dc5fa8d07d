//! A serialisable "any kernel" enum, so that configs and checkpoints can name a kernel.

use super::{Additive, Kernel, Laplace, Matern32Ard, Matern52Ard, SeArd};
use crate::error::Result;
use faer::{Mat, MatMut, MatRef};
use serde::{Deserialize, Serialize};

/// Every kernel of gp-core behind one type, dispatching [`Kernel`] to the variant (including
/// each variant's fast `cross` / `gram_grad_contract`).
///
/// Serialised internally tagged by `"kind"`, e.g.
/// `{"kind": "matern52_ard", "signal_var": 1.0, "lengthscales": [0.2, 0.3]}` (`bounds` may be
/// omitted and then take the kernel's defaults) or
/// `{"kind": "additive", "groups": [[0], [1, 2]], "components": [{…}, {…}]}`. Loading validates
/// hyperparameters and groups like the constructors do.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AnyKernel {
    /// Squared exponential ARD.
    SeArd(SeArd),
    /// Matérn ν = 3/2 ARD.
    Matern32Ard(Matern32Ard),
    /// Matérn ν = 5/2 ARD.
    Matern52Ard(Matern52Ard),
    /// Product (L1) Laplace.
    Laplace(Laplace),
    /// Additive over groups, each component itself any kernel.
    Additive(Additive<AnyKernel>),
}

impl AnyKernel {
    /// The serialised tag of the variant (`"se_ard"`, `"matern32_ard"`, `"matern52_ard"`,
    /// `"laplace"`, `"additive"`).
    pub fn kind(&self) -> &'static str {
        match self {
            AnyKernel::SeArd(_) => "se_ard",
            AnyKernel::Matern32Ard(_) => "matern32_ard",
            AnyKernel::Matern52Ard(_) => "matern52_ard",
            AnyKernel::Laplace(_) => "laplace",
            AnyKernel::Additive(_) => "additive",
        }
    }

    /// An additive kernel over `groups` with the given components (validated like
    /// [`Additive::new`]).
    pub fn additive(groups: Vec<Vec<usize>>, components: Vec<AnyKernel>) -> Result<Self> {
        Ok(AnyKernel::Additive(Additive::new(groups, components)?))
    }
}

impl From<SeArd> for AnyKernel {
    fn from(k: SeArd) -> Self {
        AnyKernel::SeArd(k)
    }
}

impl From<Matern32Ard> for AnyKernel {
    fn from(k: Matern32Ard) -> Self {
        AnyKernel::Matern32Ard(k)
    }
}

impl From<Matern52Ard> for AnyKernel {
    fn from(k: Matern52Ard) -> Self {
        AnyKernel::Matern52Ard(k)
    }
}

impl From<Laplace> for AnyKernel {
    fn from(k: Laplace) -> Self {
        AnyKernel::Laplace(k)
    }
}

impl From<Additive<AnyKernel>> for AnyKernel {
    fn from(k: Additive<AnyKernel>) -> Self {
        AnyKernel::Additive(k)
    }
}

/// `dispatch!(self, k => expr)` evaluates `expr` with `k` bound to the inner kernel.
macro_rules! dispatch {
    ($self:expr, $k:ident => $e:expr) => {
        match $self {
            AnyKernel::SeArd($k) => $e,
            AnyKernel::Matern32Ard($k) => $e,
            AnyKernel::Matern52Ard($k) => $e,
            AnyKernel::Laplace($k) => $e,
            AnyKernel::Additive($k) => $e,
        }
    };
}

impl Kernel for AnyKernel {
    fn dim(&self) -> usize {
        dispatch!(self, k => k.dim())
    }

    fn eval(&self, a: &[f64], b: &[f64]) -> f64 {
        dispatch!(self, k => k.eval(a, b))
    }

    fn diag(&self, a: &[f64]) -> f64 {
        dispatch!(self, k => k.diag(a))
    }

    fn eval_grad_a(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        dispatch!(self, k => k.eval_grad_a(a, b, grad))
    }

    fn n_params(&self) -> usize {
        dispatch!(self, k => k.n_params())
    }

    fn log_params(&self) -> Vec<f64> {
        dispatch!(self, k => k.log_params())
    }

    fn set_log_params(&mut self, log_params: &[f64]) -> Result<()> {
        dispatch!(self, k => k.set_log_params(log_params))
    }

    fn log_param_bounds(&self) -> Vec<(f64, f64)> {
        dispatch!(self, k => k.log_param_bounds())
    }

    fn param_names(&self) -> Vec<String> {
        dispatch!(self, k => k.param_names())
    }

    fn eval_grad_params(&self, a: &[f64], b: &[f64], grad: &mut [f64]) -> f64 {
        dispatch!(self, k => k.eval_grad_params(a, b, grad))
    }

    fn cross(&self, a: MatRef<'_, f64>, b: MatRef<'_, f64>, out: MatMut<'_, f64>) {
        dispatch!(self, k => k.cross(a, b, out))
    }

    fn gram(&self, x: MatRef<'_, f64>) -> Mat<f64> {
        dispatch!(self, k => k.gram(x))
    }

    fn gram_grad_contract(&self, x: MatRef<'_, f64>, w: MatRef<'_, f64>) -> Vec<f64> {
        dispatch!(self, k => k.gram_grad_contract(x, w))
    }

    fn contract_uses_gram(&self) -> bool {
        dispatch!(self, k => k.contract_uses_gram())
    }

    fn gram_grad_contract_given_gram(
        &self,
        x: MatRef<'_, f64>,
        w_lower: MatRef<'_, f64>,
        gram_lower: MatRef<'_, f64>,
    ) -> Option<Vec<f64>> {
        dispatch!(self, k => k.gram_grad_contract_given_gram(x, w_lower, gram_lower))
    }
}
