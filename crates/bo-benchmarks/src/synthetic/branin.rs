//! Branin–Hoo, 2-D (Dixon & Szegő 1978; spec ch. 6 §7, "not used in ch. 6", smoke tests only).
//!
//! Minimise form `(x₂ − 5.1x₁²/(4π²) + 5x₁/π − 6)² + 10(1 − 1/(8π)) cos x₁ + 10` on
//! `[−5, 10] × [0, 15]`; minimum `0.397887` (exactly `5/(4π)`) at `(−π, 12.275)`, `(π, 2.275)`
//! and `(3π, 2.475)` (published as `(9.42478, 2.475)`; Surjanovic & Bingham, *Virtual Library
//! of Simulation Experiments*). Here maximised: `f = −branin`, `f* = −0.397887`.

use super::{check_noise_std, closed_form_objective, SyntheticError};
use std::f64::consts::PI;

/// Negated Branin–Hoo on `[−5, 10] × [0, 15]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Branin {
    /// Standard deviation of the Gaussian observation noise of `eval_noisy` (0 = noise-free).
    pub noise_std: f64,
}

impl Branin {
    /// Published minimum of the minimisation form (Dixon & Szegő 1978), 6 significant digits.
    pub const PUBLISHED_MIN: f64 = 0.397887;

    /// Noise-free Branin.
    pub fn new() -> Self {
        Self { noise_std: 0.0 }
    }

    /// Branin with observation noise `N(0, noise_std²)`.
    pub fn with_noise(noise_std: f64) -> Result<Self, SyntheticError> {
        Ok(Self {
            noise_std: check_noise_std(noise_std)?,
        })
    }

    /// All three global maximisers (the first is [`Objective::optimizer`]'s).
    ///
    /// [`Objective::optimizer`]: bo_acquisition::Objective::optimizer
    pub fn all_optimizers(&self) -> Vec<Vec<f64>> {
        vec![vec![-PI, 12.275], vec![PI, 2.275], vec![3.0 * PI, 2.475]]
    }

    fn name_str(&self) -> &str {
        "branin"
    }

    fn box_bounds(&self) -> Vec<(f64, f64)> {
        vec![(-5.0, 10.0), (0.0, 15.0)]
    }

    fn known_optimum(&self) -> f64 {
        -Self::PUBLISHED_MIN
    }

    fn known_optimizer(&self) -> Vec<f64> {
        vec![-PI, 12.275]
    }

    /// The maximisation form `−branin(x)` (no input check).
    pub fn value(&self, x: &[f64]) -> f64 {
        let (x1, x2) = (x[0], x[1]);
        let b = 5.1 / (4.0 * PI * PI);
        let c = 5.0 / PI;
        let t = 1.0 / (8.0 * PI);
        let r = x2 - b * x1 * x1 + c * x1 - 6.0;
        -(r * r + 10.0 * (1.0 - t) * x1.cos() + 10.0)
    }
}

impl Default for Branin {
    fn default() -> Self {
        Self::new()
    }
}

closed_form_objective!(Branin);
