//! Random Fourier features and posterior function samples (thesis ch. 6 §1.6, ch. 6 §2.6(d)
//! and §5.2, ch. 8 §1.4).
//!
//! Bochner's theorem writes a stationary kernel as `k(x, x') = s² E_ω[cos(ωᵀ(x − x'))]` for the
//! normalised spectral density `p(ω)`. Drawing `ω_i ~ p`, `c_i ~ U[0, 2π]` and setting
//! `φ_i(x) = sqrt(2 s²/D) cos(ω_iᵀx + c_i)` gives `φ(x)ᵀφ(x') → k(x, x')` at rate `1/sqrt(D)`.
//! A posterior draw of `f` is then `f̃(x) = aᵀφ(x)` with `a` from the Bayesian-linear-regression
//! weight posterior (ch. 8 §1.3), which [`RffPosterior`] draws in the primal (D×D) or the dual
//! (n×n) form. For an additive kernel every feature acts on one group's sub-vector, so one
//! joint weight draw yields every component sample at once (Add-MES-R, ch. 6 §5.2).
//!
//! Layout: [`SpectralDensity`] (how to draw frequencies for each kernel family),
//! [`RandomFourierFeatures`] (the feature map, a [`crate::FeatureMap`]), [`RffPosterior`] and
//! [`sample_posterior_rff`] (the weight posterior in primal or dual form), [`RffSample`] (the
//! function sample with gradients, batches and additive components).

mod features;
mod posterior;
mod sample;
mod spectral;

pub use features::RandomFourierFeatures;
pub use posterior::{sample_posterior_rff, RffForm, RffPosterior};
pub use sample::RffSample;
pub use spectral::{SpectralDensity, SpectralKernel};
