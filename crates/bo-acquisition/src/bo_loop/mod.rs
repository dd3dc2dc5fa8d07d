//! The BO loop as an ask/tell optimiser (thesis ch. 6 §6.1), usable on any [`Objective`].
//!
//! [`BoOptimizer::ask`] proposes the next input (the initial design first, then the argmax of
//! the configured acquisition), [`BoOptimizer::tell`] records an observation, refreshes the
//! hyperparameters per the [`HyperRegime`] and the recommendation `x̃_t = argmax μ_t`, and
//! appends one JSON line to the log. The model works on the unit cube (§0); asked and told
//! points are in the objective's units. The whole run is a serialisable [`BoState`]; every
//! random choice comes from a ChaCha8 stream keyed by the seed and a counter kept in the state,
//! so a resumed run continues bit for bit like an uninterrupted one.

mod additive;
mod config;
mod select;

pub use config::{
    AdditiveModel, BoConfig, BoState, EntropySettings, EstTarget, Hyper, HyperRegime,
    LearnedStructure, Method, ProblemSpec, StructureLearning,
};

use crate::acquisition::{posterior_mean, Ensemble};
use crate::error::{ensure, AcqError, Result};
use crate::objective::{from_unit, to_unit, Objective};
use crate::optimize::maximize;
use faer::Mat;
use gp_core::fit::{fit_ml2, sample_hyperparameters, HyperPrior, Ml2Options};
use gp_core::{ExactGp, FitOptions, Kernel, SeArd, Surrogate};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::io::Write;
use std::path::PathBuf;
use thiserror::Error;

/// Random-stream purposes (the low 2 bits of the ChaCha stream id).
const STREAM_ASK: u64 = 0;
const STREAM_RECOMMEND: u64 = 1;
const STREAM_HYPERS: u64 = 2;
const STREAM_OBJECTIVE: u64 = 3;

/// One line of the JSONL iteration log.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LogLine {
    /// Number of observations after this one.
    pub n_obs: usize,
    /// The input (objective units).
    pub x: Vec<f64>,
    /// The observation.
    pub y: f64,
    /// Whether `x` was the point last asked.
    pub was_asked: bool,
    /// Best observation so far.
    pub best_y: f64,
    /// The recommendation `x̃_t` (objective units), once past the initial design.
    pub recommendation: Option<Vec<f64>>,
    /// Whether the hyperparameters (with an additive model: the structure and its
    /// hyperparameters) were refreshed after this observation.
    pub hypers_refreshed: bool,
    /// Seconds spent selecting `x` (acquisition preparation + optimisation, §6.4), when it was
    /// selected in this session.
    pub select_time_s: Option<f64>,
}

/// The ask/tell Bayesian optimiser.
#[derive(Debug, Clone)]
pub struct BoOptimizer {
    state: BoState,
    log_path: Option<PathBuf>,
    last_select_time: Option<f64>,
}

