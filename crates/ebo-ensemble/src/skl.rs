//! Structural kernel learning (SKL, ch. 8 §2) with Add-GP-UCB (§2.3): one additive SE GP on
//! all data whose decomposition `z` is learned by collapsed Gibbs sampling (gp-core's
//! [`learn_structure_gibbs`], the max-likelihood sample, §9 item 24) every `relearn_every`
//! iterations; each group is then maximised independently by
//! `μ^{(m)} + sqrt(β_t^{(m)}) σ^{(m)}` with `β_t^{(m)} = |A_m| log(2t)` for `D ≤ 10` and
//! `|A_m| log(2t)/5` above (§2.3; the thesis gives `D ≥ 20`, we use `/5` for every `D > 10`
//! [I]), and the pieces are concatenated.
//!
//! The decomposition can also come from elsewhere ([`StructureSource`], the §6 E2 arms):
//! fixed (Known / NP / FP), or the best of random prior draws by data likelihood ("partial
//! learning" PL-1 / PL-2). With [`SklConfig::ml2`] the component hyperparameters are re-fitted
//! by per-group ML-II (gp-core [`fit_group_hypers`]) at every re-learning (§6 E3).

use crate::ebo::{BatchOptimizer, Failure};
use crate::error::{check_finite, ensure, EboError, Result};
use crate::rng::{stream, Purpose};
use bo_acquisition::acquisition::UcbScore;
use bo_acquisition::additive::select_per_group;
use bo_acquisition::{from_unit, to_unit, AcqOptimizerConfig};
use faer::Mat;
use gp_core::structure::{
    fit_group_hypers, fit_structure, learn_structure_gibbs, structure_log_likelihood, GibbsOptions,
    GroupMl2Options, StructureHypers,
};
use gp_core::{FitOptions, JitterPolicy, VarianceMode};
use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Gamma};
use serde::{Deserialize, Serialize};

/// SKL settings (ch. 8 §2.2–2.3).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SklConfig {
    /// Re-learn the structure every this many iterations (50 [T]).
    pub relearn_every: usize,
    /// Gibbs settings (default: [`GibbsOptions::skl`], 100 sweeps, 50 burn-in, ≤ 750 points).
    pub gibbs: GibbsOptions,
    /// Component hyperparameters (default: [`StructureHypers::skl`]: `s_m = 5`, `l = 50`,
    /// noise `1e-4` per component).
    pub hypers: StructureHypers,
    /// Uniform random points before the first model.
    pub n_init: usize,
    /// Per-group acquisition optimiser.
    pub acq: AcqOptimizerConfig,
    /// Seed.
    pub seed: u64,
    /// Where `z` comes from at each re-learning (default: Gibbs, i.e. SKL itself).
    #[serde(default)]
    pub source: StructureSource,
    /// `Some`: re-fit the component hyperparameters by per-group ML-II after choosing `z` at
    /// each re-learning (§6 E3 [I]); `None`: keep [`SklConfig::hypers`] (§6 E2, known).
    #[serde(default)]
    pub ml2: Option<Ml2Settings>,
}

/// Where SKL's decomposition comes from (ch. 8 §6 E2 arms).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub enum StructureSource {
    /// Collapsed Gibbs sampling, the max-likelihood visited sample (§2.2, "Gibbs").
    #[default]
    Gibbs,
    /// A fixed labelling, never re-learned: the true `z` (Known), one group (NP) or all
    /// singletons (FP).
    Fixed(Vec<usize>),
    /// "Partial learning": the best of `n` structures drawn from the prior
    /// `θ ~ Dir(α)`, `z_d ~ Cat(θ)` by data likelihood ([`best_random_structure`]); PL-2 uses
    /// `n = 5`, PL-1 `n = `[`gibbs_visits`].
    RandomBest {
        /// Number of prior draws scored.
        n: usize,
    },
}

/// Per-group ML-II settings (gp-core [`GroupMl2Options`] with the [C] bounds).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Ml2Settings {
    /// Random starting points scored before the local run (1000 [C]).
    pub n_random: usize,
    /// Likelihood evaluations of the bounded local run (220 [C]).
    pub max_evals: usize,
}

impl Default for Ml2Settings {
    /// gp-core's [C] defaults: 1000 random points, then ≤ 220 evaluations of L-BFGS-B.
    fn default() -> Self {
        let g = GroupMl2Options::default();
        Self {
            n_random: g.n_random,
            max_evals: g.local.max_evals,
        }
    }
}

