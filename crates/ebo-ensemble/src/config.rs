//! EBO settings: every hyperparameter of the ch. 8 §3.10 table as a serde value, with the
//! table's presets.

use crate::error::{ensure, Result};
use serde::{Deserialize, Serialize};

/// How the norm inside one group of the leaf kernel is taken (ch. 8 §3.3 back-end 1).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum GroupNorm {
    /// `exp(−Σ_{d∈A_m} k_d |Δ_d|)`: the L1 form of the Lemma (§4), default.
    #[default]
    L1,
    /// `exp(−‖k ⊙ Δ‖₂)` over the group, as the [C] code computes it.
    L2,
}

/// The per-leaf kernel back-end (ch. 8 §3.3, trait `LeafKernel` of §8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum LeafKernel {
    /// `κ = (1/K_g) Σ_m exp(−Σ_{d∈A_m} k_d |Δ_d|)` (or the L2 form of [`GroupNorm`]): the
    /// `L → ∞` limit of the Mondrian-grid TileGP (§4) and the [C] default; `n_layers` unused.
    #[default]
    ExactLaplace,
    /// TileGP with `n_layers` layers of uniform grids of `k_d` cells per unit length with a
    /// random offset ([`crate::tile`]); fixed-`k` kernel: the hat `max(0, 1 − k|Δ|)`.
    TileCoding,
    /// TileGP with `n_layers` layers of `k_d` iid uniform cuts per dimension
    /// ([`crate::tile`]); fixed-`k` kernel `(1 − |Δ|)^k ≈ exp(−k|Δ|)`.
    MondrianGrid,
}

/// How many cut counts a dimension has under a tile back-end (ch. 8 §3.3, §9 item 5).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum CutCounts {
    /// One `k_d` shared by all layers, with the negative-binomial prior ([C], default).
    #[default]
    Shared,
    /// One `k_{di}` per layer (the thesis's model), with the collapsed prior
    /// `Γ(a + |k_d|) / (Π_i k_{di}! (r + L)^{a+|k_d|})`; `L` times the `k` steps. Tile
    /// back-ends only.
    PerLayer,
}

/// The prior weight of the "new group" candidate in the leaf Gibbs step (§9 item 8).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum NewGroupPrior {
    /// `(M − K_g^{¬d})·α`: the exact collapsed conditional (thesis, SKL code), default.
    #[default]
    Collapsed,
    /// `α`, as the EBO code does (parity flag).
    Single,
}

/// How the final batch is chosen from the pooled candidates (§3.7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum FilterKind {
    /// Greedy maximisation of `log det K_X − Σ η` with a lookahead window (default).
    #[default]
    LogDet,
    /// [C] `heuristic`: the best `ceil(B/2)` by η plus uniformly random others.
    Heuristic,
}

/// How the domain is partitioned every iteration.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum PartitionKind {
    /// A fresh data-driven Mondrian tree per iteration (§3.2): EBO.
    #[default]
    Mondrian,
    /// One tree of exactly `max_leaves` leaves drawn once (split weight `len(v)`, data
    /// ignored) and kept for the whole run: the PBO ablation (§3.9).
    Fixed,
}

/// The known (or assumed) maximum `f*` that the acquisition `η = (f* − μ)/σ` targets.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum FStar {
    /// A fixed value (push: 11.073, rover: 5.0, synthetic: the true max).
    Known(f64),
    /// `max y + c · sd(y)` of the observations so far ([C] illustration: `f_max + 5σ_f`, with
    /// the observed max and sd standing in for the function's).
    ObservedMaxPlusSd(f64),
}