fn validate(problem: &ProblemSpec, config: &BoConfig) -> Result<()> {
    let d = problem.bounds.len();
    ensure(d >= 1, "problem bounds", || {
        "the problem has no input dimension".into()
    })?;
    for (j, &(lo, hi)) in problem.bounds.iter().enumerate() {
        ensure(
            lo.is_finite() && hi.is_finite() && lo < hi,
            "problem bounds",
            || {
                if lo == hi {
                    format!("dimension {j} has zero width ([{lo}, {hi}]); drop it or widen it")
                } else {
                    format!("dimension {j} has bounds ({lo}, {hi}); need finite lo < hi")
                }
            },
        )?;
    }
    if config.kernel.dim() != d {
        return Err(AcqError::DimensionMismatch {
            what: "BoConfig::kernel input dimension (problem dimension)",
            expected: d,
            got: config.kernel.dim(),
        });
    }
    ensure(
        config.noise_var.is_finite() && config.noise_var > 0.0,
        "BoConfig::noise_var",
        || format!("{} must be positive and finite", config.noise_var),
    )?;
    ensure(config.n_init >= 1, "BoConfig::n_init", || {
        "need at least one initial point".into()
    })?;
    ensure(config.n_candidates >= 1, "BoConfig::n_candidates", || {
        "must be at least 1".into()
    })?;
    if config.method.is_entropy_baseline() && !cfg!(feature = "entropy-baselines") {
        return Err(AcqError::InvalidArgument {
            what: "BoConfig::method",
            reason: format!(
                "{:?} needs bo-acquisition's cargo feature `entropy-baselines`",
                config.method
            ),
        });
    }
    if let Some(add) = &config.additive {
        additive::validate(config, add, d)?;
    }
    match config.method {
        Method::MesGumbel { k } | Method::MesExact { k } | Method::MesRff { k } => {
            ensure(k >= 1, "MES number of max-value samples K", || {
                "K = 0: need at least one sample".into()
            })?
        }
        Method::Pes { k } => ensure(k >= 1, "PES number of x* samples K", || {
            "K = 0: need at least one sample".into()
        })?,
        Method::Est(EstTarget::Known(t)) => {
            crate::error::ensure_finite("EST known target", t).map(|_| ())?
        }
        _ => {}
    }
    match config.regime {
        HyperRegime::Slice { every, n_samples } => {
            ensure(every >= 1 && n_samples >= 1, "HyperRegime::Slice", || {
                format!("need every ≥ 1 and n_samples ≥ 1, got {every}, {n_samples}")
            })
        }
        _ => Ok(()),
    }
}

impl BoOptimizer {
    /// A fresh run of `config` on `problem`. Errors name a zero-width or non-finite dimension,
    /// a kernel of the wrong dimension, `K = 0`, and other invalid settings.
    pub fn new(problem: ProblemSpec, config: BoConfig) -> Result<Self> {
        validate(&problem, &config)?;
        let hypers = vec![Hyper {
            kernel: config.kernel.clone(),
            noise_var: config.noise_var,
        }];
        Ok(Self {
            state: BoState {
                problem,
                config,
                x_unit: Vec::new(),
                y: Vec::new(),
                pending: None,
                hypers,
                recommendations: Vec::new(),
                asks: 0,
                structure: None,
            },
            log_path: None,
            last_select_time: None,
        })
    }

    /// Resumes a saved state on `problem`; [`AcqError::WrongProblem`] if the state was saved
    /// for another problem (name or bounds differ), and validation errors for a corrupt state.
    pub fn from_state(state: BoState, problem: &ProblemSpec) -> Result<Self> {
        if &state.problem != problem {
            return Err(AcqError::WrongProblem {
                state_problem: format!("{} {:?}", state.problem.name, state.problem.bounds),
                given: format!("{} {:?}", problem.name, problem.bounds),
            });
        }
        validate(problem, &state.config)?;
        let d = problem.bounds.len();
        ensure(state.x_unit.len() == state.y.len(), "BoState data", || {
            format!(
                "{} inputs but {} observations",
                state.x_unit.len(),
                state.y.len()
            )
        })?;
        for x in state
            .x_unit
            .iter()
            .chain(&state.pending)
            .chain(&state.recommendations)
        {
            ensure(
                x.len() == d && x.iter().all(|v| v.is_finite()),
                "BoState point",
                || format!("point {x:?} is not a finite {d}-vector"),
            )?;
        }
        ensure(!state.hypers.is_empty(), "BoState::hypers", || {
            "empty ensemble".into()
        })?;
        if let Some(s) = &state.structure {
            ensure(
                state.config.additive.is_some(),
                "BoState::structure",
                || "a learnt structure in a state without an additive model".into(),
            )?;
            let probe = BoConfig {
                additive: state.config.additive.clone().map(|a| AdditiveModel {
                    z: s.z.clone(),
                    hypers: s.hypers.clone(),
                    ..a
                }),
                ..state.config.clone()
            };
            validate(problem, &probe)?;
        }
        Ok(Self {
            state,
            log_path: None,
            last_select_time: None,
        })
    }

    /// Appends one JSON line per told observation to `path`.
    pub fn with_log(mut self, path: impl Into<PathBuf>) -> Self {
        self.log_path = Some(path.into());
        self
    }

