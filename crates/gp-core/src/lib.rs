//! # gp-core
//!
//! Gaussian processes for the Strong Priors workspace: the model layer under every chapter of
//! *Robot Learning with Strong Priors* (Zi Wang, MIT 2020).
//!
//! - [`kernel`]: covariance functions (SE-ARD, Matérn 3/2 and 5/2, Laplace, additive) with
//!   gradients in `x` and in their log-hyperparameters.
//! - [`cholesky`], [`exact`]: jittered Cholesky with O(n²) append, and the exact GP
//!   ([`ExactGp`]: posterior, batched prediction, marginal likelihood and its gradient).
//! - [`feature_gp`], [`rff`]: Bayesian linear regression over any feature map ([`FeatureGp`]),
//!   random Fourier features (plain and additive) and RFF posterior function samples.
//! - [`surrogate`]: the [`Surrogate`] trait that acquisitions consume (and
//!   [`AdditiveSurrogate`] for per-group component posteriors).
//! - [`additive`], [`structure`]: the additive GP with component posteriors ([`AdditiveGp`]) and
//!   learning its decomposition (collapsed Gibbs, the ML-II alternation, random search).
//! - [`optim`], [`slice`], [`fit`]: projected L-BFGS(-B) with multi-start, slice sampling,
//!   and hyperparameter learning (ML-II [`fit_ml2`], the H-slice protocol
//!   [`sample_hyperparameters`]).
//! - [`stats`]: normal pdf/cdf/quantile, stable `log Ψ` and inverse Mills ratio.
//!
//! Inputs are `f64`, points are rows of a faer matrix or `&[f64]` slices, and every failure is
//! a [`GpError`] that names the offending value.

pub mod additive;
pub mod cholesky;
pub mod cpu_time;
pub mod error;
pub mod exact;
pub mod feature_gp;
pub mod fit;
pub mod kernel;
pub mod optim;
pub mod rff;
pub mod slice;
pub mod stats;
pub mod structure;
pub mod surrogate;
pub mod vexp;

pub use additive::AdditiveGp;
pub use cholesky::{cholesky_append, cholesky_with_jitter, JitterPolicy};
pub use error::{GpError, Result};
pub use exact::{lml_and_grad_at, ExactGp, ExactGpState, FitOptions, OutputScaling};
pub use feature_gp::{FeatureGp, FeatureMap};
pub use fit::{
    fit_ml2, sample_hyperparameters, sample_hyperparameters_with, HyperPrior, Ml2Options,
};
pub use kernel::{Additive, AnyKernel, Kernel, Laplace, Matern32Ard, Matern52Ard, SeArd};
pub use optim::{
    minimize_bounded, minimize_bounded_value_first, multistart, LbfgsbOptions, OptResult,
};
pub use rff::{
    sample_posterior_rff, RandomFourierFeatures, RffForm, RffPosterior, RffSample, SpectralDensity,
    SpectralKernel,
};
pub use slice::slice_sample;
pub use structure::{
    fit_structure, learn_structure_and_hypers, learn_structure_gibbs, learn_structure_random,
    GibbsOptions, NewGroupWeight, StructureBounds, StructureHypers,
};
pub use surrogate::{AdditiveSurrogate, Surrogate, VarianceMode};

/// The names most users need: `use gp_core::prelude::*;`.
pub mod prelude {
    pub use crate::additive::AdditiveGp;
    pub use crate::cholesky::JitterPolicy;
    pub use crate::error::{GpError, Result};
    pub use crate::exact::{lml_and_grad_at, ExactGp, FitOptions};
    pub use crate::feature_gp::{FeatureGp, FeatureMap};
    pub use crate::fit::{fit_ml2, sample_hyperparameters, HyperPrior, Ml2Options};
    pub use crate::kernel::{
        Additive, AnyKernel, Kernel, Laplace, Matern32Ard, Matern52Ard, SeArd,
    };
    pub use crate::optim::{
        minimize_bounded, minimize_bounded_value_first, LbfgsbOptions, OptResult,
    };
    pub use crate::rff::{
        sample_posterior_rff, RandomFourierFeatures, RffForm, RffPosterior, RffSample,
        SpectralDensity, SpectralKernel,
    };
    pub use crate::structure::{
        fit_structure, learn_structure_and_hypers, learn_structure_gibbs, learn_structure_random,
        GibbsOptions, NewGroupWeight, StructureBounds, StructureHypers,
    };
    pub use crate::surrogate::{AdditiveSurrogate, Surrogate, VarianceMode};
}
