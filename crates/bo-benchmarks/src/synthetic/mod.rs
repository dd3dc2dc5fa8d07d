//! Synthetic test functions of thesis ch. 6 §7 (spec `ch6-max-value-bo.md` §7) and the
//! GP-prior generators of ch. 6 §7 / ch. 8 §5.1–5.2, each an [`Objective`] in **maximisation**
//! form (a function published as a minimisation is negated, and so is its optimum).
//!
//! * closed forms with published optima: [`Branin`], [`Hartmann3`], [`Hartmann6`],
//!   [`Eggholder`], [`Shekel`] (4-D, `m ∈ {5, 7, 10}`), [`Michalewicz`] (`d ∈ {2, 5, 10}`);
//! * random functions with an optimum found exactly (grid + local refinement, per group for
//!   additive draws): [`GpPriorDraw`] and [`AdditiveGpDraw`].
//!
//! Every function evaluates on its own box (ch. 6 §10 P7: the BO loop maps it to the unit cube
//! with [`bo_acquisition::from_unit`]) and takes an optional Gaussian observation noise standard
//! deviation `noise_std`, applied only by [`Objective::eval_noisy`].

mod additive_draw;
mod branin;
mod eggholder;
mod gp_draw;
mod grid;
mod hartmann;
mod michalewicz;
mod shekel;

pub use additive_draw::{
    draw_groups, AdditiveDrawConfig, AdditiveGpDraw, ComponentKernel, ComponentMax, GroupRule,
    SupportDiag,
};
pub use branin::Branin;
pub use eggholder::Eggholder;
pub use gp_draw::{GpDrawConfig, GpPriorDraw};
pub use grid::MaxSearch;
pub use hartmann::{Hartmann3, Hartmann6};
pub use michalewicz::Michalewicz;
pub use shekel::Shekel;

use bo_acquisition::objective::Objective;
use rand::RngCore;
use rand_distr::{Distribution, StandardNormal};
use thiserror::Error;

/// The synthetic functions: `use bo_benchmarks::synthetic::prelude::*;`.
pub mod prelude {
    pub use super::{
        AdditiveDrawConfig, AdditiveGpDraw, Branin, ComponentKernel, Eggholder, GpDrawConfig,
        GpPriorDraw, GroupRule, Hartmann3, Hartmann6, MaxSearch, Michalewicz, Shekel, SupportDiag,
        SyntheticError,
    };
    pub use bo_acquisition::objective::{EvalError, Objective};
}

/// Why a synthetic function could not be built.
#[derive(Debug, Error)]
pub enum SyntheticError {
    /// A parameter is outside its allowed set or range.
    #[error("{what} = {value} is invalid: {reason}")]
    InvalidParameter {
        /// The parameter.
        what: &'static str,
        /// Its value, formatted.
        value: String,
        /// What is allowed.
        reason: &'static str,
    },
    /// The GP machinery failed (e.g. a Gram matrix that is not positive definite).
    #[error("gp-core: {0}")]
    Gp(#[from] gp_core::GpError),
}

/// Checks an observation noise standard deviation: finite and `≥ 0`.
pub(crate) fn check_noise_std(noise_std: f64) -> Result<f64, SyntheticError> {
    if noise_std.is_finite() && noise_std >= 0.0 {
        Ok(noise_std)
    } else {
        Err(SyntheticError::InvalidParameter {
            what: "noise_std",
            value: noise_std.to_string(),
            reason: "must be finite and non-negative",
        })
    }
}

/// `f(x) + noise_std · ε`, `ε ~ N(0, 1)` drawn from `rng` (no draw when `noise_std = 0`, so a
/// noise-free function leaves the caller's stream untouched).
pub(crate) fn noisy(
    obj: &(impl Objective + ?Sized),
    noise_std: f64,
    x: &[f64],
    rng: &mut dyn RngCore,
) -> Result<f64, bo_acquisition::EvalError> {
    let f = obj.eval(x)?;
    if noise_std == 0.0 {
        return Ok(f);
    }
    let eps: f64 = StandardNormal.sample(rng);
    Ok(f + noise_std * eps)
}

/// Implements the [`Objective`] methods shared by every closed-form function of this module:
/// a struct with a `noise_std: f64` field, inherent `value(&self, x) -> f64` (maximisation
/// form), `box_bounds()`, `known_optimum()` and `known_optimizer()`.
macro_rules! closed_form_objective {
    ($ty:ty) => {
        impl bo_acquisition::objective::Objective for $ty {
            fn name(&self) -> &str {
                self.name_str()
            }
            fn dim(&self) -> usize {
                self.box_bounds().len()
            }
            fn bounds(&self) -> Vec<(f64, f64)> {
                self.box_bounds()
            }
            fn eval(&self, x: &[f64]) -> Result<f64, bo_acquisition::EvalError> {
                bo_acquisition::objective::check_input(self, x)?;
                Ok(self.value(x))
            }
            fn eval_noisy(
                &self,
                x: &[f64],
                rng: &mut dyn rand::RngCore,
            ) -> Result<f64, bo_acquisition::EvalError> {
                crate::synthetic::noisy(self, self.noise_std, x, rng)
            }
            fn optimum(&self) -> Option<f64> {
                Some(self.known_optimum())
            }
            fn optimizer(&self) -> Option<Vec<f64>> {
                Some(self.known_optimizer())
            }
        }
    };
}
pub(crate) use closed_form_objective;
