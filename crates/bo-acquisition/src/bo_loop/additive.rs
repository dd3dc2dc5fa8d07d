//! The Add-GP methods in the loop (thesis ch. 6 §5): the additive surrogate of the structure in
//! force, per-group selection for Add-GP-UCB / Add-EST / Add-MES-G / Add-MES-R, the per-group
//! recommendation and structure learning (§5.3).

use super::config::{
    AdditiveModel, BoConfig, BoState, EstTarget, LearnedStructure, Method, StructureLearning,
};
use crate::acquisition::{MeanScore, MesScore, TargetScore};
use crate::additive::samplers::component_cdf;
use crate::additive::{
    add_est_target, add_ucb_rules, project_rows, select_per_group, AddGumbelSampler, Component,
    GroupSampler,
};
use crate::error::{ensure, AcqError, Result};
use crate::optimize::uniform_points;
use faer::Mat;
use gp_core::structure::AlternationOptions;
use gp_core::{
    fit_structure, learn_structure_and_hypers, learn_structure_random, AdditiveGp, FitOptions,
    GibbsOptions, SeArd, StructureBounds,
};
use rand_chacha::ChaCha8Rng;

/// Checks an additive configuration against the problem dimension `d`.
pub(super) fn validate(cfg: &BoConfig, add: &AdditiveModel, d: usize) -> Result<()> {
    if add.z.len() != d {
        return Err(AcqError::DimensionMismatch {
            what: "AdditiveModel::z (one label per input dimension)",
            expected: d,
            got: add.z.len(),
        });
    }
    add.hypers.validate(d)?;
    let labels = add.hypers.n_labels();
    if let Some((j, &l)) = add.z.iter().enumerate().find(|(_, &l)| l >= labels) {
        return Err(AcqError::InvalidArgument {
            what: "AdditiveModel::z",
            reason: format!("z[{j}] = {l} but the hyperparameters have {labels} labels"),
        });
    }
    ensure(
        matches!(cfg.regime, super::HyperRegime::Fixed),
        "BoConfig::regime with an additive model",
        || {
            format!(
                "{:?}: the additive model's hyperparameters come from its structure learning; \
                 use HyperRegime::Fixed",
                cfg.regime
            )
        },
    )?;
    match &add.learning {
        StructureLearning::Known => {}
        StructureLearning::Gibbs { every, rounds, .. } => ensure(
            *every >= 1 && *rounds >= 1,
            "StructureLearning::Gibbs",
            || format!("need every ≥ 1 and rounds ≥ 1, got {every}, {rounds}"),
        )?,
        StructureLearning::Random { n_candidates } => {
            ensure(*n_candidates >= 1, "StructureLearning::Random", || {
                "n_candidates = 0: need at least one candidate".into()
            })?
        }
    }
    match cfg.method {
        Method::Ucb
        | Method::Est(EstTarget::Estimate)
        | Method::MesGumbel { .. }
        | Method::MesExact { .. }
        | Method::MesRff { .. } => Ok(()),
        other => Err(AcqError::InvalidArgument {
            what: "BoConfig::method with an additive model",
            reason: format!(
                "{other:?} has no Add-GP variant; use Ucb (Add-GP-UCB), Est(Estimate) (Add-EST), \
                 MesGumbel/MesExact (Add-MES-G) or MesRff (Add-MES-R)"
            ),
        }),
    }
}

/// The structure in force: the learnt one, else the configured one.
pub(super) fn current(state: &BoState) -> LearnedStructure {
    state.structure.clone().unwrap_or_else(|| {
        let add = state
            .config
            .additive
            .as_ref()
            .expect("additive path only with an additive model");
        LearnedStructure {
            z: add.z.clone(),
            hypers: add.hypers.clone(),
        }
    })
}

fn data(state: &BoState) -> Mat<f64> {
    let d = state.problem.bounds.len();
    Mat::from_fn(state.y.len(), d, |i, j| state.x_unit[i][j])
}

/// The additive GP of the structure in force on all data (unit cube).
pub(super) fn fit(state: &BoState) -> Result<AdditiveGp<SeArd>> {
    let s = current(state);
    let x = data(state);
    Ok(fit_structure(
        x.as_ref(),
        &state.y,
        &s.z,
        &s.hypers,
        FitOptions::default(),
    )?)
}

/// Per-group candidates `X̂_m`: `n` uniform points of the group's unit sub-box ∪ the observed
/// sub-inputs ([C], §5.2).
fn group_candidates(x_obs: &Mat<f64>, group: &[usize], n: usize, rng: &mut ChaCha8Rng) -> Mat<f64> {
    let random = uniform_points(&vec![(0.0, 1.0); group.len()], n, rng);
    let sub = project_rows(x_obs.as_ref(), group);
    Mat::from_fn(n + sub.nrows(), group.len(), |i, j| {
        if i < n {
            random[(i, j)]
        } else {
            sub[(i - n, j)]
        }
    })
}

