//! Per-group max-value samplers and targets for Add-MES and Add-EST (thesis ch. 6 §2.4 "Add-EST",
//! §5.2, pitfall P12).

use super::{project_rows, Component};
use crate::acquisition::{m_hat, Acquisition, MHatOptions};
use crate::error::{ensure, Result};
use crate::max_value::{GumbelFit, MeanFieldCdf, RffSampleFn};
use crate::optimize::{maximize, AcqOptimizerConfig};
use faer::{Mat, MatRef};
use gp_core::{AdditiveGp, Kernel, RandomFourierFeatures, RffForm, RffPosterior, SpectralKernel};
use rand::{Rng, RngCore};
use serde::{Deserialize, Serialize};

/// The mean-field CDF of component `component` over the sub-box candidates `xs_sub`.
pub fn component_cdf(component: &Component<'_>, xs_sub: MatRef<'_, f64>) -> Result<MeanFieldCdf> {
    let (means, sds) = component.moments_many(xs_sub)?;
    MeanFieldCdf::new(means, sds)
}

/// Add-EST's per-group target (ch. 6 §2.4, [C]): start at `m_0 = max μ^{(m)}` over `X̂_m` and
/// lower it until `log F̂(m_0) ≤ −7` (halve it while `> 0.01`, else `m_0 ← 2m_0 − 0.05`), then
/// [`m_hat`] from there.
pub fn add_est_target(cdf: &MeanFieldCdf, opts: &MHatOptions) -> Result<f64> {
    let mut m0 = cdf.max_mean();
    let mut steps = 0;
    while cdf.log_cdf(m0) > -7.0 {
        m0 = if m0 > 0.01 { 0.5 * m0 } else { 2.0 * m0 - 0.05 };
        steps += 1;
        ensure(steps <= 10_000, "Add-EST m_0", || {
            "could not lower m_0 to log F̂ ≤ −7".into()
        })?;
    }
    m_hat(cdf, m0, opts)
}

/// How Add-MES-G draws each group's samples (P12).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum GroupSampler {
    /// The Gumbel fit of the component mean-field CDF (the thesis).
    #[default]
    Gumbel,
    /// Exact inverse-CDF sampling (what [C] does for `K ≤ 10`).
    ExactCdf,
}

/// The Add-MES-G sampler for one group (ch. 6 §5.2, [C] bracketing).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AddGumbelSampler {
    /// Gumbel (thesis) or exact (code).
    pub sampler: GroupSampler,
    /// `|F̂(z) − r|` tolerance of the quartile bisection (0.1, [C]).
    pub quantile_tol: f64,
    /// Grid points bracketing the quartiles (100).
    pub grid: usize,
    /// Cap on bracket moves (60, P14).
    pub max_doublings: usize,
}

impl Default for AddGumbelSampler {
    /// Gumbel, tolerance 0.1, 100 grid points, 60 bracket moves.
    fn default() -> Self {
        Self {
            sampler: GroupSampler::Gumbel,
            quantile_tol: 0.1,
            grid: 100,
            max_doublings: 60,
        }
    }
}

fn open_uniform(rng: &mut dyn RngCore) -> f64 {
    loop {
        let u: f64 = rng.random();
        if u > 0.0 {
            return u;
        }
    }
}

impl AddGumbelSampler {
    /// `k ≥ 1` samples of `max f^{(m)}` from the component CDF, floored at
    /// `max μ^{(m)} + 5σ_m²` ([C], P12); `component_noise_var` is `σ_m²`.
    pub fn sample(
        &self,
        cdf: &MeanFieldCdf,
        component_noise_var: f64,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f64>> {
        crate::max_value::check_k(k)?;
        let max_mu = cdf.max_mean();
        let floor = max_mu + 5.0 * component_noise_var;
        let mut out = match self.sampler {
            GroupSampler::ExactCdf => self.exact(cdf, k, rng)?,
            GroupSampler::Gumbel => match self.fit(cdf)? {
                Some(GumbelFit { a, b }) => (0..k)
                    .map(|_| a - b * (-open_uniform(rng).ln()).ln())
                    .collect(),
                None => (0..k).map(|_| max_mu + 0.1 * rng.random::<f64>()).collect(),
            },
        };
        for v in &mut out {
            *v = v.max(floor);
        }
        Ok(out)
    }

    fn exact(&self, cdf: &MeanFieldCdf, k: usize, rng: &mut dyn RngCore) -> Result<Vec<f64>> {
        (0..k)
            .map(|_| cdf.quantile(open_uniform(rng), 1e-6))
            .collect()
    }

    /// The [C] bracketing: `left = max μ` lowered while `F̂(left) > 0.1`, `right = max(μ + 5σ)`
    /// widened until `F̂ ≥ 0.95`; `None` when no grid point has `F̂ ∈ (0.05, 0.95)` or a bracket
    /// cannot be found (then samples are `max μ + U(0, 0.1)`).
    pub fn fit(&self, cdf: &MeanFieldCdf) -> Result<Option<GumbelFit>> {
        ensure(
            self.grid >= 2 && self.quantile_tol > 0.0,
            "AddGumbelSampler",
            || format!("{self:?}"),
        )?;
        let mut left = cdf.max_mean();
        let mut moves = 0;
        while cdf.cdf(left) > 0.1 {
            left = if left > 0.01 {
                0.5 * left
            } else {
                2.0 * left - 0.05
            };
            moves += 1;
            if moves > self.max_doublings {
                return Ok(None);
            }
        }
        let mut right = cdf.max_upper(5.0).max(left + cdf.max_sd());
        moves = 0;
        while cdf.cdf(right) < 0.95 {
            right = 2.0 * right - left;
            moves += 1;
            if moves > self.max_doublings {
                return Ok(None);
            }
        }
        let n = self.grid;
        let zs: Vec<f64> = (0..n)
            .map(|i| left + (right - left) * i as f64 / (n - 1) as f64)
            .collect();
        let fs: Vec<f64> = zs.iter().map(|&z| cdf.cdf(z)).collect();
        if !fs.iter().any(|&f| f > 0.05 && f < 0.95) {
            return Ok(None);
        }
        let mut q = [0.0; 2];
        for (slot, r) in q.iter_mut().zip([0.25, 0.75]) {
            let i = fs.iter().position(|&f| f >= r).unwrap_or(n - 1).max(1);
            let (mut lo, mut hi) = (zs[i - 1], zs[i]);
            let mut mid = 0.5 * (lo + hi);
            for _ in 0..200 {
                let f = cdf.cdf(mid);
                if (f - r).abs() < self.quantile_tol {
                    break;
                }
                if f < r {
                    lo = mid;
                } else {
                    hi = mid;
                }
                mid = 0.5 * (lo + hi);
            }
            *slot = mid;
        }
        let b = (q[1] - q[0]) / (4f64.ln().ln() - (4.0f64 / 3.0).ln().ln());
        if !(b > 0.0 && b.is_finite()) {
            return Ok(None);
        }
        Ok(Some(GumbelFit {
            a: q[0] + b * 4f64.ln().ln(),
            b,
        }))
    }
}

/// A component sample `f̃^{(m)}` as a function of the sub-vector `x_{A_m}` (for maximisation on
/// the group's sub-box).
struct ComponentSampleFn<'a> {
    f: &'a RffSampleFn,
    m: usize,
    group: &'a [usize],
    d: usize,
}

