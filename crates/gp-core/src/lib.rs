//! # gp-core
//!
//! Gaussian processes for the Strong Priors workspace: the model layer under every chapter of
//! *Robot Learning with Strong Priors* (Zi Wang, MIT 2020).
//!
//! - [`kernel`]: covariance functions (SE-ARD, Matérn 3/2 and 5/2, Laplace, additive) with
//!   gradients in `x` and in their log-hyperparameters.
//! - [`surrogate`]: the [`Surrogate`] trait that acquisitions consume.
//! - [`stats`]: normal pdf/cdf/quantile, stable `log Ψ` and inverse Mills ratio.
//!
//! Inputs are `f64`, points are rows of a faer matrix or `&[f64]` slices, and every failure is
//! a [`GpError`] that names the offending value.

pub mod error;
pub mod kernel;
pub mod stats;
pub mod surrogate;

pub use error::{GpError, Result};
pub use kernel::{Kernel, SeArd};
pub use surrogate::{Surrogate, VarianceMode};

/// The names most users need: `use gp_core::prelude::*;`.
pub mod prelude {
    pub use crate::error::{GpError, Result};
    pub use crate::kernel::{Kernel, SeArd};
    pub use crate::surrogate::{Surrogate, VarianceMode};
}