/// The next point (unit cube) by the Add-GP variant of the state's method (§5.1–5.2).
pub(super) fn select(
    state: &BoState,
    model: &AdditiveGp<SeArd>,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<f64>> {
    let cfg = &state.config;
    let add = cfg.additive.as_ref().expect("additive model");
    let x_obs = data(state);
    let mode = cfg.mode;
    let t = state.y.len().saturating_sub(cfg.n_init) + 1;
    let groups = model.groups().to_vec();
    let per_group_cdf = |m: usize, rng: &mut ChaCha8Rng| -> Result<_> {
        let comp = Component::new(model, m, mode)?;
        let cands = group_candidates(&x_obs, &groups[m], cfg.n_candidates, rng);
        component_cdf(&comp, cands.as_ref())
    };
    match cfg.method {
        Method::Ucb => select_per_group(
            model,
            add_ucb_rules(model, t)?,
            mode,
            x_obs.as_ref(),
            &cfg.optimizer,
            rng,
        ),
        Method::Est(EstTarget::Estimate) => {
            let rules = (0..groups.len())
                .map(|m| {
                    let cdf = per_group_cdf(m, rng)?;
                    Ok(TargetScore {
                        theta: add_est_target(&cdf, &cfg.m_hat)?,
                    })
                })
                .collect::<Result<Vec<_>>>()?;
            select_per_group(model, rules, mode, x_obs.as_ref(), &cfg.optimizer, rng)
        }
        Method::MesGumbel { k } | Method::MesExact { k } => {
            let sampler = AddGumbelSampler {
                sampler: if matches!(cfg.method, Method::MesExact { .. }) {
                    GroupSampler::ExactCdf
                } else {
                    add.gumbel.sampler
                },
                ..add.gumbel
            };
            let rules = (0..groups.len())
                .map(|m| {
                    let cdf = per_group_cdf(m, rng)?;
                    let noise = model.component_noise_var(m)?;
                    Ok(MesScore::new(sampler.sample(&cdf, noise, k, rng)?))
                })
                .collect::<Result<Vec<_>>>()?;
            select_per_group(model, rules, mode, x_obs.as_ref(), &cfg.optimizer, rng)
        }
        Method::MesRff { k } => {
            let rules = add
                .rff
                .sample(model, k, rng)?
                .into_iter()
                .map(MesScore::new)
                .collect();
            select_per_group(model, rules, mode, x_obs.as_ref(), &cfg.optimizer, rng)
        }
        other => Err(AcqError::InvalidArgument {
            what: "BoConfig::method with an additive model",
            reason: format!("{other:?} has no Add-GP variant"),
        }),
    }
}

/// The recommendation `x̃ = argmax μ = Σ_m argmax μ^{(m)}` group by group (exact for an additive
/// mean), seeded with the observed inputs and the previous recommendations.
pub(super) fn recommend(
    state: &BoState,
    model: &AdditiveGp<SeArd>,
    rng: &mut ChaCha8Rng,
) -> Result<Vec<f64>> {
    let d = state.problem.bounds.len();
    let seeds: Vec<&Vec<f64>> = state.x_unit.iter().chain(&state.recommendations).collect();
    let x = Mat::from_fn(seeds.len(), d, |i, j| seeds[i][j]);
    let rules = vec![MeanScore; model.n_groups()];
    select_per_group(
        model,
        rules,
        state.config.mode,
        x.as_ref(),
        &state.config.optimizer,
        rng,
    )
}

/// Whether the structure is due for learning after `n` observations.
pub(super) fn due(cfg: &BoConfig, n: usize) -> bool {
    match cfg.additive.as_ref().map(|a| &a.learning) {
        None | Some(StructureLearning::Known) => false,
        Some(StructureLearning::Gibbs { every, .. }) => {
            n == cfg.n_init || (n > cfg.n_init && (n - cfg.n_init) % every == 0)
        }
        Some(StructureLearning::Random { .. }) => n == cfg.n_init,
    }
}

/// Learns the structure on all data (S-gibbs warm-started at the current structure, or
/// S-random), deterministically from `seed`.
pub(super) fn learn(state: &BoState, seed: u64) -> Result<LearnedStructure> {
    let add = state
        .config
        .additive
        .as_ref()
        .expect("additive path only with an additive model");
    let x = data(state);
    let cur = current(state);
    match &add.learning {
        StructureLearning::Known => Ok(cur),
        StructureLearning::Gibbs { rounds, gibbs, .. } => {
            let opts = AlternationOptions {
                rounds: *rounds,
                gibbs: GibbsOptions {
                    initial_z: Some(cur.z.clone()),
                    ..gibbs.clone()
                },
                seed,
                ..AlternationOptions::default()
            };
            let fit = learn_structure_and_hypers(x.as_ref(), &state.y, &cur.hypers, &opts)?;
            Ok(LearnedStructure {
                z: fit.z,
                hypers: fit.hypers,
            })
        }
        StructureLearning::Random { n_candidates } => {
            let r = learn_structure_random(
                x.as_ref(),
                &state.y,
                *n_candidates,
                &StructureBounds::default(),
                seed,
            )?;
            Ok(LearnedStructure {
                z: r.z,
                hypers: r.hypers,
            })
        }
    }
}
