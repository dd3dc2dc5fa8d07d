//! Michalewicz, `d ∈ {2, 5, 10}`, steepness `m = 10` (Michalewicz 1992; spec ch. 6 §7).
//!
//! Minimise form `−Σ_{i=1}^d sin(x_i) sin^{2m}(i x_i²/π)` on `[0, π]^d`. Published minima:
//! `−1.8013` (d = 2, Surjanovic & Bingham), `−4.687658` (d = 5) and `−9.66015` (d = 10)
//! (Molga & Smutnicki 2005). The function is separable, so its maximiser is the vector of the
//! 1-D maximisers of `g_i(t) = sin t · sin^{20}(i t²/π)`. For d = 5 and 10 the location is
//! **known only numerically**: the coordinates below are the spec's (checked numerically for
//! it, 6 decimals), and the tests recompute every coordinate by 1-D search.

use super::{check_noise_std, closed_form_objective, SyntheticError};
use std::f64::consts::{FRAC_PI_2, PI};

/// Steepness `m` of every published variant.
const STEEPNESS: i32 = 10;

/// 1-D maximisers of `g_i`, `i = 1..10` (spec ch. 6 §7, 6 decimals; the first `d` form the
/// `d`-D optimum). For `i = 2, 6, 10` the spec's 1.570796 is exactly `π/2`, where
/// `g_i = 1 · sin^{20}(iπ/4) = 1`, the largest value any `g_i` can take.
const ARGMAX_1D: [f64; 10] = [
    2.202906, FRAC_PI_2, 1.284992, 1.923058, 1.720470, FRAC_PI_2, 1.454414, 1.756087, 1.655717,
    FRAC_PI_2,
];

/// Negated Michalewicz on `[0, π]^d` (ch. 6 §8 E2 uses d = 2, 5, 10).
#[derive(Debug, Clone, PartialEq)]
pub struct Michalewicz {
    dim: usize,
    /// Standard deviation of the Gaussian observation noise of `eval_noisy` (0 = noise-free).
    pub noise_std: f64,
}

impl Michalewicz {
    /// Published minima of the minimisation form for `d = 2, 5, 10`.
    pub const PUBLISHED_MIN: [(usize, f64); 3] = [(2, -1.8013), (5, -4.687658), (10, -9.66015)];

    /// Noise-free `d`-D Michalewicz (`d ∈ {2, 5, 10}`, the variants with published optima).
    pub fn new(dim: usize) -> Result<Self, SyntheticError> {
        if ![2, 5, 10].contains(&dim) {
            return Err(SyntheticError::InvalidParameter {
                what: "Michalewicz dimension",
                value: dim.to_string(),
                reason: "must be 2, 5 or 10 (the variants with published optima)",
            });
        }
        Ok(Self {
            dim,
            noise_std: 0.0,
        })
    }

    /// The same function with observation noise `N(0, noise_std²)`.
    pub fn with_noise(self, noise_std: f64) -> Result<Self, SyntheticError> {
        Ok(Self {
            noise_std: check_noise_std(noise_std)?,
            ..self
        })
    }

    /// The `i`-th (1-based) separable term `g_i(t) = sin t · sin^{2m}(i t²/π)`.
    pub fn term(i: usize, t: f64) -> f64 {
        t.sin() * (i as f64 * t * t / PI).sin().powi(2 * STEEPNESS)
    }

    fn name_str(&self) -> &str {
        match self.dim {
            2 => "michalewicz2",
            5 => "michalewicz5",
            _ => "michalewicz10",
        }
    }
    fn box_bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, PI); self.dim]
    }
    fn known_optimum(&self) -> f64 {
        let (_, min) = Self::PUBLISHED_MIN
            .iter()
            .find(|(d, _)| *d == self.dim)
            .copied()
            .unwrap_or(Self::PUBLISHED_MIN[2]);
        -min
    }
    fn known_optimizer(&self) -> Vec<f64> {
        ARGMAX_1D[..self.dim].to_vec()
    }

    /// The maximisation form (no input check).
    pub fn value(&self, x: &[f64]) -> f64 {
        x.iter()
            .enumerate()
            .map(|(i, &t)| Self::term(i + 1, t))
            .sum()
    }
}

closed_form_objective!(Michalewicz);