/// The number of structures one Gibbs run of `opts` on `d` dimensions samples: one per
/// dimension update, `sweeps · d` (§2.2). PL-1 (§6 E2, thesis §8.5.1: "randomly sample the
/// same number of partitions sampled by Gibbs") scores this many prior draws [I].
pub fn gibbs_visits(opts: &GibbsOptions, d: usize) -> usize {
    opts.sweeps * d
}

/// One draw of `z` from the SKL prior of §2.1: `θ ~ Dir(α·1_M)`, `z_d ~ Cat(θ)` iid for each
/// of the `d` dimensions (`M = n_labels`). Errors on `d = 0`, `n_labels = 0` or a
/// non-positive / non-finite `alpha`.
pub fn draw_prior_structure(
    d: usize,
    n_labels: usize,
    alpha: f64,
    rng: &mut dyn RngCore,
) -> Result<Vec<usize>> {
    ensure(d >= 1 && n_labels >= 1, "prior structure size", || {
        format!("d = {d}, M = {n_labels}: need at least one dimension and one label")
    })?;
    ensure(alpha.is_finite() && alpha > 0.0, "Dirichlet α", || {
        format!("{alpha}: must be positive and finite")
    })?;
    let gamma = Gamma::new(alpha, 1.0).map_err(|e| EboError::InvalidArgument {
        what: "Dirichlet α",
        reason: format!("{alpha}: {e}"),
    })?;
    let theta: Vec<f64> = (0..n_labels).map(|_| gamma.sample(rng)).collect();
    let total: f64 = theta.iter().sum();
    Ok((0..d)
        .map(|_| {
            if !(total > 0.0 && total.is_finite()) {
                // All Gamma draws underflowed (tiny α): every label equally likely.
                return rng.random_range(0..n_labels);
            }
            let mut u = rng.random::<f64>() * total;
            for (m, &w) in theta.iter().enumerate() {
                if u < w {
                    return m;
                }
                u -= w;
            }
            n_labels - 1
        })
        .collect())
}

/// "Partial learning" (§6 E2 PL-1/PL-2): `n` structures from [`draw_prior_structure`]
/// (`M = hypers.n_labels()`, concentration `alpha`), each scored by the data log-likelihood
/// `log p(y | X, z)` of §1.1 (eq. 8.3); returns the best `(z, loglik)`, ties to the earlier
/// draw. Deterministic given `seed`. Errors on `n = 0`, bad data or hyperparameters, and when
/// no draw has a finite likelihood.
pub fn best_random_structure(
    x: faer::MatRef<'_, f64>,
    y: &[f64],
    hypers: &StructureHypers,
    alpha: f64,
    n: usize,
    seed: u64,
) -> Result<(Vec<usize>, f64)> {
    ensure(n >= 1, "number of random structures", || {
        "0: need at least one".into()
    })?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<(Vec<usize>, f64)> = None;
    for _ in 0..n {
        let z = draw_prior_structure(x.ncols(), hypers.n_labels(), alpha, &mut rng)?;
        let ll = structure_log_likelihood(x, y, &z, hypers, JitterPolicy::default())?;
        if ll.is_finite() && best.as_ref().is_none_or(|(_, b)| ll > *b) {
            best = Some((z, ll));
        }
    }
    best.ok_or_else(|| EboError::Numerical {
        what: "best_random_structure",
        reason: format!("none of the {n} random structures has a finite likelihood"),
    })
}

impl SklConfig {
    /// The §2 defaults for a `d`-dimensional problem.
    pub fn new(d: usize) -> Result<Self> {
        Ok(Self {
            relearn_every: 50,
            gibbs: GibbsOptions::skl(),
            hypers: StructureHypers::skl(d)?,
            n_init: 1,
            acq: AcqOptimizerConfig {
                n_random: 1000,
                ..AcqOptimizerConfig::default()
            },
            seed: 0,
            source: StructureSource::Gibbs,
            ml2: None,
        })
    }
}

/// `sqrt(β_t^{(m)})` of §2.3.
pub fn add_ucb_weight(group_size: usize, t: usize, d: usize) -> f64 {
    let b = group_size as f64 * (2.0 * t.max(1) as f64).ln();
    if d <= 10 {
        b.sqrt()
    } else {
        (b / 5.0).sqrt()
    }
}

