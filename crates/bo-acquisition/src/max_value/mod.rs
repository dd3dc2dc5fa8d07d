//! Samplers of the max-value `y* = max f` (thesis ch. 6 §2.6): exact inverse-CDF sampling of
//! the mean-field CDF (b), the Gumbel fit by quartiles (c, MES-G) and maxima of random-feature
//! posterior samples (d, MES-R).

mod gumbel;
mod mean_field;
mod rff;
mod trig;

pub use gumbel::{
    ExactCdfSampler, GumbelFit, GumbelLocation, GumbelOutcome, GumbelSampler, QuartileSearch,
};
pub use mean_field::MeanFieldCdf;
pub use rff::{RffMaxSampler, RffSampleFn};

use crate::error::Result;
use faer::MatRef;
use gp_core::VarianceMode;
use rand::RngCore;

/// What a sampler knows about the current iteration.
#[derive(Clone, Copy)]
pub struct SampleContext<'a> {
    /// The candidate set `X̂` (rows, unit cube): uniform points ∪ recommendations ∪ observed
    /// inputs ([C], §2.6(a)).
    pub candidates: MatRef<'a, f64>,
    /// `max_τ y_τ`, the best noisy observation.
    pub y_max: f64,
    /// The observed inputs (rows), seeds for maximising function samples (§2.6(d)).
    pub x_obs: MatRef<'a, f64>,
    /// The box the inputs live in (the unit cube in the loop).
    pub bounds: &'a [(f64, f64)],
    /// The variance mode of the acquisition.
    pub mode: VarianceMode,
}

/// Draws `K` samples of `y*` under one model `S` (one ensemble member).
pub trait MaxValueSampler<S: ?Sized> {
    /// `k ≥ 1` samples of the max-value (`k = 0` is an error).
    fn sample(
        &self,
        model: &S,
        ctx: &SampleContext<'_>,
        k: usize,
        rng: &mut dyn RngCore,
    ) -> Result<Vec<f64>>;
}

/// `Err` for `K = 0`.
pub(crate) fn check_k(k: usize) -> Result<()> {
    crate::error::ensure(k >= 1, "number of max-value samples K", || {
        "K = 0: need at least one sample".into()
    })
}

#[cfg(test)]
mod tests;
