//! One selection step of the loop: prepare the acquisition (sample `y*`, compute `m̂`, `λ_t`,
//! `θ`) and maximise it (thesis ch. 6 §6.1–6.2).

use super::config::{BoState, EstTarget, Method};
use crate::acquisition::{ei, est, m_hat, mes, pi, ucb, ucb_lambda, Acquisition, Ensemble};
use crate::error::Result;
use crate::max_value::{ExactCdfSampler, MaxValueSampler, MeanFieldCdf, SampleContext};
use crate::optimize::{maximize, maximize_from_candidates, uniform_points};
use faer::Mat;
use gp_core::{ExactGp, SeArd, Surrogate};
use rand_chacha::ChaCha8Rng;

/// The next point (unit cube) for the state's method under `models` (one per hyperparameter
/// sample). `X̂` = `n_candidates` uniform points ∪ recommendations ∪ observed inputs ([C]);
/// the optimiser is seeded with recommendations ∪ observed inputs. For MES-G and exact MES
/// the optimiser's candidate stage is `X̂` itself (scored from the moments the mean-field CDF
/// already holds); the other methods draw `optimizer.n_random` fresh candidates.
pub(super) fn select(
    state: &BoState,
    models: &[ExactGp<SeArd>],
    rng: &mut ChaCha8Rng,
) -> Result<Vec<f64>> {
    let cfg = &state.config;
    let d = state.problem.bounds.len();
    let unit = vec![(0.0, 1.0); d];
    let members: Vec<&dyn Surrogate> = models.iter().map(|m| m as &dyn Surrogate).collect();
    let ensemble = Ensemble::new(members, cfg.mode)?;
    let y_max = state.y.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let seeds: Vec<Vec<f64>> = state
        .recommendations
        .iter()
        .chain(&state.x_unit)
        .cloned()
        .collect();
    let needs_candidates = matches!(
        cfg.method,
        Method::Est(EstTarget::Estimate) | Method::MesGumbel { .. } | Method::MesExact { .. }
    );
    let candidates = if needs_candidates {
        let random = uniform_points(&unit, cfg.n_candidates, rng);
        let n = cfg.n_candidates + seeds.len();
        Mat::from_fn(n, d, |i, j| {
            if i < cfg.n_candidates {
                random[(i, j)]
            } else {
                seeds[i - cfg.n_candidates][j]
            }
        })
    } else {
        Mat::zeros(0, d)
    };
    let x_obs = Mat::from_fn(state.y.len(), d, |i, j| state.x_unit[i][j]);
    let ctx = SampleContext {
        candidates: candidates.as_ref(),
        y_max,
        x_obs: x_obs.as_ref(),
        bounds: &unit,
        mode: cfg.mode,
    };
    let t = state.y.len().saturating_sub(cfg.n_init) + 1;
    let acq: Box<dyn Acquisition + '_> = match cfg.method {
        Method::Ei => Box::new(ei(ensemble, y_max)?),
        Method::Pi => Box::new(pi(ensemble, y_max)?),
        Method::Ucb => Box::new(ucb(ensemble, ucb_lambda(t, d, &cfg.ucb)?)?),
        Method::Est(EstTarget::Known(theta)) => {
            let thetas = vec![theta; ensemble.len()];
            Box::new(est(ensemble, &thetas)?)
        }
        Method::Est(EstTarget::Estimate) => {
            let thetas = (0..ensemble.len())
                .map(|i| {
                    m_hat(
                        &MeanFieldCdf::from_member(&ensemble, i, candidates.as_ref())?,
                        y_max,
                        &cfg.m_hat,
                    )
                })
                .collect::<Result<Vec<f64>>>()?;
            Box::new(est(ensemble, &thetas)?)
        }
        Method::MesGumbel { k } | Method::MesExact { k } => {
            // One prediction over X̂ serves both the max-value samples and the optimiser's
            // candidate stage: X̂ (n_candidates uniform points ∪ recommendations ∪ observed
            // inputs) *is* the candidate set, scored from the same moments.
            let exact = ExactCdfSampler {
                floor_epsilon: Some(cfg.gumbel.epsilon),
                ..Default::default()
            };
            let mut samples = Vec::with_capacity(ensemble.len());
            let mut moments = Vec::with_capacity(ensemble.len());
            for i in 0..ensemble.len() {
                let cdf = MeanFieldCdf::from_member(&ensemble, i, candidates.as_ref())?;
                samples.push(match cfg.method {
                    Method::MesGumbel { .. } => cfg.gumbel.sample_cdf(&cdf, y_max, k, rng)?,
                    _ => exact.sample_cdf(&cdf, y_max, k, rng)?,
                });
                moments.push(cdf.into_parts());
            }
            let acq = mes(ensemble, samples)?;
            let top = cfg.optimizer.n_local_starts.max(1);
            let values = acq.values_top_from_moments(&moments, top)?;
            return Ok(maximize_from_candidates(
                &acq,
                &unit,
                candidates.as_ref(),
                &values,
                &cfg.optimizer,
            )?
            .x);
        }
        Method::MesRff { k } => {
            let s = models
                .iter()
                .map(|m| cfg.rff.sample(m, &ctx, k, rng))
                .collect::<Result<Vec<_>>>()?;
            Box::new(mes(ensemble, s)?)
        }
        #[cfg(feature = "entropy-baselines")]
        Method::Pes { k } => {
            use crate::entropy::{Pes, PesConfig};
            let pcfg = PesConfig {
                sampler: crate::max_value::RffMaxSampler {
                    n_features: cfg.entropy.pes_features,
                    ..cfg.rff
                },
                ..PesConfig::default()
            };
            let stars = models
                .iter()
                .map(|m| Pes::sample_x_stars(m, &ctx, k, &pcfg, rng))
                .collect::<Result<Vec<_>>>()?;
            let refs: Vec<&ExactGp<SeArd>> = models.iter().collect();
            Box::new(Pes::new(&refs, stars, y_max, &pcfg)?)
        }
        #[cfg(feature = "entropy-baselines")]
        Method::Es => {
            use crate::entropy::{Es, EsConfig};
            let e = &cfg.entropy;
            let ecfg = EsConfig {
                n_representers: e.es_representers,
                n_pool: e.es_pool,
                n_samples: e.es_samples,
                n_y: e.es_y_nodes,
                ..EsConfig::default()
            };
            let refs: Vec<&ExactGp<SeArd>> = models.iter().collect();
            Box::new(Es::new(&refs, y_max, &unit, &ecfg, rng)?)
        }
        #[cfg(not(feature = "entropy-baselines"))]
        Method::Pes { .. } | Method::Es => {
            return Err(crate::error::AcqError::InvalidArgument {
                what: "BoConfig::method",
                reason: format!(
                    "{:?} needs bo-acquisition's cargo feature `entropy-baselines`",
                    cfg.method
                ),
            })
        }
    };
    Ok(maximize(acq.as_ref(), &unit, &seeds, &cfg.optimizer, rng)?.x)
}