    /// The state (serialise it to checkpoint the run).
    pub fn state(&self) -> &BoState {
        &self.state
    }

    /// Number of observations.
    pub fn n_obs(&self) -> usize {
        self.state.y.len()
    }

    fn bounds(&self) -> &[(f64, f64)] {
        &self.state.problem.bounds
    }

    fn rng(&self, counter: u64, purpose: u64) -> ChaCha8Rng {
        let mut rng = ChaCha8Rng::seed_from_u64(self.state.config.seed);
        rng.set_stream(counter * 4 + purpose);
        rng
    }

    /// The GP of every hyperparameter sample on all data (unit cube).
    fn models(&self) -> Result<Vec<ExactGp<SeArd>>> {
        let d = self.bounds().len();
        let x = Mat::from_fn(self.state.y.len(), d, |i, j| self.state.x_unit[i][j]);
        self.state
            .hypers
            .iter()
            .map(|h| {
                Ok(ExactGp::fit(
                    h.kernel.clone(),
                    x.as_ref(),
                    &self.state.y,
                    h.noise_var,
                    FitOptions::default(),
                )?)
            })
            .collect()
    }

    /// The next input to evaluate (objective units). Asking again before telling returns the
    /// same point, so a crash between ask and tell loses nothing.
    pub fn ask(&mut self) -> Result<Vec<f64>> {
        if let Some(p) = &self.state.pending {
            return Ok(from_unit(self.bounds(), p));
        }
        let mut rng = self.rng(self.state.asks, STREAM_ASK);
        let d = self.bounds().len();
        let start = std::time::Instant::now();
        let u = if self.state.y.len() < self.state.config.n_init {
            let unit = vec![(0.0, 1.0); d];
            let p = crate::optimize::uniform_points(&unit, 1, &mut rng);
            (0..d).map(|j| p[(0, j)]).collect()
        } else if self.state.config.additive.is_some() {
            let model = additive::fit(&self.state)?;
            additive::select(&self.state, &model, &mut rng)?
        } else {
            let models = self.models()?;
            select::select(&self.state, &models, &mut rng)?
        };
        self.last_select_time = Some(start.elapsed().as_secs_f64());
        self.state.pending = Some(u.clone());
        self.state.asks += 1;
        Ok(from_unit(self.bounds(), &u))
    }

    /// Records `y` observed at `x` (objective units). `x` need not be the asked point (an asked
    /// point stays pending until it is told), but it must lie in the box and `y` must be
    /// finite; on error nothing changes.
    pub fn tell(&mut self, x: &[f64], y: f64) -> Result<()> {
        let bounds = self.bounds().to_vec();
        if x.len() != bounds.len() {
            return Err(AcqError::DimensionMismatch {
                what: "told point x",
                expected: bounds.len(),
                got: x.len(),
            });
        }
        for (index, (&value, &(lo, hi))) in x.iter().zip(&bounds).enumerate() {
            if !(value >= lo && value <= hi) {
                return Err(AcqError::OutOfBounds {
                    index,
                    value,
                    lo,
                    hi,
                });
            }
        }
        if !y.is_finite() {
            return Err(AcqError::NonFinite {
                what: "observation y told to the optimiser",
                value: y,
            });
        }
        let asked = self
            .state
            .pending
            .as_ref()
            .is_some_and(|p| from_unit(&bounds, p) == x);
        let u = if asked {
            self.state.pending.take().expect("pending point")
        } else {
            to_unit(&bounds, x)
                .into_iter()
                .map(|v| v.clamp(0.0, 1.0))
                .collect()
        };
        self.state.x_unit.push(u);
        self.state.y.push(y);
        let refreshed = self.refresh_hypers() | self.refresh_structure();
        let recommendation = self.refresh_recommendation();
        let line = LogLine {
            n_obs: self.state.y.len(),
            x: x.to_vec(),
            y,
            was_asked: asked,
            best_y: self.best_observed().map(|b| b.1).unwrap_or(y),
            recommendation,
            hypers_refreshed: refreshed,
            select_time_s: if asked {
                self.last_select_time.take()
            } else {
                None
            },
        };
        self.write_log(&line)
    }

