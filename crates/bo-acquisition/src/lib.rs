//! # bo-acquisition
//!
//! Bayesian optimisation on top of `gp-core` (thesis ch. 6):
//!
//! - [`objective`]: the [`Objective`] trait every benchmark, simulator task and user experiment
//!   implements, and the unit-cube mapping the BO loop applies to every box (§0);
//! - [`acquisition`]: PI, EI, GP-UCB, EST and MES with analytic gradients, averaged over
//!   hyperparameter samples (§2.1–2.5);
//! - [`max_value`]: samplers of `y*` — exact mean-field inverse CDF, Gumbel (MES-G), random
//!   features (MES-R) (§2.6);
//! - [`additive`]: Add-GP-UCB, Add-EST, Add-MES-G and Add-MES-R per group (§5.1–5.2), wired
//!   into the loop by [`BoConfig::additive`] with structure learning (§5.3);
//! - [`optimize`]: random candidates then bounded L-BFGS (§6.2);
//! - [`bo_loop`]: the ask/tell optimiser with hyperparameter regimes, JSONL log and resumable
//!   serialisable state (§6.1), and the [`run`] driver.
//!
//! - [`entropy`] (cargo feature `entropy-baselines`): the PES and ES baselines of §2.7.

pub mod acquisition;
pub mod additive;
pub mod bo_loop;
#[cfg(feature = "entropy-baselines")]
pub mod entropy;
pub mod error;
pub mod max_value;
pub mod objective;
pub mod optimize;

pub use acquisition::{Acquisition, Ensemble, Marginalised, Score};
pub use bo_loop::{
    run, AdditiveModel, BoConfig, BoOptimizer, BoState, EntropySettings, HyperRegime, Method,
    ProblemSpec, StructureLearning,
};
#[cfg(feature = "entropy-baselines")]
pub use entropy::{Es, EsConfig, Pes, PesConfig};
pub use error::AcqError;
pub use max_value::{ExactCdfSampler, GumbelSampler, MaxValueSampler, MeanFieldCdf, RffMaxSampler};
pub use objective::{check_input, from_unit, to_unit, EvalError, Objective};
pub use optimize::{maximize, AcqOptimizerConfig, Maximum};

/// The names most users need: `use bo_acquisition::prelude::*;`.
pub mod prelude {
    pub use crate::acquisition::{
        ei, est, mes, pi, posterior_mean, ucb, ucb_lambda, Acquisition, Ensemble, Marginalised,
        Score,
    };
    pub use crate::bo_loop::{
        run, AdditiveModel, BoConfig, BoOptimizer, BoState, EntropySettings, EstTarget,
        HyperRegime, Method, ProblemSpec, StructureLearning,
    };
    pub use crate::error::AcqError;
    pub use crate::max_value::{
        ExactCdfSampler, GumbelSampler, MaxValueSampler, MeanFieldCdf, RffMaxSampler, SampleContext,
    };
    pub use crate::objective::{check_input, from_unit, to_unit, EvalError, Objective};
    pub use crate::optimize::{maximize, AcqOptimizerConfig, Maximum};
}