/// SKL state (serialisable).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SklState {
    /// Settings.
    pub config: SklConfig,
    /// Box (objective units).
    pub bounds: Vec<(f64, f64)>,
    /// Inputs, unit cube.
    pub x: Vec<Vec<f64>>,
    /// Observations.
    pub y: Vec<f64>,
    /// Current structure.
    pub z: Option<Vec<usize>>,
    /// Iterations done (points asked after the initial design).
    pub t: usize,
    /// Failed evaluations.
    pub failures: Vec<Failure>,
    /// Component hyperparameters in force when re-fitted by ML-II (`None`: the configured
    /// [`SklConfig::hypers`]).
    #[serde(default)]
    pub hypers: Option<StructureHypers>,
}

/// SKL + Add-GP-UCB as an ask/tell optimiser (one point per ask). Its checkpoint
/// ([`BatchOptimizer::checkpoint`]) is the [`SklState`]: observations, the decomposition and
/// the hyperparameters in force, and the iteration counter `t`, which keys the random streams
/// (acquisition, Gibbs, ML-II) and the re-learning schedule (every `relearn_every` iterations).
/// A point asked and not yet told is the caller's to tell after a restore.
#[derive(Debug, Clone)]
pub struct SklOptimizer {
    state: SklState,
}

impl SklOptimizer {
    /// A fresh run.
    pub fn new(bounds: Vec<(f64, f64)>, config: SklConfig) -> Result<Self> {
        ensure(
            config.relearn_every >= 1,
            "SklConfig::relearn_every",
            || "0: must be at least 1".into(),
        )?;
        config.hypers.validate(bounds.len())?;
        match &config.source {
            StructureSource::Fixed(z) => {
                ensure(z.len() == bounds.len(), "StructureSource::Fixed", || {
                    format!("{} labels for {} dimensions", z.len(), bounds.len())
                })?;
                let m = config.hypers.n_labels();
                if let Some(bad) = z.iter().find(|&&l| l >= m) {
                    return Err(EboError::InvalidArgument {
                        what: "StructureSource::Fixed",
                        reason: format!("label {bad} but the hyperparameters have {m} labels"),
                    });
                }
            }
            StructureSource::RandomBest { n } => {
                ensure(*n >= 1, "StructureSource::RandomBest", || {
                    "n = 0: need at least one draw".into()
                })?
            }
            StructureSource::Gibbs => {}
        }
        Ok(Self {
            state: SklState {
                config,
                bounds,
                x: Vec::new(),
                y: Vec::new(),
                z: None,
                t: 0,
                failures: Vec::new(),
                hypers: None,
            },
        })
    }

    /// The state.
    pub fn state(&self) -> &SklState {
        &self.state
    }

    /// The component hyperparameters in force (ML-II fitted, else configured).
    pub fn hypers(&self) -> &StructureHypers {
        self.state
            .hypers
            .as_ref()
            .unwrap_or(&self.state.config.hypers)
    }

    /// Learns `z` on the current data from [`SklConfig::source`] (Gibbs: the max-likelihood
    /// sample; fixed; best random draw) under the hyperparameters in force, then, with
    /// [`SklConfig::ml2`], re-fits the hyperparameters for that `z` by per-group ML-II.
    pub fn learn(&mut self) -> Result<Vec<usize>> {
        let d = self.state.bounds.len();
        let n = self.state.y.len();
        let x = Mat::from_fn(n, d, |i, j| self.state.x[i][j]);
        let seed = self.state.config.seed ^ (self.state.t as u64).wrapping_mul(0x9E37);
        let hypers = self.hypers().clone();
        let z = match &self.state.config.source {
            StructureSource::Gibbs => {
                let opts = GibbsOptions {
                    seed,
                    ..self.state.config.gibbs.clone()
                };
                learn_structure_gibbs(x.as_ref(), &self.state.y, &hypers, &opts)?.best_z
            }
            StructureSource::Fixed(z) => z.clone(),
            StructureSource::RandomBest { n } => {
                best_random_structure(
                    x.as_ref(),
                    &self.state.y,
                    &hypers,
                    self.state.config.gibbs.alpha,
                    *n,
                    seed,
                )?
                .0
            }
        };
        if let Some(ml2) = self.state.config.ml2 {
            let mut opts = GroupMl2Options {
                n_random: ml2.n_random,
                seed: seed ^ 0x5151,
                ..GroupMl2Options::default()
            };
            opts.local.max_evals = ml2.max_evals;
            let fit = fit_group_hypers(x.as_ref(), &self.state.y, &z, &hypers, &opts)?;
            self.state.hypers = Some(fit.hypers);
        }
        self.state.z = Some(z.clone());
        Ok(z)
    }

