//! Structural kernel learning (SKL, ch. 8 §2) with Add-GP-UCB (§2.3): one additive SE GP on
//! all data whose decomposition `z` is learned by collapsed Gibbs sampling (gp-core's
//! [`learn_structure_gibbs`], the max-likelihood sample, §9 item 24) every `relearn_every`
//! iterations; each group is then maximised independently by
//! `μ^{(m)} + sqrt(β_t^{(m)}) σ^{(m)}` with `β_t^{(m)} = |A_m| log(2t)` for `D ≤ 10` and
//! `|A_m| log(2t)/5` above (§2.3; the thesis gives `D ≥ 20`, we use `/5` for every `D > 10`
//! [I]), and the pieces are concatenated.

use crate::ebo::{BatchOptimizer, Failure};
use crate::error::{check_finite, ensure, EboError, Result};
use crate::rng::{stream, Purpose};
use bo_acquisition::acquisition::UcbScore;
use bo_acquisition::additive::select_per_group;
use bo_acquisition::{from_unit, to_unit, AcqOptimizerConfig};
use faer::Mat;
use gp_core::structure::{fit_structure, learn_structure_gibbs, GibbsOptions, StructureHypers};
use gp_core::{FitOptions, VarianceMode};
use rand::Rng;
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
}

/// SKL + Add-GP-UCB as an ask/tell optimiser (one point per ask).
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
        Ok(Self {
            state: SklState {
                config,
                bounds,
                x: Vec::new(),
                y: Vec::new(),
                z: None,
                t: 0,
                failures: Vec::new(),
            },
        })
    }

    /// The state.
    pub fn state(&self) -> &SklState {
        &self.state
    }

    /// Learns `z` on the current data (max-likelihood Gibbs sample).
    pub fn learn(&mut self) -> Result<Vec<usize>> {
        let d = self.state.bounds.len();
        let n = self.state.y.len();
        let x = Mat::from_fn(n, d, |i, j| self.state.x[i][j]);
        let opts = GibbsOptions {
            seed: self.state.config.seed ^ (self.state.t as u64).wrapping_mul(0x9E37),
            ..self.state.config.gibbs.clone()
        };
        let r = learn_structure_gibbs(x.as_ref(), &self.state.y, &self.state.config.hypers, &opts)?;
        self.state.z = Some(r.best_z.clone());
        Ok(r.best_z)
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
            &cfg.hypers,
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
}