    /// Refreshes the hyperparameters after an observation, per the regime (P18). A failure keeps
    /// the previous hyperparameters (with a `tracing::warn`): the observation is never lost.
    fn refresh_hypers(&mut self) -> bool {
        let cfg = &self.state.config;
        let n = self.state.y.len();
        let due = match cfg.regime {
            HyperRegime::Fixed => false,
            HyperRegime::FitOnce { .. } => n == cfg.n_init,
            HyperRegime::Slice { every, .. } => {
                n == cfg.n_init || (n > cfg.n_init && (n - cfg.n_init) % every == 0)
            }
        };
        if !due {
            return false;
        }
        let d = self.bounds().len();
        let x = Mat::from_fn(n, d, |i, j| self.state.x_unit[i][j]);
        let result: Result<Vec<Hyper>> = match cfg.regime {
            HyperRegime::FitOnce { restarts } => {
                let opts = Ml2Options {
                    restarts,
                    seed: cfg.seed,
                    ..Default::default()
                };
                fit_ml2(
                    cfg.kernel.clone(),
                    x.as_ref(),
                    &self.state.y,
                    cfg.noise_var,
                    FitOptions::default(),
                    &opts,
                )
                .map(|gp| vec![hyper_of(&gp)])
                .map_err(AcqError::from)
            }
            HyperRegime::Slice { n_samples, .. } => {
                let seed = {
                    use rand::RngCore;
                    self.rng(n as u64, STREAM_HYPERS).next_u64()
                };
                sample_hyperparameters(
                    cfg.kernel.clone(),
                    x.as_ref(),
                    &self.state.y,
                    self.state.hypers[0].noise_var,
                    &HyperPrior::default(),
                    n_samples,
                    seed,
                )
                .map(|gps| gps.iter().map(hyper_of).collect())
                .map_err(AcqError::from)
            }
            HyperRegime::Fixed => unreachable!("Fixed is never due"),
        };
        match result {
            Ok(h) => {
                self.state.hypers = h;
                true
            }
            Err(e) => {
                tracing::warn!(error = %e, "hyperparameter refresh failed; keeping the previous ones");
                false
            }
        }
    }

    /// Learns the additive structure when due (§5.3, [`StructureLearning`]); a failure keeps
    /// the previous structure (with a `tracing::warn`): the observation is never lost.
    fn refresh_structure(&mut self) -> bool {
        let n = self.state.y.len();
        if !additive::due(&self.state.config, n) {
            return false;
        }
        let seed = {
            use rand::RngCore;
            self.rng(n as u64, STREAM_HYPERS).next_u64()
        };
        match additive::learn(&self.state, seed) {
            Ok(s) => {
                self.state.structure = Some(s);
                true
            }
            Err(e) => {
                tracing::warn!(error = %e, "structure learning failed; keeping the previous structure");
                false
            }
        }
    }

    /// The additive structure in force (runs with [`BoConfig::additive`] only).
    pub fn structure(&self) -> Option<LearnedStructure> {
        self.state
            .config
            .additive
            .as_ref()
            .map(|_| additive::current(&self.state))
    }

    /// `x̃_t = argmax μ_t` seeded with the previous recommendations (§6.1), once past the
    /// initial design; returns it in objective units.
    fn refresh_recommendation(&mut self) -> Option<Vec<f64>> {
        if self.state.y.len() < self.state.config.n_init {
            return None;
        }
        let mut rng = self.rng(self.state.y.len() as u64, STREAM_RECOMMEND);
        let r = if self.state.config.additive.is_some() {
            additive::fit(&self.state)
                .and_then(|model| additive::recommend(&self.state, &model, &mut rng))
        } else {
            self.recommend_full(&mut rng)
        };
        match r {
            Ok(u) => {
                let x = from_unit(self.bounds(), &u);
                self.state.recommendations.push(u);
                Some(x)
            }
            Err(e) => {
                tracing::warn!(error = %e, "recommendation failed");
                None
            }
        }
    }