    fn next_point(&mut self) -> Result<Vec<f64>> {
        let d = self.state.bounds.len();
        let cfg = self.state.config.clone();
        let mut rng = stream(cfg.seed, self.state.t as u64, 0, Purpose::Baseline);
        if self.state.y.len() < cfg.n_init {
            return Ok((0..d).map(|_| rng.random()).collect());
        }
        self.state.t += 1;
        let t = self.state.t;
        if self.state.z.is_none() || (t - 1) % cfg.relearn_every == 0 {
            self.learn()?;
        }
        let z = self.state.z.clone().expect("learned");
        let n = self.state.y.len();
        let x = Mat::from_fn(n, d, |i, j| self.state.x[i][j]);
        let gp = fit_structure(
            x.as_ref(),
            &self.state.y,
            &z,
            self.hypers(),
            FitOptions::default(),
        )?;
        let rules = gp_core::AdditiveSurrogate::groups(&gp)
            .iter()
            .map(|g| UcbScore {
                lambda: add_ucb_weight(g.len(), t, d),
            })
            .collect();
        Ok(select_per_group(
            &gp,
            rules,
            VarianceMode::Noisy,
            x.as_ref(),
            &cfg.acq,
            &mut rng,
        )?)
    }
}

impl BatchOptimizer for SklOptimizer {
    /// One point (SKL is sequential): `n` must be 1.
    fn ask(&mut self, n: usize) -> Result<Vec<Vec<f64>>> {
        ensure(n == 1, "batch size", || {
            format!("{n}: SKL + Add-GP-UCB proposes one point per iteration")
        })?;
        let u = self.next_point()?;
        Ok(vec![from_unit(&self.state.bounds, &u)])
    }

    fn tell(&mut self, x: &[f64], y: f64) -> Result<()> {
        if x.len() != self.state.bounds.len() {
            return Err(EboError::DimensionMismatch {
                what: "told point",
                expected: self.state.bounds.len(),
                got: x.len(),
            });
        }
        check_finite("told point x", x)?;
        check_finite("observation y", &[y])?;
        self.state.x.push(
            to_unit(&self.state.bounds, x)
                .into_iter()
                .map(|v| v.clamp(0.0, 1.0))
                .collect(),
        );
        self.state.y.push(y);
        Ok(())
    }

    fn tell_failure(&mut self, x: &[f64], reason: &str) -> Result<()> {
        tracing::warn!(reason, "SKL evaluation failed; point kept as a failure");
        self.state.failures.push(Failure {
            x: x.to_vec(),
            iteration: self.state.t as u64,
            reason: reason.into(),
        });
        Ok(())
    }

    fn n_obs(&self) -> usize {
        self.state.y.len()
    }

    fn best(&self) -> Option<(Vec<f64>, f64)> {
        crate::baselines::best_of(&self.state.bounds, &self.state.x, &self.state.y)
    }

    /// Writes the [`SklState`] as JSON (temporary file and rename).
    fn checkpoint(&self, path: &std::path::Path) -> Result<bool> {
        crate::ebo::write_checkpoint(path, &self.state).map(|()| true)
    }

    /// Replaces the state by the checkpoint at `path` if it was written with this
    /// configuration and bounds ([`EboError::CheckpointMismatch`] names the first differing
    /// field otherwise, and nothing changes).
    fn restore(&mut self, path: &std::path::Path) -> Result<bool> {
        let saved: SklState = crate::ebo::read_checkpoint(path, "an SKL")?;
        let s = &self.state;
        crate::ebo::check_same_run(&saved.config, &s.config, &saved.bounds, &s.bounds)?;
        crate::baselines::check_restored("SKL checkpoint", &saved.bounds, &saved.x, &saved.y)?;
        if let Some(z) = &saved.z {
            ensure(z.len() == saved.bounds.len(), "SKL checkpoint", || {
                format!("{} labels for {} dimensions", z.len(), saved.bounds.len())
            })?;
        }
        if let Some(h) = &saved.hypers {
            h.validate(saved.bounds.len())?;
        }
        self.state = saved;
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Under `θ ~ Dir(α, α)`, `P(z_0 = z_1) = E[θ_0² + θ_1²] = (α + 1)/(2α + 1)`: 2/3 for
    /// `α = 1`, → 1/2 for large `α` (Monte Carlo, 20 000 draws, 4-sd tolerance).
    #[test]
    fn prior_draws_match_the_dirichlet_categorical_pair_probability() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for alpha in [1.0, 50.0] {
            let n = 20_000;
            let same = (0..n)
                .filter(|_| {
                    let z = draw_prior_structure(2, 2, alpha, &mut rng).unwrap();
                    assert!(z.iter().all(|&l| l < 2));
                    z[0] == z[1]
                })
                .count() as f64
                / n as f64;
            let p = (alpha + 1.0) / (2.0 * alpha + 1.0);
            let tol = 4.0 * (p * (1.0 - p) / n as f64).sqrt();
            assert!((same - p).abs() < tol, "α = {alpha}: {same} vs {p}");
        }
        assert!(draw_prior_structure(3, 3, 0.0, &mut rng).is_err());
        assert!(draw_prior_structure(0, 3, 1.0, &mut rng).is_err());
    }