/// Every EBO setting (ch. 8 §3.10; common row: `L = 100`, `n_bo = 10`, `top_frac = 0.5`,
/// `n_top = 10`, `opt_n = 1000`, `dim_limit = 3`, `M = D`, 10 Gibbs sweeps).
///
/// [`Default`] is the push 14-D row of the table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct EboConfig {
    /// `B`: batch size per iteration (may be overridden per `ask`).
    pub batch_size: usize,
    /// `N_p`: maximum number of Mondrian leaves.
    pub max_leaves: usize,
    /// `S`: split threshold; a leaf with more than `S` points may be split (§3.2, §9 item 1).
    pub split_threshold: usize,
    /// `ε`: leaf overlap in unit coordinates; points within ε of a cut go to both children.
    pub leaf_overlap: f64,
    /// `α`: Dirichlet concentration of the grouping prior.
    pub alpha: f64,
    /// `β0`: shape of the Gamma prior of the cut rate (`cut_prior` in §9 item 22).
    pub cut_prior_shape: f64,
    /// `β1`: scale of the Gamma prior of the cut rate ([C] convention, §9 item 4).
    pub cut_prior_scale: f64,
    /// `σ`: observation noise standard deviation (noise variance `σ²` in every leaf GP).
    pub noise_sd: f64,
    /// The target value of the acquisition.
    pub f_star: FStar,
    /// `L`: tiling layers of the tile back-ends; the exact Laplace back-end (the `L → ∞`
    /// limit, §4) does not use it.
    pub n_layers: usize,
    /// The per-leaf kernel back-end (default: exact Laplace).
    pub leaf_kernel: LeafKernel,
    /// Norm inside a group of the Laplace kernel.
    pub group_norm: GroupNorm,
    /// Shared or per-layer cut counts of the tile back-ends (default shared).
    pub cut_counts: CutCounts,
    /// `n_bo`: minimum number of candidates per leaf (§3.6).
    pub min_candidates_per_leaf: usize,
    /// `top_frac`: fraction of each block's rows taken from its best points (§3.5).
    pub top_frac: f64,
    /// `n_top`: lookahead of the greedy filter (§3.7).
    pub n_top: usize,
    /// `opt_n`: random points per block in the block-coordinate search (at least `2 n_bo` is
    /// used, §3.5).
    pub opt_n: usize,
    /// L-BFGS-B evaluations per block (finite-difference gradients count).
    pub local_max_evals: usize,
    /// `dim_limit`: largest group size.
    pub dim_limit: usize,
    /// `M`: number of labels (`None`: `D`).
    pub n_labels: Option<usize>,
    /// Gibbs sweeps per leaf per iteration (0: structure and cut rates fixed at `initial_*`).
    pub gibbs_sweeps: usize,
    /// `W`: half-width of the window of cut-rate candidates `k_d − W … k_d + W` (§9 item 7).
    pub k_window: u32,
    /// Smallest cut rate (2).
    pub k_min: u32,
    /// Largest cut rate.
    pub k_max: u32,
    /// Prior weight of a new group in the Gibbs step.
    pub new_group_prior: NewGroupPrior,
    /// Warm-start every leaf from the synchronised `(z, k)` of the previous iteration (the
    /// algorithm, §3.4); `false`: every leaf restarts from a prior draw ([C] parity, §9 item 11).
    pub warm_start: bool,
    /// Standardise `y` inside every leaf (off for parity, §9 item 15).
    pub standardize_y: bool,
    /// Filter variant.
    pub filter: FilterKind,
    /// Partition variant (EBO or PBO).
    pub partition: PartitionKind,
    /// A known grouping `z` to start from (or keep, with `gibbs_sweeps = 0`).
    pub initial_z: Option<Vec<usize>>,
    /// Known cut rates `k` to start from (or keep).
    pub initial_k: Option<Vec<u32>>,
    /// Seed of the run; every random choice derives from it.
    pub seed: u64,
}

impl Default for EboConfig {
    fn default() -> Self {
        Self::push14()
    }
}

