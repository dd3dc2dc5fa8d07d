//! Add-GP acquisitions for high dimensions (thesis ch. 6 §5): every group `A_m` of an additive
//! model gets its own acquisition on the component posterior `(μ^{(m)}, σ^{(m)})`, is optimised
//! over its own sub-box, and the group parts are concatenated into `x_t` (§5.1; groups do not
//! interact). Add-GP-UCB, Add-EST, Add-MES-G and Add-MES-R differ only in the per-group
//! [`Score`] and how its target/samples are obtained ([`samplers`]).
//!
//! Component variances follow [`VarianceMode`], with the component noise `σ_m²`
//! ([`AdditiveSurrogate::component_noise_var`], §1.5 [C]). One hyperparameter setting
//! (|E| = 1): the thesis' Add-GP experiments learn the structure, not an ensemble.

pub mod samplers;

pub use samplers::{add_est_target, AddGumbelSampler, AddRffSampler, GroupSampler};

use crate::acquisition::{sd_and_activity, sd_for, Acquisition, Score, UcbScore};
use crate::error::{ensure, AcqError, Result};
use crate::optimize::{maximize, AcqOptimizerConfig};
use faer::{Mat, MatRef};
use gp_core::{AdditiveSurrogate, VarianceMode};
use rand::RngCore;

/// Component `m` of an additive surrogate, queried at sub-vectors `x_{A_m}`.
#[derive(Clone, Copy)]
pub struct Component<'a> {
    model: &'a dyn AdditiveSurrogate,
    m: usize,
    mode: VarianceMode,
    noise_var: f64,
}

impl<'a> Component<'a> {
    /// Component `m` of `model` under variance `mode`.
    pub fn new(model: &'a dyn AdditiveSurrogate, m: usize, mode: VarianceMode) -> Result<Self> {
        ensure(m < model.n_groups(), "component index", || {
            format!(
                "component {m} requested but the model has {} groups",
                model.n_groups()
            )
        })?;
        let noise_var = model.component_noise_var(m)?;
        Ok(Self {
            model,
            m,
            mode,
            noise_var,
        })
    }

    /// The group's size `|A_m|`.
    pub fn dim(&self) -> usize {
        self.model.groups()[self.m].len()
    }

    /// The group `A_m`.
    pub fn group(&self) -> &'a [usize] {
        &self.model.groups()[self.m]
    }

    /// `(μ^{(m)}, σ^{(m)})` at every row of `xs_sub`.
    pub fn moments_many(&self, xs_sub: MatRef<'_, f64>) -> Result<(Vec<f64>, Vec<f64>)> {
        let (means, vars) = self.model.predict_component_many(self.m, xs_sub)?;
        let sds = vars
            .iter()
            .map(|&v| sd_for(self.mode, v, self.noise_var))
            .collect();
        Ok((means, sds))
    }

    fn moments_grad(
        &self,
        x_sub: &[f64],
        dmean: &mut [f64],
        dsd: &mut [f64],
    ) -> Result<(f64, f64)> {
        let (mean, latent) = self
            .model
            .predict_component_grad(self.m, x_sub, dmean, dsd)?;
        // Where a variance floor is active σ no longer follows the latent variance.
        let (sd, active) = sd_and_activity(self.mode, latent, self.noise_var);
        let scale = if active { 0.5 / sd } else { 0.0 };
        for g in dsd.iter_mut() {
            *g *= scale;
        }
        Ok((mean, sd))
    }
}

/// A per-group acquisition `h(μ^{(m)}(x_{A_m}), σ^{(m)}(x_{A_m}))` over the group's sub-box.
pub struct ComponentAcquisition<'a, R: Score> {
    /// The component.
    pub component: Component<'a>,
    /// The rule (UCB weight, EST target, MES samples).
    pub rule: R,
}