    /// `argmax` of the ensemble-averaged posterior mean of the full GP (unit cube).
    fn recommend_full(&self, rng: &mut ChaCha8Rng) -> Result<Vec<f64>> {
        let models = self.models()?;
        let members: Vec<&dyn Surrogate> = models.iter().map(|m| m as &dyn Surrogate).collect();
        let mean = posterior_mean(Ensemble::new(members, self.state.config.mode)?)?;
        let unit = vec![(0.0, 1.0); self.bounds().len()];
        Ok(maximize(
            &mean,
            &unit,
            &self.state.recommendations,
            &self.state.config.optimizer,
            rng,
        )?
        .x)
    }

    fn write_log(&self, line: &LogLine) -> Result<()> {
        let Some(path) = &self.log_path else {
            return Ok(());
        };
        let err = |e: &dyn std::fmt::Display| AcqError::Log {
            path: path.display().to_string(),
            reason: e.to_string(),
        };
        let text = serde_json::to_string(line).map_err(|e| err(&e))?;
        let mut f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)
            .map_err(|e| err(&e))?;
        writeln!(f, "{text}").map_err(|e| err(&e))
    }

    /// The best observation `(x, y)` (objective units).
    pub fn best_observed(&self) -> Option<(Vec<f64>, f64)> {
        let (i, &y) = self
            .state
            .y
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))?;
        Some((from_unit(self.bounds(), &self.state.x_unit[i]), y))
    }

    /// The latest recommendation `x̃ = argmax μ` (objective units).
    pub fn recommendation(&self) -> Option<Vec<f64>> {
        self.state
            .recommendations
            .last()
            .map(|u| from_unit(self.bounds(), u))
    }

    /// Runs `budget` more evaluations of `objective` (noisy observations, `eval_noisy`).
    /// An objective error or a non-finite value stops the run with the point left pending and
    /// every earlier observation kept.
    pub fn run(&mut self, objective: &dyn Objective, budget: usize) -> Result<()> {
        let spec = ProblemSpec::of(objective);
        if spec != self.state.problem {
            return Err(AcqError::WrongProblem {
                state_problem: format!(
                    "{} {:?}",
                    self.state.problem.name, self.state.problem.bounds
                ),
                given: format!("{} {:?}", spec.name, spec.bounds),
            });
        }
        for _ in 0..budget {
            let x = self.ask()?;
            let mut rng = self.rng(self.state.y.len() as u64, STREAM_OBJECTIVE);
            let y = objective.eval_noisy(&x, &mut rng)?;
            if !y.is_finite() {
                return Err(AcqError::NonFinite {
                    what: "objective value (the point stays pending)",
                    value: y,
                });
            }
            self.tell(&x, y)?;
        }
        Ok(())
    }
}

fn hyper_of(gp: &ExactGp<SeArd>) -> Hyper {
    Hyper {
        kernel: gp.kernel().clone(),
        noise_var: gp.model_noise_var(),
    }
}

/// A [`run`] that stopped early: the error and the state with every evaluation made so far.
#[derive(Debug, Clone, Error)]
#[error("BO run stopped after {} observations: {error}", state.y.len())]
pub struct RunFailure {
    /// What stopped the run.
    pub error: AcqError,
    /// The state to resume from.
    pub state: Box<BoState>,
}

/// Runs `budget` evaluations of `config` on `objective` from scratch and returns the final
/// state; on failure the state so far comes back inside the [`RunFailure`].
pub fn run(
    objective: &dyn Objective,
    config: BoConfig,
    budget: usize,
) -> std::result::Result<BoState, RunFailure> {
    let mut opt =
        BoOptimizer::new(ProblemSpec::of(objective), config.clone()).map_err(|error| {
            RunFailure {
                error,
                state: Box::new(BoState {
                    problem: ProblemSpec::of(objective),
                    config,
                    x_unit: vec![],
                    y: vec![],
                    pending: None,
                    hypers: vec![],
                    recommendations: vec![],
                    asks: 0,
                    structure: None,
                }),
            }
        })?;
    match opt.run(objective, budget) {
        Ok(()) => Ok(opt.state),
        Err(error) => Err(RunFailure {
            error,
            state: Box::new(opt.state),
        }),
    }
}