    fn data(n: usize, d: usize, seed: u64) -> (Mat<f64>, Vec<f64>) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x = Mat::from_fn(n, d, |_, _| rng.random::<f64>());
        // f = g(x0, x1) + h(x2): a true 2-group structure in 3-D.
        let y = (0..n)
            .map(|i| {
                (-8.0 * ((x[(i, 0)] - 0.3).powi(2) + (x[(i, 1)] - 0.6).powi(2))).exp() * 2.0
                    + (6.0 * x[(i, 2)]).sin()
            })
            .collect();
        (x, y)
    }

    /// The partial-learning pick is the arg-max of the directly recomputed likelihoods of the
    /// same prior draws.
    #[test]
    fn best_random_structure_is_the_max_likelihood_draw() {
        let (x, y) = data(40, 3, 1);
        let h = StructureHypers::skl(3).unwrap();
        let (z, ll) = best_random_structure(x.as_ref(), &y, &h, 1.0, 12, 9).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let mut lls = Vec::new();
        for _ in 0..12 {
            let zi = draw_prior_structure(3, 3, 1.0, &mut rng).unwrap();
            lls.push((
                structure_log_likelihood(x.as_ref(), &y, &zi, &h, JitterPolicy::default()).unwrap(),
                zi,
            ));
        }
        let max = lls.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(ll, max);
        let direct =
            structure_log_likelihood(x.as_ref(), &y, &z, &h, JitterPolicy::default()).unwrap();
        assert_eq!(ll, direct);
        assert!(best_random_structure(x.as_ref(), &y, &h, 1.0, 0, 9).is_err());
    }

    /// A fixed structure is kept through re-learning; ML-II then raises the likelihood of that
    /// structure above the configured hyperparameters' (an optimiser that starts from them).
    #[test]
    fn fixed_structure_with_ml2_keeps_z_and_improves_the_likelihood() {
        let (x, y) = data(30, 3, 2);
        let mut cfg = SklConfig::new(3).unwrap();
        let z = vec![0, 0, 1];
        cfg.source = StructureSource::Fixed(z.clone());
        cfg.ml2 = Some(Ml2Settings {
            n_random: 50,
            max_evals: 40,
        });
        let mut opt = SklOptimizer::new(vec![(0.0, 1.0); 3], cfg.clone()).unwrap();
        for i in 0..30 {
            let xi: Vec<f64> = (0..3).map(|j| x[(i, j)]).collect();
            opt.tell(&xi, y[i]).unwrap();
        }
        assert_eq!(opt.learn().unwrap(), z);
        let before =
            structure_log_likelihood(x.as_ref(), &y, &z, &cfg.hypers, JitterPolicy::default())
                .unwrap();
        let after =
            structure_log_likelihood(x.as_ref(), &y, &z, opt.hypers(), JitterPolicy::default())
                .unwrap();
        assert!(after > before, "{after} vs {before}");
        assert_eq!(gibbs_visits(&cfg.gibbs, 3), 300);
        // Bad fixed structures are rejected with the offending size / label.
        let mut bad = cfg.clone();
        bad.source = StructureSource::Fixed(vec![0, 1]);
        assert!(SklOptimizer::new(vec![(0.0, 1.0); 3], bad).is_err());
        let mut bad = cfg;
        bad.source = StructureSource::Fixed(vec![0, 1, 7]);
        let e = SklOptimizer::new(vec![(0.0, 1.0); 3], bad).unwrap_err();
        assert!(e.to_string().contains("label 7"), "{e}");
    }
}
