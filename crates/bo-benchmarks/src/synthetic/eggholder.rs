//! Eggholder, 2-D (Whitley et al. 1996; Jamil & Yang 2013, function 54; spec ch. 6 §7).
//!
//! Minimise form `−(x₂+47) sin(√|x₂ + x₁/2 + 47|) − x₁ sin(√|x₁ − (x₂+47)|)` on `[−512, 512]²`;
//! minimum `−959.6407` at `(512, 404.2319)` (on the boundary `x₁ = 512`). Maximised here, so
//! `f* = 959.6407`. The box is 1024 wide: the BO loop must work on the unit cube (P7).

use super::{check_noise_std, closed_form_objective, SyntheticError};

/// Negated Eggholder on `[−512, 512]²` (ch. 6 §8 E2).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Eggholder {
    /// Standard deviation of the Gaussian observation noise of `eval_noisy` (0 = noise-free).
    pub noise_std: f64,
}

impl Eggholder {
    /// Published minimum of the minimisation form (Jamil & Yang 2013).
    pub const PUBLISHED_MIN: f64 = -959.6407;
    /// Published minimiser.
    pub const PUBLISHED_ARGMIN: [f64; 2] = [512.0, 404.2319];

    /// Noise-free Eggholder.
    pub fn new() -> Self {
        Self { noise_std: 0.0 }
    }

    /// Eggholder with observation noise `N(0, noise_std²)`.
    pub fn with_noise(noise_std: f64) -> Result<Self, SyntheticError> {
        Ok(Self {
            noise_std: check_noise_std(noise_std)?,
        })
    }

    fn name_str(&self) -> &str {
        "eggholder"
    }
    fn box_bounds(&self) -> Vec<(f64, f64)> {
        vec![(-512.0, 512.0); 2]
    }
    fn known_optimum(&self) -> f64 {
        -Self::PUBLISHED_MIN
    }
    fn known_optimizer(&self) -> Vec<f64> {
        Self::PUBLISHED_ARGMIN.to_vec()
    }

    /// The maximisation form (no input check).
    pub fn value(&self, x: &[f64]) -> f64 {
        let (x1, x2) = (x[0], x[1]);
        (x2 + 47.0) * (x2 + x1 / 2.0 + 47.0).abs().sqrt().sin()
            + x1 * (x1 - (x2 + 47.0)).abs().sqrt().sin()
    }
}

closed_form_objective!(Eggholder);
