//! Configuration and serialisable state of the BO loop (thesis ch. 6 §6.1, §1.4).

use crate::acquisition::{MHatOptions, UcbParams};
use crate::max_value::{GumbelSampler, RffMaxSampler};
use crate::optimize::AcqOptimizerConfig;
use gp_core::{SeArd, VarianceMode};
use serde::{Deserialize, Serialize};

/// Where EST takes its target `θ` (ch. 6 §2.4).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum EstTarget {
    /// The estimate `m̂` of §2.4, one per hyperparameter sample.
    Estimate,
    /// A known optimum `f*` or upper bound.
    Known(f64),
}

/// The acquisition a loop uses.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Method {
    /// Expected improvement over the best noisy observation (§2.2).
    Ei,
    /// Probability of improvement over `max y + σ` (§2.1).
    Pi,
    /// GP-UCB with the continuous-domain `λ_t` of §2.3.
    Ucb,
    /// EST (§2.4).
    Est(EstTarget),
    /// MES with `k` Gumbel samples per hyperparameter sample (MES-G, §2.6(c)).
    MesGumbel {
        /// `K`.
        k: usize,
    },
    /// MES with `k` exact mean-field samples (§2.6(b)).
    MesExact {
        /// `K`.
        k: usize,
    },
    /// MES with `k` random-feature posterior maxima (MES-R, §2.6(d)).
    MesRff {
        /// `K`.
        k: usize,
    },
}

/// How the GP hyperparameters are set (ch. 6 §1.4; P18 for the refresh timing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum HyperRegime {
    /// H-fixed: `BoConfig::kernel` and `noise_var` throughout.
    Fixed,
    /// H-once: ML-II (gp-core `fit_ml2`, `restarts` random restarts) on the initial design,
    /// right after its last observation, then kept fixed. (The thesis fits on 1000 extra random
    /// evaluations; a caller who can afford them fits beforehand and uses `Fixed`.)
    FitOnce {
        /// Random restarts of ML-II.
        restarts: usize,
    },
    /// H-slice: `n_samples` hyperparameter samples (gp-core H-slice protocol) refreshed after
    /// observing `y_t` whenever `t mod every == 0` ([C], P18), and once after the initial
    /// design; the acquisition averages over them (§2.5).
    Slice {
        /// Refresh period in BO iterations (10).
        every: usize,
        /// `|E|` (10).
        n_samples: usize,
    },
}

/// Everything that defines a BO run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoConfig {
    /// The acquisition.
    pub method: Method,
    /// SE-ARD kernel on the unit cube (hyperparameters for `Fixed`, start for the others).
    pub kernel: SeArd,
    /// Noise variance (units of `y²`; fixed, or the start of learning).
    pub noise_var: f64,
    /// Hyperparameter regime.
    pub regime: HyperRegime,
    /// Uniform random initial design size (≥ 1).
    pub n_init: usize,
    /// Seed of every random choice of the run.
    pub seed: u64,
    /// Noisy (default, [C]) or latent predictive variance (P2).
    pub mode: VarianceMode,
    /// Uniform candidates in `X̂` for the mean-field CDF and `m̂` (10 000, [C]).
    pub n_candidates: usize,
    /// The acquisition optimiser (§6.2).
    pub optimizer: AcqOptimizerConfig,
    /// GP-UCB constants.
    pub ucb: UcbParams,
    /// `m̂` integration.
    pub m_hat: MHatOptions,
    /// MES-G settings.
    pub gumbel: GumbelSampler,
    /// MES-R settings.
    pub rff: RffMaxSampler,
}

impl BoConfig {
    /// Defaults for dimension `d`: SE-ARD with `s² = 1`, `ℓ = 0.3` (the H-slice start),
    /// noise `1e-4`, H-fixed, 2 initial points (§8 uses per-experiment sizes), seed 0.
    pub fn new(method: Method, d: usize) -> Self {
        Self {
            method,
            kernel: SeArd::isotropic(1.0, 0.3, d.max(1)).expect("valid default kernel"),
            noise_var: 1e-4,
            regime: HyperRegime::Fixed,
            n_init: 2,
            seed: 0,
            mode: VarianceMode::Noisy,
            n_candidates: 10_000,
            optimizer: AcqOptimizerConfig::default(),
            ucb: UcbParams::default(),
            m_hat: MHatOptions::default(),
            gumbel: GumbelSampler::default(),
            rff: RffMaxSampler::default(),
        }
    }
}

/// What identifies a problem, checked when a state is resumed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProblemSpec {
    /// The objective's name.
    pub name: String,
    /// Its box in its own units.
    pub bounds: Vec<(f64, f64)>,
}

impl ProblemSpec {
    /// The spec of an [`crate::Objective`].
    pub fn of(obj: &(impl crate::Objective + ?Sized)) -> Self {
        Self {
            name: obj.name().to_string(),
            bounds: obj.bounds(),
        }
    }
}

/// One hyperparameter setting `η`: kernel and noise variance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hyper {
    /// The kernel.
    pub kernel: SeArd,
    /// Noise variance.
    pub noise_var: f64,
}

/// The whole state of a run: serialise it (serde) and [`super::BoOptimizer::from_state`] carries
/// on exactly where it stopped, including a point asked but not yet told.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BoState {
    /// The problem this state belongs to.
    pub problem: ProblemSpec,
    /// The configuration.
    pub config: BoConfig,
    /// Observed inputs on the unit cube.
    pub x_unit: Vec<Vec<f64>>,
    /// Observations.
    pub y: Vec<f64>,
    /// A point asked but not told yet (unit cube).
    pub pending: Option<Vec<f64>>,
    /// The hyperparameter ensemble in force.
    pub hypers: Vec<Hyper>,
    /// Recommendations `x̃_t = argmax μ_t` so far (unit cube).
    pub recommendations: Vec<Vec<f64>>,
    /// Number of `ask` calls that produced a new point (the random-stream counter).
    pub asks: u64,
}
