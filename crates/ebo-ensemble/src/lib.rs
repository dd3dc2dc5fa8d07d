//! # ebo-ensemble
//!
//! Scaling Bayesian optimisation to tens of thousands of observations (thesis ch. 8):
//!
//! - [`ebo`]: Ensemble Bayesian Optimization (§3) as an ask/tell [`BatchOptimizer`] with a
//!   serde checkpoint: [`mondrian`] partitions (§3.2), per-leaf additive GPs (exact Laplace,
//!   [`laplace`], or TileGP, [`tile`]) with the joint Gibbs sampler over grouping and cut rates
//!   ([`gibbs`], §3.3–3.4), the block-coordinate acquisition ([`acquisition`], §3.5), quotas
//!   ([`budget`], §3.6), the log-det batch filter ([`filter`], §3.7) and the synchronisation of
//!   `(z, k)` ([`sync`], §3.8); PBO (§3.9) is [`EboConfig::pbo`].
//! - [`executor`]: leaf workers on rayon (results independent of the thread count); with the
//!   `mpi` feature, `mpi_exec` runs them across MPI ranks.
//! - [`config`]: every hyperparameter of the §3.10 table.
//! - [`skl`]: structural kernel learning with Add-GP-UCB (§2); [`baselines`]: CEM and TuRBO-1
//!   (§7); [`svgp`]: the sparse variational GP and the BO-SVI / BO-Add-SVI baselines (§7).
//! - [`EboOptimizer::run_logged`] writes the JSONL run history ([`HistoryRecord`]).
//! - [`tile`]: the sparse TileGP back-ends of §3.3 (`TileCoding`, `MondrianGrid`), chosen by
//!   [`EboConfig::leaf_kernel`]; the exact Laplace back-end (their `L → ∞` limit) is the default.
//!
//! Everything works on the unit cube; asked and told points are in the objective's units.
//!
//! Cut counts: one `k_d` shared by all layers by default ([C]); per-layer counts `k_{di}` (the
//! thesis' model, tile back-ends only) are [`CutCounts::PerLayer`] (§9 item 5).

#![warn(missing_docs)]

pub mod acquisition;
pub mod baselines;
pub mod budget;
pub mod config;
/// The CPU clocks, re-exported from gp-core where they live (every crate of the workspace
/// times its cost studies with them).
pub use gp_core::cpu_time;
pub mod ebo;
pub mod error;
pub mod executor;
pub mod filter;
pub mod gibbs;
pub mod laplace;
pub mod leaf;
pub mod mondrian;
#[cfg(feature = "mpi")]
pub mod mpi_exec;
pub mod rng;
pub mod skl;
pub mod sobol;
pub mod svgp;
pub mod sync;
pub mod tile;

pub use baselines::{Cem, CemConfig, Turbo, TurboConfig};
pub use config::{
    CutCounts, EboConfig, FStar, FilterKind, GroupNorm, LeafKernel, NewGroupPrior, PartitionKind,
};
pub use ebo::{
    BatchOptimizer, EboOptimizer, EboState, Failure, HistoryRecord, IterationTimings, PendingBatch,
};
pub use error::{EboError, Result};
pub use executor::{simulated_makespan, Executor, Local};
pub use leaf::{leaf_worker, LeafResult, LeafTask};
pub use skl::{SklConfig, SklOptimizer};
pub use svgp::{Svgp, SviConfig, SviOptimizer};
