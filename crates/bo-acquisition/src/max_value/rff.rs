//! MES-R: max-values of random-feature posterior function samples (thesis ch. 6 §2.6(d)).

use super::{check_k, MaxValueSampler, SampleContext};
use crate::acquisition::Acquisition;
use crate::error::{ensure, Result};
use crate::optimize::{maximize, AcqOptimizerConfig};
use faer::MatRef;
use gp_core::exact::OutputScaling;
use gp_core::{
    ExactGp, Kernel, RandomFourierFeatures, RffForm, RffPosterior, RffSample, SpectralKernel,
};
use rand::RngCore;
use serde::{Deserialize, Serialize};

/// A posterior function sample in the units of `y`: `offset + scale · f̃(x)`, with `f̃` an
/// [`RffSample`] in the GP's model units. An [`Acquisition`] so that the §6.2 optimiser can
/// maximise it with its analytic gradient.
#[derive(Debug, Clone)]
pub struct RffSampleFn {
    /// The sample in model units.
    pub sample: RffSample,
    /// The GP's output scaling (identity unless standardising).
    pub scaling: OutputScaling,
}

impl Acquisition for RffSampleFn {
    fn dim(&self) -> usize {
        self.sample.dim()
    }

    fn value(&self, x: &[f64]) -> Result<f64> {
        Ok(self.scaling.mean + self.scaling.scale * self.sample.value(x)?)
    }

    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        let v = self.sample.value_grad(x, grad)?;
        for g in grad.iter_mut() {
            *g *= self.scaling.scale;
        }
        Ok(self.scaling.mean + self.scaling.scale * v)
    }

    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        let mut v = self.sample.value_many(xs)?;
        for y in &mut v {
            *y = self.scaling.mean + self.scaling.scale * *y;
        }
        Ok(v)
    }
}

/// The MES-R sampler (ch. 6 §2.6(d)): per sample, a fresh RFF basis of `n_features` features
/// (1000, [C]), weights from the RFF posterior (§1.6), `max f̃` by the acquisition optimiser
/// seeded with the observed inputs, and `y* = max(max f̃, y_max + ε)` (`ε = 0.1`, [C]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RffMaxSampler {
    /// Random features per sample `D` (1000).
    pub n_features: usize,
    /// Floor `y* ≥ y_max + ε` (0.1).
    pub epsilon: f64,
    /// How to maximise each sample (§6.2 settings by default).
    pub optimizer: AcqOptimizerConfig,
    /// Primal/dual weight posterior (auto: dual when `n < D`).
    pub form: RffForm,
}

impl Default for RffMaxSampler {
    /// `D = 1000`, `ε = 0.1`, the §6.2 optimiser, automatic form.
    fn default() -> Self {
        Self {
            n_features: 1000,
            epsilon: 0.1,
            optimizer: AcqOptimizerConfig::default(),
            form: RffForm::Auto,
        }
    }
}

impl RffMaxSampler {
    /// One posterior function sample of `gp` on a fresh basis, in the units of `y`.
    pub fn draw_function<K: Kernel + SpectralKernel>(
        &self,
        gp: &ExactGp<K>,
        rng: &mut dyn RngCore,
    ) -> Result<RffSampleFn> {
        ensure(self.n_features >= 1, "RffMaxSampler::n_features", || {
            "must be at least 1".into()
        })?;
        let features = RandomFourierFeatures::from_kernel(gp.kernel(), self.n_features, rng)?;
        let scaling = gp.scaling();
        let y_model: Vec<f64> = gp.y().iter().map(|&y| scaling.to_model(y)).collect();
        let post = RffPosterior::new(features, gp.x(), &y_model, gp.model_noise_var(), self.form)?;
        Ok(RffSampleFn {
            sample: post.sample(rng),
            scaling,
        })
    }
}

impl<K: Kernel + SpectralKernel> MaxValueSampler<ExactGp<K>> for RffMaxSampler {
    fn sample(
        &self,
        model: &ExactGp<K>,
        ctx: &SampleContext<'_>,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f64>> {
        check_k(k)?;
        ensure(
            self.epsilon.is_finite() && self.epsilon >= 0.0,
            "RffMaxSampler::epsilon",
            || format!("{} must be finite and ≥ 0", self.epsilon),
        )?;
        let seeds: Vec<Vec<f64>> = (0..ctx.x_obs.nrows())
            .map(|i| (0..ctx.x_obs.ncols()).map(|j| ctx.x_obs[(i, j)]).collect())
            .collect();
        (0..k)
            .map(|_| {
                let f = self.draw_function(model, rng)?;
                let m = maximize(&f, ctx.bounds, &seeds, &self.optimizer, rng)?;
                Ok(m.value.max(ctx.y_max + self.epsilon))
            })
            .collect()
    }
}
