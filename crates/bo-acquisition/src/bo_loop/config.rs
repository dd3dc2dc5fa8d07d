//! Configuration and serialisable state of the BO loop (thesis ch. 6 §6.1, §1.4).

use crate::acquisition::{MHatOptions, UcbParams};
use crate::additive::{AddGumbelSampler, AddRffSampler};
use crate::max_value::{GumbelSampler, RffMaxSampler};
use crate::optimize::AcqOptimizerConfig;
use gp_core::{GibbsOptions, SeArd, StructureHypers, VarianceMode};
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
    /// Predictive entropy search with `k` argmax samples (§2.7; needs the cargo feature
    /// `entropy-baselines`, otherwise [`super::BoOptimizer::new`] returns an error).
    Pes {
        /// Number of `x*` samples.
        k: usize,
    },
    /// Entropy search over representer points (§2.7; needs the cargo feature
    /// `entropy-baselines`).
    Es,
}

impl Method {
    /// Whether this method needs the cargo feature `entropy-baselines`.
    pub fn is_entropy_baseline(&self) -> bool {
        matches!(self, Method::Pes { .. } | Method::Es)
    }
}

/// Settings of the PES and ES baselines (§2.7), used only with the feature `entropy-baselines`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EntropySettings {
    /// Random features of each RFF sample whose argmax is an `x*` of PES (1000).
    pub pes_features: usize,
    /// ES representer points (50).
    pub es_representers: usize,
    /// Uniform pool the representer points are drawn from ∝ EI (1000).
    pub es_pool: usize,
    /// ES joint posterior draws for `p_max` (500).
    pub es_samples: usize,
    /// ES quadrature nodes over `y` (10).
    pub es_y_nodes: usize,
}

impl Default for EntropySettings {
    /// 1000 features; 50 representers from 1000 points, 500 draws, 10 nodes.
    fn default() -> Self {
        Self {
            pes_features: 1000,
            es_representers: 50,
            es_pool: 1000,
            es_samples: 500,
            es_y_nodes: 10,
        }
    }
}

/// How the additive decomposition is obtained (ch. 6 §5.3; P18 for the timing).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum StructureLearning {
    /// The structure and hyperparameters of [`AdditiveModel`] are known and kept (E5).
    Known,
    /// S-gibbs as the [C] MES code runs it: gp-core's alternation of per-group ML-II and
    /// collapsed Gibbs ([`gp_core::learn_structure_and_hypers`]), re-learnt after the initial
    /// design and then after every `every`-th observation, warm-started at the current
    /// structure.
    Gibbs {
        /// Re-learning period in observations (10).
        every: usize,
        /// Alternation rounds (2, [C]).
        rounds: usize,
        /// The Gibbs schedule (gp-core's [C] default).
        gibbs: GibbsOptions,
    },
    /// S-random: the best of `n_candidates` random (structure, hyperparameter) pairs by
    /// marginal likelihood on the observations at the end of the initial design, then fixed
    /// ([`gp_core::learn_structure_random`]; the thesis scores on 500 random points, i.e. an
    /// initial design of 500).
    Random {
        /// Candidates (10⁴ in the thesis).
        n_candidates: usize,
    },
}

/// An additive surrogate for the Add-GP methods (ch. 6 §5): with it, [`Method::Ucb`] is
/// Add-GP-UCB, [`Method::Est`] with [`EstTarget::Estimate`] is Add-EST, [`Method::MesGumbel`]
/// is Add-MES-G, [`Method::MesExact`] is Add-MES-G with exact per-group sampling (P12) and
/// [`Method::MesRff`] is Add-MES-R, each optimised per group with `k` samples per group; the
/// other methods are rejected. The recommendation maximises each component mean.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdditiveModel {
    /// Labels `z_j` of the known or initial structure (group `A_m = {j : z_j = m}`).
    pub z: Vec<usize>,
    /// Its hyperparameters (per-dimension `1/ℓ²`, per-label `s_m²`, `σ_m²`).
    pub hypers: StructureHypers,
    /// How the structure is learnt.
    pub learning: StructureLearning,
    /// Add-MES-G per-group sampler settings.
    pub gumbel: AddGumbelSampler,
    /// Add-MES-R settings.
    pub rff: AddRffSampler,
}

impl AdditiveModel {
    /// A known structure `z` with the SKL component settings of gp-core
    /// ([`StructureHypers::skl`]: `1/ℓ² = 50`, `s² = 5`, noise `1e-4` per group).
    pub fn known(z: Vec<usize>) -> gp_core::Result<Self> {
        let hypers = StructureHypers::skl(z.len())?;
        Ok(Self {
            z,
            hypers,
            learning: StructureLearning::Known,
            gumbel: AddGumbelSampler::default(),
            rff: AddRffSampler::default(),
        })
    }
}

/// The structure in force in a run with an [`AdditiveModel`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedStructure {
    /// Labels.
    pub z: Vec<usize>,
    /// Hyperparameters.
    pub hypers: StructureHypers,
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
    /// PES/ES settings (feature `entropy-baselines`).
    #[serde(default)]
    pub entropy: EntropySettings,
    /// `Some`: an additive surrogate and the Add-GP methods (ch. 6 §5); `None`: one SE-ARD GP.
    #[serde(default)]
    pub additive: Option<AdditiveModel>,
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
            entropy: EntropySettings::default(),
            additive: None,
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
    /// The additive structure in force (runs with [`BoConfig::additive`] only).
    #[serde(default)]
    pub structure: Option<LearnedStructure>,
}