impl EboConfig {
    /// Push 14-D row of §3.10: `B = 100`, `S = 150`, `N_p = 200`, `α = 1`, `β = (5, 5)`,
    /// `ε = 0.05`, `σ = 0.1`, `f* = 11.073`.
    pub fn push14() -> Self {
        Self {
            batch_size: 100,
            max_leaves: 200,
            split_threshold: 150,
            leaf_overlap: 0.05,
            alpha: 1.0,
            cut_prior_shape: 5.0,
            cut_prior_scale: 5.0,
            noise_sd: 0.1,
            f_star: FStar::Known(11.073),
            n_layers: 100,
            leaf_kernel: LeafKernel::ExactLaplace,
            group_norm: GroupNorm::L1,
            cut_counts: CutCounts::Shared,
            min_candidates_per_leaf: 10,
            top_frac: 0.5,
            n_top: 10,
            opt_n: 1000,
            local_max_evals: 60,
            dim_limit: 3,
            n_labels: None,
            gibbs_sweeps: 10,
            k_window: 5,
            k_min: 2,
            k_max: 1000,
            new_group_prior: NewGroupPrior::Collapsed,
            warm_start: true,
            standardize_y: false,
            filter: FilterKind::LogDet,
            partition: PartitionKind::Mondrian,
            initial_z: None,
            initial_k: None,
            seed: 0,
        }
    }

    /// Rover 60-D row: `B = 500`, `S = 100`, `N_p = 1000`, `β = (2, 5)`, `ε = 0.01`,
    /// `σ = 0.01`, `f* = 5`.
    pub fn rover60() -> Self {
        Self {
            batch_size: 500,
            max_leaves: 1000,
            split_threshold: 100,
            leaf_overlap: 0.01,
            cut_prior_shape: 2.0,
            cut_prior_scale: 5.0,
            noise_sd: 0.01,
            f_star: FStar::Known(5.0),
            ..Self::push14()
        }
    }

    /// 2-D illustration row (E9): `B = 20`, `S = 20`, `N_p = 50`, `β = (5, 2)`, `ε = 0`,
    /// `σ = 0.1`, `f* = f_max + 5σ_f` (observed stand-ins).
    pub fn illustration2d() -> Self {
        Self {
            batch_size: 20,
            max_leaves: 50,
            split_threshold: 20,
            leaf_overlap: 0.0,
            cut_prior_shape: 5.0,
            cut_prior_scale: 2.0,
            noise_sd: 0.1,
            f_star: FStar::ObservedMaxPlusSd(5.0),
            ..Self::push14()
        }
    }

    /// Gibbs-timing row (E4): `S = 100`, `N_p = 1000`, `β = (5, 2)`, `ε = 0`, `σ = 0.1`.
    pub fn gibbs_timing() -> Self {
        Self {
            max_leaves: 1000,
            split_threshold: 100,
            leaf_overlap: 0.0,
            cut_prior_shape: 5.0,
            cut_prior_scale: 2.0,
            noise_sd: 0.1,
            ..Self::push14()
        }
    }

    /// Synthetic 50-D row (E5): `B = 100`, `S = 100`, `N_p = 1000`, `ε = 0`, `σ = 0.01`,
    /// known `z`, `k` and `f*`, no Gibbs.
    ///
    /// `dim_limit` is raised to the largest known group (the §5.2 functions have groups of up
    /// to 4 dims) so that the known `z` is a valid grouping.
    pub fn synthetic50(z: Vec<usize>, k: Vec<u32>, f_star: f64) -> Self {
        let largest = (0..z.len())
            .map(|l| z.iter().filter(|&&v| v == l).count())
            .max()
            .unwrap_or(0);
        Self {
            dim_limit: largest.max(3),
            batch_size: 100,
            max_leaves: 1000,
            split_threshold: 100,
            leaf_overlap: 0.0,
            noise_sd: 0.01,
            f_star: FStar::Known(f_star),
            gibbs_sweeps: 0,
            initial_z: Some(z),
            initial_k: Some(k),
            ..Self::push14()
        }
    }

    /// The PBO ablation of a configuration (§3.9): one fixed partition of `max_leaves` leaves.
    pub fn pbo(self) -> Self {
        Self {
            partition: PartitionKind::Fixed,
            ..self
        }
    }

    /// `M` for a `d`-dimensional problem.
    pub fn labels(&self, d: usize) -> usize {
        self.n_labels.unwrap_or(d)
    }

