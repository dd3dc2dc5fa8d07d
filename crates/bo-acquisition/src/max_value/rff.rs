//! MES-R: max-values of random-feature posterior function samples (thesis ch. 6 §2.6(d)).

use super::trig;
use super::{check_k, MaxValueSampler, SampleContext};
use crate::acquisition::Acquisition;
use crate::error::{ensure, Result};
use crate::optimize::{maximize, AcqOptimizerConfig, Maximum};
use faer::MatRef;
use gp_core::exact::OutputScaling;
use gp_core::{
    ExactGp, Kernel, RandomFourierFeatures, RffForm, RffPosterior, RffSample, SpectralKernel,
};
use rand::RngCore;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// A posterior function sample in the units of `y`: `offset + scale · f̃(x)`, with `f̃` an
/// [`RffSample`] in the GP's model units. An [`Acquisition`] so that the §6.2 optimiser can
/// maximise it with its analytic gradient.
///
/// Evaluated here rather than through [`RffSample`]'s own methods: per point, the arguments
/// `ω_iᵀx + c_i` of all features, one vectorised `cos` (or `sin/cos`) pass (see `trig`,
/// AVX2 when present) and a dot product with `amp·a` — the same sums as
/// `RffSample::value_many`, in another order (agreement to round-off is tested).
#[derive(Debug, Clone)]
pub struct RffSampleFn {
    /// The sample in model units.
    sample: RffSample,
    /// The GP's output scaling (identity unless standardising).
    scaling: OutputScaling,
    /// The feature map in the evaluators' layout, built once: the L-BFGS stage calls
    /// `value_grad` hundreds of times per sample.
    blocks: Vec<Block>,
}

impl RffSampleFn {
    /// The sample `sample` (model units) reported in the units `scaling` maps to.
    pub fn new(sample: RffSample, scaling: OutputScaling) -> Self {
        let blocks = Self::blocks(&sample);
        Self {
            sample,
            scaling,
            blocks,
        }
    }

    /// The sample in model units.
    pub fn sample(&self) -> &RffSample {
        &self.sample
    }

    /// The GP's output scaling (identity unless standardising).
    pub fn scaling(&self) -> &OutputScaling {
        &self.scaling
    }

    /// The blocks of the feature map as `(dims, ω columns, phases, amp·a)`, the layout the
    /// batched evaluators below loop over.
    fn blocks(sample: &RffSample) -> Vec<Block> {
        let feats = sample.features();
        let w = sample.weights();
        (0..feats.n_groups())
            .map(|m| {
                let omega = feats.frequencies(m);
                let amp = feats.amplitude(m);
                let range = feats.feature_range(m);
                Block {
                    dims: feats.group(m).to_vec(),
                    omega: (0..omega.ncols())
                        .map(|k| omega.col(k).iter().copied().collect())
                        .collect(),
                    phase: feats.phases(m).to_vec(),
                    aw: w[range].iter().map(|a| amp * a).collect(),
                }
            })
            .collect()
    }
}

/// One group's features `amp·a_i cos(ω_iᵀx_A + c_i)`, column-wise (see [`RffSampleFn::blocks`]).
#[derive(Debug, Clone)]
struct Block {
    dims: Vec<usize>,
    omega: Vec<Vec<f64>>,
    phase: Vec<f64>,
    aw: Vec<f64>,
}

impl Block {
    /// `buf[i] = ω_iᵀ x_A + c_i` for a full-length point `x(j)`.
    #[inline(always)]
    fn arguments(&self, x: impl Fn(usize) -> f64, buf: &mut [f64]) {
        buf.copy_from_slice(&self.phase);
        for (col, &dim) in self.omega.iter().zip(&self.dims) {
            let v = x(dim);
            for (b, o) in buf.iter_mut().zip(col) {
                *b += o * v;
            }
        }
    }
}

/// `Σ_i a_i b_i` with four partial sums (vectorises; a fixed order, so deterministic).
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for ((s, a), b) in acc.iter_mut().zip(x).zip(y) {
            *s += a * b;
        }
    }
    let tail: f64 = ra.iter().zip(rb).map(|(x, y)| x * y).sum();
    (acc[0] + acc[1]) + (acc[2] + acc[3]) + tail
}

