//! Hartmann 3-D and 6-D (Dixon & Szegő 1978; constants as in spec ch. 6 §7).
//!
//! Minimise form `−Σ_{i=1}^4 α_i exp(−Σ_j A_ij (x_j − P_ij)²)` on `[0, 1]^d`. Published minima
//! (Dixon & Szegő 1978; Surjanovic & Bingham, *Virtual Library of Simulation Experiments*):
//! Hartmann-3 `−3.86278` at `(0.114614, 0.555649, 0.852547)`; Hartmann-6 `−3.32237` at
//! `(0.20169, 0.150011, 0.476874, 0.275332, 0.311652, 0.6573)`. Here maximised, so
//! `f* = 3.86278` and `3.32237`.

use super::{check_noise_std, closed_form_objective, SyntheticError};

/// Weights `α` shared by both variants.
const ALPHA: [f64; 4] = [1.0, 1.2, 3.0, 3.2];

const A3: [[f64; 3]; 4] = [
    [3.0, 10.0, 30.0],
    [0.1, 10.0, 35.0],
    [3.0, 10.0, 30.0],
    [0.1, 10.0, 35.0],
];
const P3: [[f64; 3]; 4] = [
    [0.3689, 0.1170, 0.2673],
    [0.4699, 0.4387, 0.7470],
    [0.1091, 0.8732, 0.5547],
    [0.0381, 0.5743, 0.8828],
];
const A6: [[f64; 6]; 4] = [
    [10.0, 3.0, 17.0, 3.5, 1.7, 8.0],
    [0.05, 10.0, 17.0, 0.1, 8.0, 14.0],
    [3.0, 3.5, 1.7, 10.0, 17.0, 8.0],
    [17.0, 8.0, 0.05, 10.0, 0.1, 14.0],
];
const P6: [[f64; 6]; 4] = [
    [0.1312, 0.1696, 0.5569, 0.0124, 0.8283, 0.5886],
    [0.2329, 0.4135, 0.8307, 0.3736, 0.1004, 0.9991],
    [0.2348, 0.1451, 0.3522, 0.2883, 0.3047, 0.6650],
    [0.4047, 0.8828, 0.8732, 0.5743, 0.1091, 0.0381],
];

/// `Σ_i α_i exp(−Σ_j A_ij (x_j − P_ij)²)`: the maximisation form of both variants.
fn hartmann<const D: usize>(a: &[[f64; D]; 4], p: &[[f64; D]; 4], x: &[f64]) -> f64 {
    (0..4)
        .map(|i| {
            let q: f64 = (0..D).map(|j| a[i][j] * (x[j] - p[i][j]).powi(2)).sum();
            ALPHA[i] * (-q).exp()
        })
        .sum()
}

/// Negated Hartmann-3 on `[0, 1]³`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Hartmann3 {
    /// Standard deviation of the Gaussian observation noise of `eval_noisy` (0 = noise-free).
    pub noise_std: f64,
}

impl Hartmann3 {
    /// Published minimum of the minimisation form (Dixon & Szegő 1978).
    pub const PUBLISHED_MIN: f64 = -3.86278;
    /// Published minimiser.
    pub const PUBLISHED_ARGMIN: [f64; 3] = [0.114614, 0.555649, 0.852547];

    /// Noise-free Hartmann-3.
    pub fn new() -> Self {
        Self { noise_std: 0.0 }
    }

    /// Hartmann-3 with observation noise `N(0, noise_std²)`.
    pub fn with_noise(noise_std: f64) -> Result<Self, SyntheticError> {
        Ok(Self {
            noise_std: check_noise_std(noise_std)?,
        })
    }

    fn name_str(&self) -> &str {
        "hartmann3"
    }
    fn box_bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); 3]
    }
    fn known_optimum(&self) -> f64 {
        -Self::PUBLISHED_MIN
    }
    fn known_optimizer(&self) -> Vec<f64> {
        Self::PUBLISHED_ARGMIN.to_vec()
    }

    /// The maximisation form (no input check).
    pub fn value(&self, x: &[f64]) -> f64 {
        hartmann(&A3, &P3, x)
    }
}

/// Negated Hartmann-6 on `[0, 1]⁶` (ch. 6 §8 E2).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Hartmann6 {
    /// Standard deviation of the Gaussian observation noise of `eval_noisy` (0 = noise-free).
    pub noise_std: f64,
}

impl Hartmann6 {
    /// Published minimum of the minimisation form (Dixon & Szegő 1978).
    pub const PUBLISHED_MIN: f64 = -3.32237;
    /// Published minimiser.
    pub const PUBLISHED_ARGMIN: [f64; 6] =
        [0.20169, 0.150011, 0.476874, 0.275332, 0.311652, 0.6573];

    /// Noise-free Hartmann-6.
    pub fn new() -> Self {
        Self { noise_std: 0.0 }
    }

    /// Hartmann-6 with observation noise `N(0, noise_std²)`.
    pub fn with_noise(noise_std: f64) -> Result<Self, SyntheticError> {
        Ok(Self {
            noise_std: check_noise_std(noise_std)?,
        })
    }

    fn name_str(&self) -> &str {
        "hartmann6"
    }
    fn box_bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 1.0); 6]
    }
    fn known_optimum(&self) -> f64 {
        -Self::PUBLISHED_MIN
    }
    fn known_optimizer(&self) -> Vec<f64> {
        Self::PUBLISHED_ARGMIN.to_vec()
    }

    /// The maximisation form (no input check).
    pub fn value(&self, x: &[f64]) -> f64 {
        hartmann(&A6, &P6, x)
    }
}

closed_form_objective!(Hartmann3);
closed_form_objective!(Hartmann6);