    /// Checks every value against its range for a `d`-dimensional problem; the error names the
    /// setting and its value.
    pub fn validate(&self, d: usize) -> Result<()> {
        ensure(d >= 1, "problem dimension", || {
            "0: need at least one input".into()
        })?;
        ensure(self.batch_size >= 1, "EboConfig::batch_size", || {
            "0: a batch needs at least one point".into()
        })?;
        ensure(self.max_leaves >= 1, "EboConfig::max_leaves", || {
            "0: need at least one leaf".into()
        })?;
        ensure(
            self.split_threshold >= 1,
            "EboConfig::split_threshold",
            || "0: S must be at least 1".into(),
        )?;
        ensure(
            self.leaf_overlap.is_finite() && (0.0..0.5).contains(&self.leaf_overlap),
            "EboConfig::leaf_overlap",
            || format!("{} must lie in [0, 0.5)", self.leaf_overlap),
        )?;
        ensure(
            self.alpha.is_finite() && self.alpha > 0.0,
            "EboConfig::alpha",
            || format!("{} must be positive and finite", self.alpha),
        )?;
        for (what, v) in [
            ("EboConfig::cut_prior_shape", self.cut_prior_shape),
            ("EboConfig::cut_prior_scale", self.cut_prior_scale),
            ("EboConfig::noise_sd", self.noise_sd),
        ] {
            ensure(v.is_finite() && v > 0.0, what, || {
                format!("{v} must be positive and finite")
            })?;
        }
        match self.f_star {
            FStar::Known(v) | FStar::ObservedMaxPlusSd(v) => {
                ensure(v.is_finite(), "EboConfig::f_star", || {
                    format!("{v} must be finite")
                })?
            }
        }
        ensure(
            self.min_candidates_per_leaf >= 1,
            "EboConfig::min_candidates_per_leaf",
            || "0: every leaf must propose at least one candidate".into(),
        )?;
        ensure(
            self.top_frac.is_finite() && self.top_frac > 0.0 && self.top_frac <= 1.0,
            "EboConfig::top_frac",
            || format!("{} must lie in (0, 1]", self.top_frac),
        )?;
        ensure(self.opt_n >= 1, "EboConfig::opt_n", || "0".into())?;
        ensure(
            self.local_max_evals >= 1,
            "EboConfig::local_max_evals",
            || "0".into(),
        )?;
        if self.leaf_kernel != LeafKernel::ExactLaplace {
            ensure(self.n_layers >= 1, "EboConfig::n_layers", || {
                "0: a tile back-end needs at least one layer".into()
            })?;
        }
        ensure(
            self.cut_counts == CutCounts::Shared || self.leaf_kernel != LeafKernel::ExactLaplace,
            "EboConfig::cut_counts",
            || "PerLayer needs a tile back-end (ExactLaplace has no layers)".into(),
        )?;
        ensure(self.dim_limit >= 1, "EboConfig::dim_limit", || "0".into())?;
        let m = self.labels(d);
        ensure(m >= 1, "EboConfig::n_labels", || "0".into())?;
        ensure(m * self.dim_limit >= d, "EboConfig::n_labels", || {
            format!(
                "{m} labels of at most {} dims cannot hold {d} dims",
                self.dim_limit
            )
        })?;
        ensure(
            self.k_min >= 1 && self.k_min <= self.k_max,
            "EboConfig::k_min/k_max",
            || {
                format!(
                    "need 1 ≤ k_min ≤ k_max, got {} and {}",
                    self.k_min, self.k_max
                )
            },
        )?;
        if let Some(z) = &self.initial_z {
            crate::sync::check_grouping(z, d, m, self.dim_limit)?;
        }
        if let Some(k) = &self.initial_k {
            ensure(k.len() == d, "EboConfig::initial_k", || {
                format!("has {} entries for {d} dims", k.len())
            })?;
            if let Some(j) = k.iter().position(|&v| v < self.k_min || v > self.k_max) {
                return Err(crate::EboError::InvalidArgument {
                    what: "EboConfig::initial_k",
                    reason: format!("k[{j}] = {} outside [{}, {}]", k[j], self.k_min, self.k_max),
                });
            }
        }
        if self.gibbs_sweeps == 0 {
            ensure(
                self.initial_z.is_some() && self.initial_k.is_some(),
                "EboConfig::gibbs_sweeps",
                || "0 sweeps need a known initial_z and initial_k".into(),
            )?;
        }
        Ok(())
    }
}