thread_local! {
    /// Scratch for [`eval_point`]: the arguments, sines and cosines of one block. One buffer
    /// per thread, so that the L-BFGS stage (hundreds of `value_grad` calls per sample, on
    /// every rayon worker) does not allocate per call.
    static EVAL_SCRATCH: std::cell::RefCell<Vec<f64>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// The sample's value (model units) and, when `grad` is given, its gradient added into it.
fn eval_point(blocks: &[Block], x: &[f64], grad: Option<&mut [f64]>) -> f64 {
    EVAL_SCRATCH.with(|cell| match cell.try_borrow_mut() {
        Ok(mut scratch) => eval_point_with(blocks, x, grad, &mut scratch),
        // Not reachable (nothing below calls back into here), but never panic for it.
        Err(_) => eval_point_with(blocks, x, grad, &mut Vec::new()),
    })
}

/// [`eval_point`] with the caller's scratch buffer (grown to `3 × widest block` on first use).
fn eval_point_with(
    blocks: &[Block],
    x: &[f64],
    mut grad: Option<&mut [f64]>,
    scratch: &mut Vec<f64>,
) -> f64 {
    let width = blocks.iter().map(|b| b.phase.len()).max().unwrap_or(0);
    if scratch.len() < 3 * width {
        scratch.resize(3 * width, 0.0);
    }
    let mut value = 0.0;
    for blk in blocks {
        let n = blk.phase.len();
        let (arg, rest) = scratch.split_at_mut(width);
        let arg = &mut arg[..n];
        blk.arguments(|j| x[j], arg);
        match grad.as_deref_mut() {
            None => {
                trig::cos_in_place(arg);
                value += dot(&blk.aw, arg);
            }
            Some(g) => {
                let (sin, cos) = rest.split_at_mut(width);
                let (sin, cos) = (&mut sin[..n], &mut cos[..n]);
                trig::sin_cos_into(arg, sin, cos);
                value += dot(&blk.aw, cos);
                // ∂/∂x_j of a_i amp cos(ω_iᵀx + c_i) = −a_i amp sin(·) ω_ij.
                for (s, a) in sin.iter_mut().zip(&blk.aw) {
                    *s *= a;
                }
                for (col, &dim) in blk.omega.iter().zip(&blk.dims) {
                    g[dim] -= dot(sin, col);
                }
            }
        }
    }
    value
}

impl Acquisition for RffSampleFn {
    fn dim(&self) -> usize {
        self.sample.dim()
    }

    fn value(&self, x: &[f64]) -> Result<f64> {
        check_point(x, self.dim())?;
        let v = eval_point(&self.blocks, x, None);
        Ok(self.scaling.mean + self.scaling.scale * v)
    }

    /// The analytic gradient `∇f̃(x) = −Σ_i a_i amp sin(ω_iᵀx + c_i) ω_i`, scaled to `y` units.
    fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        check_point(x, self.dim())?;
        check_point(grad, self.dim())?;
        grad.fill(0.0);
        let v = eval_point(&self.blocks, x, Some(grad));
        for g in grad.iter_mut() {
            *g *= self.scaling.scale;
        }
        Ok(self.scaling.mean + self.scaling.scale * v)
    }

    /// Row by row: the arguments `Ωx + c` of all `D` features, one vectorised `cos` pass
    /// (module `trig`) and a dot product with `amp·a` — no `m × D` matrix.
    fn values_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        if xs.ncols() != self.dim() {
            return Err(crate::error::AcqError::DimensionMismatch {
                what: "columns of RFF sample query points",
                expected: self.dim(),
                got: xs.ncols(),
            });
        }
        let blocks = &self.blocks;
        let mut out = Vec::with_capacity(xs.nrows());
        #[cfg(target_arch = "x86_64")]
        if trig::has_avx2() {
            // SAFETY: AVX2 is available on this CPU (checked at run time).
            unsafe { rows_avx2(blocks, xs, &mut out) };
        } else {
            rows(blocks, xs, &mut out);
        }
        #[cfg(not(target_arch = "x86_64"))]
        rows(blocks, xs, &mut out);
        Ok(out
            .into_iter()
            .map(|v| self.scaling.mean + self.scaling.scale * v)
            .collect())
    }
}