impl<R: Score> Acquisition for ComponentAcquisition<'_, R> {
    fn dim(&self) -> usize {
        self.component.dim()
    }

    fn value(&self, x: &[f64]) -> Result<f64> {
        let (mean, latent) = self
            .component
            .model
            .predict_component(self.component.m, x)?;
        let sd = sd_for(self.component.mode, latent, self.component.noise_var);
        Ok(self.rule.score(mean, sd).0)
    }

    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        if grad.len() != self.dim() {
            return Err(AcqError::DimensionMismatch {
                what: "component acquisition gradient buffer",
                expected: self.dim(),
                got: grad.len(),
            });
        }
        let mut dsd = vec![0.0; self.dim()];
        let (mean, sd) = self.component.moments_grad(x, grad, &mut dsd)?;
        let (h, h_mean, h_sd) = self.rule.score(mean, sd);
        for (g, s) in grad.iter_mut().zip(&dsd) {
            *g = h_mean * *g + h_sd * s;
        }
        Ok(h)
    }

    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        let (means, sds) = self.component.moments_many(xs)?;
        Ok(means
            .iter()
            .zip(&sds)
            .map(|(&m, &s)| self.rule.score(m, s).0)
            .collect())
    }
}

/// Add-GP-UCB's weight for group `m` at iteration `t ≥ 1`: `sqrt(β_t^{(m)})` with
/// `β_t^{(m)} = |A_m| log(2t)/5` (Kandasamy et al., ch. 6 §5.2).
pub fn add_ucb_lambda(group_size: usize, t: usize) -> Result<f64> {
    ensure(group_size >= 1 && t >= 1, "add_ucb_lambda", || {
        format!("need |A_m| ≥ 1 and t ≥ 1, got {group_size}, {t}")
    })?;
    Ok((group_size as f64 * (2.0 * t as f64).ln() / 5.0).sqrt())
}

/// Add-GP-UCB rules for every group at iteration `t`.
pub fn add_ucb_rules(model: &dyn AdditiveSurrogate, t: usize) -> Result<Vec<UcbScore>> {
    model
        .groups()
        .iter()
        .map(|g| {
            Ok(UcbScore {
                lambda: add_ucb_lambda(g.len(), t)?,
            })
        })
        .collect()
}

/// Rows of `x` (n×d) restricted to the columns of `group`.
pub fn project_rows(x: MatRef<'_, f64>, group: &[usize]) -> Mat<f64> {
    Mat::from_fn(x.nrows(), group.len(), |i, j| x[(i, group[j])])
}

/// Maximises each group's acquisition over its unit sub-box `[0,1]^{|A_m|}` (seeded with the
/// observed sub-inputs `x_obs[:, A_m]`) and concatenates the parts (ch. 6 §5.1).
pub fn select_per_group<R: Score>(
    model: &dyn AdditiveSurrogate,
    rules: Vec<R>,
    mode: VarianceMode,
    x_obs: MatRef<'_, f64>,
    cfg: &AcqOptimizerConfig,
    rng: &mut dyn RngCore,
) -> Result<Vec<f64>> {
    if rules.len() != model.n_groups() {
        return Err(AcqError::DimensionMismatch {
            what: "one rule per group",
            expected: model.n_groups(),
            got: rules.len(),
        });
    }
    let mut x = vec![0.0; model.dim()];
    for (m, rule) in rules.into_iter().enumerate() {
        let component = Component::new(model, m, mode)?;
        let group = component.group();
        let sub = project_rows(x_obs, group);
        let seeds: Vec<Vec<f64>> = (0..sub.nrows())
            .map(|i| (0..sub.ncols()).map(|j| sub[(i, j)]).collect())
            .collect();
        let acq = ComponentAcquisition { component, rule };
        let best = maximize(&acq, &vec![(0.0, 1.0); group.len()], &seeds, cfg, rng)?;
        for (j, &dim) in group.iter().enumerate() {
            x[dim] = best.x[j];
        }
    }
    Ok(x)
}

#[cfg(test)]
mod tests;
