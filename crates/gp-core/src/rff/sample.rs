//! Function samples `f̃(x) = aᵀφ(x)` over random Fourier features (ch. 6 §1.6, §2.6(d), §5.2).

use super::features::RandomFourierFeatures;
use crate::error::{check_finite_vec, GpError, Result};
use crate::feature_gp::{check_point, check_point_len, check_points, FeatureMap};
use faer::MatRef;
use rand::Rng;
use rand_distr::StandardNormal;
use std::sync::Arc;

/// A random function `f̃(x) = aᵀφ(x)` over random Fourier features: a (posterior or prior) GP
/// sample that can be evaluated and differentiated anywhere (ch. 6 §1.6).
///
/// For additive features, `f̃ = Σ_m f̃^{(m)}` with component samples
/// `f̃^{(m)}(x) = (a_{B_m})ᵀ φ_{B_m}(x_{A_m})` (ch. 6 §5.2).
#[derive(Debug, Clone)]
pub struct RffSample {
    pub(super) features: Arc<RandomFourierFeatures>,
    pub(super) weights: Vec<f64>,
}

impl RffSample {
    /// A sample with given weights (length `D`, finite).
    pub fn new(features: impl Into<Arc<RandomFourierFeatures>>, weights: Vec<f64>) -> Result<Self> {
        let features = features.into();
        check_point_len("weights", weights.len(), features.n_features())?;
        check_finite_vec("weights", &weights)?;
        Ok(Self { features, weights })
    }

    /// A prior sample: `a ~ N(0, I_D)`, so `f̃` is approximately a draw from `GP(0, k)`.
    pub fn prior<R: Rng + ?Sized>(
        features: impl Into<Arc<RandomFourierFeatures>>,
        rng: &mut R,
    ) -> Self {
        let features = features.into();
        let weights = (0..features.n_features())
            .map(|_| rng.sample(StandardNormal))
            .collect();
        Self { features, weights }
    }

    /// The weights `a`.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The features.
    pub fn features(&self) -> &Arc<RandomFourierFeatures> {
        &self.features
    }

    /// Input dimension `d`.
    pub fn dim(&self) -> usize {
        self.features.dim
    }

    /// Number of additive components (1 for a plain kernel).
    pub fn n_groups(&self) -> usize {
        self.features.n_groups()
    }

    /// `f̃(x)`.
    pub fn value(&self, x: &[f64]) -> Result<f64> {
        check_point("x", x, self.dim())?;
        Ok((0..self.n_groups()).map(|m| self.block_value(m, x)).sum())
    }

    /// `f̃(x)`, and `∇f̃(x) = −Σ_i a_i amp sin(ω_iᵀx + c_i) ω_i` into `grad` (length `d`).
    pub fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        check_point("x", x, self.dim())?;
        check_point_len("grad", grad.len(), self.dim())?;
        grad.fill(0.0);
        Ok((0..self.n_groups())
            .map(|m| self.block_value_grad(m, x, grad))
            .sum())
    }

    /// `f̃` at every row of `xs` (m×d): one GEMM per group and row chunk, no D-length feature
    /// vectors per point.
    pub fn value_many(&self, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        check_points(xs, self.dim())?;
        let mut out = vec![0.0; xs.nrows()];
        for blk in &self.features.blocks {
            blk.accumulate_values(&self.weights, xs, &mut out);
        }
        Ok(out)
    }

    /// Component sample `f̃^{(m)}(x)` at a full-length point `x` (only `x_{A_m}` matters).
    pub fn component_value(&self, m: usize, x: &[f64]) -> Result<f64> {
        self.check_group(m)?;
        check_point("x", x, self.dim())?;
        Ok(self.block_value(m, x))
    }

    /// `f̃^{(m)}(x)` and its gradient into `grad` (full length `d`, zero outside `A_m`).
    pub fn component_value_grad(&self, m: usize, x: &[f64], grad: &mut [f64]) -> Result<f64> {
        self.check_group(m)?;
        check_point("x", x, self.dim())?;
        check_point_len("grad", grad.len(), self.dim())?;
        grad.fill(0.0);
        Ok(self.block_value_grad(m, x, grad))
    }

    /// `f̃^{(m)}` at every row of `xs` (m×d, full-length rows), batched like
    /// [`RffSample::value_many`].
    pub fn component_value_many(&self, m: usize, xs: MatRef<'_, f64>) -> Result<Vec<f64>> {
        self.check_group(m)?;
        check_points(xs, self.dim())?;
        let mut out = vec![0.0; xs.nrows()];
        self.features.blocks[m].accumulate_values(&self.weights, xs, &mut out);
        Ok(out)
    }

    fn check_group(&self, m: usize) -> Result<()> {
        if m < self.n_groups() {
            Ok(())
        } else {
            Err(GpError::InvalidArgument {
                what: "component index",
                reason: format!(
                    "component {m} requested but there are {} groups",
                    self.n_groups()
                ),
            })
        }
    }

    fn block_value(&self, m: usize, x: &[f64]) -> f64 {
        let blk = &self.features.blocks[m];
        let w = &self.weights[blk.offset..blk.offset + blk.len()];
        let s: f64 = w
            .iter()
            .enumerate()
            .map(|(i, wi)| wi * blk.argument(i, x).cos())
            .sum();
        blk.amplitude * s
    }

    /// Adds the block's gradient into `grad` and returns its value.
    fn block_value_grad(&self, m: usize, x: &[f64], grad: &mut [f64]) -> f64 {
        let blk = &self.features.blocks[m];
        let w = &self.weights[blk.offset..blk.offset + blk.len()];
        let mut value = 0.0;
        for (i, &wi) in w.iter().enumerate() {
            let (s, c) = blk.argument(i, x).sin_cos();
            value += wi * c;
            let ws = -blk.amplitude * wi * s;
            for (k, &dim) in blk.dims.iter().enumerate() {
                grad[dim] += ws * blk.omega[(i, k)];
            }
        }
        blk.amplitude * value
    }
}