impl ComponentSampleFn<'_> {
    fn embed(&self, x_sub: &[f64]) -> Vec<f64> {
        let mut x = vec![0.0; self.d];
        for (&j, &v) in self.group.iter().zip(x_sub) {
            x[j] = v;
        }
        x
    }
}

impl Acquisition for ComponentSampleFn<'_> {
    fn dim(&self) -> usize {
        self.group.len()
    }

    fn value(&self, x_sub: &[f64]) -> Result<f64> {
        Ok(self.f.scaling().scale
            * self
                .f
                .sample()
                .component_value(self.m, &self.embed(x_sub))?)
    }

    fn value_grad(&self, x_sub: &[f64], grad: &mut [f64]) -> Result<f64> {
        let mut full = vec![0.0; self.d];
        let v = self
            .f
            .sample()
            .component_value_grad(self.m, &self.embed(x_sub), &mut full)?;
        for (g, &j) in grad.iter_mut().zip(self.group) {
            *g = self.f.scaling().scale * full[j];
        }
        Ok(self.f.scaling().scale * v)
    }

    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        let mut full = Mat::zeros(xs.nrows(), self.d);
        for (c, &j) in self.group.iter().enumerate() {
            for i in 0..xs.nrows() {
                full[(i, j)] = xs[(i, c)];
            }
        }
        let v = self
            .f
            .sample()
            .component_value_many(self.m, full.as_ref())?;
        Ok(v.into_iter().map(|y| self.f.scaling().scale * y).collect())
    }
}

/// The Add-MES-R sampler (ch. 6 §5.2): per sample, one RFF model of the whole additive GP
/// (`n_features_total` features split evenly over the groups, noise `Σ_m σ_m²`), weights drawn
/// jointly once, and every component sample maximised on its sub-box (seeded with the observed
/// sub-inputs). No ε-floor, as [C].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AddRffSampler {
    /// Total random features `D_total` (10 000, [C]).
    pub n_features_total: usize,
    /// How to maximise each component sample.
    pub optimizer: AcqOptimizerConfig,
}

impl Default for AddRffSampler {
    /// `D_total = 10 000`, the §6.2 optimiser.
    fn default() -> Self {
        Self {
            n_features_total: 10_000,
            optimizer: AcqOptimizerConfig::default(),
        }
    }
}

impl AddRffSampler {
    /// `samples[m]` = `k ≥ 1` samples of `max f^{(m)}` for every group `m`.
    pub fn sample<K: Kernel + SpectralKernel>(
        &self,
        gp: &AdditiveGp<K>,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<Vec<f64>>> {
        crate::max_value::check_k(k)?;
        let exact = gp.exact();
        let scaling = exact.scaling();
        let y_model: Vec<f64> = exact.y().iter().map(|&y| scaling.to_model(y)).collect();
        let groups = gp.groups().to_vec();
        let mut out = vec![Vec::with_capacity(k); groups.len()];
        for _ in 0..k {
            let features =
                RandomFourierFeatures::from_additive(gp.kernel(), self.n_features_total, rng)?;
            let post = RffPosterior::new(
                features,
                exact.x(),
                &y_model,
                exact.model_noise_var(),
                RffForm::Auto,
            )?;
            let f = RffSampleFn::new(post.sample(rng), scaling);
            for (m, group) in groups.iter().enumerate() {
                let sub = project_rows(exact.x(), group);
                let seeds: Vec<Vec<f64>> = (0..sub.nrows())
                    .map(|i| (0..sub.ncols()).map(|j| sub[(i, j)]).collect())
                    .collect();
                let comp = ComponentSampleFn {
                    f: &f,
                    m,
                    group,
                    d: exact.dim(),
                };
                let best = maximize(
                    &comp,
                    &vec![(0.0, 1.0); group.len()],
                    &seeds,
                    &self.optimizer,
                    rng,
                )?;
                out[m].push(best.value);
            }
        }
        Ok(out)
    }
}