/// The sample (model units) at every row of `xs`, appended to `out`: per row the arguments
/// `Ωx + c` of all features, one `cos` pass and a dot product with `amp·a`.
#[inline(always)]
fn rows(blocks: &[Block], xs: MatRef<'_, f64>, out: &mut Vec<f64>) {
    let width = blocks.iter().map(|b| b.phase.len()).max().unwrap_or(0);
    let mut arg = vec![0.0; width];
    for r in 0..xs.nrows() {
        let mut v = 0.0;
        for blk in blocks {
            let a = &mut arg[..blk.phase.len()];
            a.copy_from_slice(&blk.phase);
            for (col, &dim) in blk.omega.iter().zip(&blk.dims) {
                let x = xs[(r, dim)];
                for (b, o) in a.iter_mut().zip(col) {
                    *b += o * x;
                }
            }
            trig::cos_slice(a);
            v += dot(&blk.aw, a);
        }
        out.push(v);
    }
}

/// [`rows`] compiled for AVX2 (the same IEEE operations, 4 lanes wide).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn rows_avx2(blocks: &[Block], xs: MatRef<'_, f64>, out: &mut Vec<f64>) {
    rows(blocks, xs, out)
}

/// `Err` unless `x` has length `d` and finite entries.
fn check_point(x: &[f64], d: usize) -> Result<()> {
    if x.len() != d {
        return Err(crate::error::AcqError::DimensionMismatch {
            what: "RFF sample query point",
            expected: d,
            got: x.len(),
        });
    }
    for &v in x {
        crate::error::ensure_finite("RFF sample query point", v)?;
    }
    Ok(())
}

/// The MES-R sampler (ch. 6 §2.6(d)): per sample, a fresh RFF basis of `n_features` features
/// (1000, [C]), weights from the RFF posterior (§1.6), `max f̃` by the acquisition optimiser
/// seeded with the observed inputs, and `y* = max(max f̃, y_max + ε)` (`ε = 0.1`, [C]).
///
/// The `K` samples run in parallel, each on its own random stream
/// ([`RffMaxSampler::sample_maxima`]), and each sample is evaluated by the vectorised
/// evaluator of [`RffSampleFn`] (the candidate stage is `cos`-bound).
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
        Ok(RffSampleFn::new(post.sample(rng), scaling))
    }

    /// `k ≥ 1` posterior function samples maximised (§2.6(d)): location and value of each
    /// maximum, before the `y_max + ε` floor (PES keeps the locations, §2.7).
    ///
    /// Sample `j` draws its basis, weights and optimiser candidates from its own ChaCha8
    /// stream seeded by the `j`-th `u64` of `rng`, so the samples run in parallel (rayon)
    /// and the result does not depend on the number of threads.
    pub fn sample_maxima<K: Kernel + SpectralKernel>(
        &self,
        gp: &ExactGp<K>,
        ctx: &SampleContext<'_>,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<Maximum>> {
        use rayon::prelude::*;
        check_k(k)?;
        let seeds: Vec<Vec<f64>> = (0..ctx.x_obs.nrows())
            .map(|i| (0..ctx.x_obs.ncols()).map(|j| ctx.x_obs[(i, j)]).collect())
            .collect();
        let streams: Vec<u64> = (0..k).map(|_| rng.next_u64()).collect();
        streams
            .into_par_iter()
            .map(|s| {
                let mut r = ChaCha8Rng::seed_from_u64(s);
                let f = self.draw_function(gp, &mut r)?;
                maximize(&f, ctx.bounds, &seeds, &self.optimizer, &mut r)
            })
            .collect()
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
        ensure(
            self.epsilon.is_finite() && self.epsilon >= 0.0,
            "RffMaxSampler::epsilon",
            || format!("{} must be finite and ≥ 0", self.epsilon),
        )?;
        Ok(self
            .sample_maxima(model, ctx, k, rng)?
            .into_iter()
            .map(|m| m.value.max(ctx.y_max + self.epsilon))
            .collect())
    }
}
