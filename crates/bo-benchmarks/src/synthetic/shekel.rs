//! Shekel, 4-D with `m ∈ {5, 7, 10}` terms (Dixon & Szegő 1978; spec ch. 6 §7 and §10 P5).
//!
//! Minimise form `−Σ_{i=1}^m 1/(Σ_{j=1}^4 (x_j − C_ij)² + β_i)` on `[0, 10]⁴`. The thesis' "10-D
//! Shekel" is this function with `m = 10` terms (P5), the default. Published minima
//! (Dixon & Szegő 1978, 4 decimals): `−10.1532` (m = 5), `−10.4029` (m = 7), `−10.5364`
//! (m = 10), each "near `(4, 4, 4, 4)`". The published location is only that approximation: the
//! maximiser stored here was refined numerically by this crate (pattern search from
//! `(4, 4, 4, 4)`, see the tests) and is given to 6 decimals.

use super::{check_noise_std, closed_form_objective, SyntheticError};

/// Rows `C_i·` (spec ch. 6 §7).
const C: [[f64; 4]; 10] = [
    [4.0, 4.0, 4.0, 4.0],
    [1.0, 1.0, 1.0, 1.0],
    [8.0, 8.0, 8.0, 8.0],
    [6.0, 6.0, 6.0, 6.0],
    [3.0, 7.0, 3.0, 7.0],
    [2.0, 9.0, 2.0, 9.0],
    [5.0, 5.0, 3.0, 3.0],
    [8.0, 1.0, 8.0, 1.0],
    [6.0, 2.0, 6.0, 2.0],
    [7.0, 3.6, 7.0, 3.6],
];
/// `β` (spec ch. 6 §7).
const BETA: [f64; 10] = [0.1, 0.2, 0.2, 0.4, 0.4, 0.6, 0.3, 0.7, 0.5, 0.5];

/// Negated Shekel-m on `[0, 10]⁴` (ch. 6 §8 E2 uses `m = 10`).
#[derive(Debug, Clone, PartialEq)]
pub struct Shekel {
    /// Number of terms `m ∈ {5, 7, 10}`.
    terms: usize,
    /// Standard deviation of the Gaussian observation noise of `eval_noisy` (0 = noise-free).
    pub noise_std: f64,
}

impl Shekel {
    /// Published minima of the minimisation form for `m = 5, 7, 10` (Dixon & Szegő 1978).
    pub const PUBLISHED_MIN: [(usize, f64); 3] = [(5, -10.1532), (7, -10.4029), (10, -10.5364)];

    /// Shekel with `m` terms (`m ∈ {5, 7, 10}`), noise-free.
    pub fn new(terms: usize) -> Result<Self, SyntheticError> {
        if ![5, 7, 10].contains(&terms) {
            return Err(SyntheticError::InvalidParameter {
                what: "Shekel terms m",
                value: terms.to_string(),
                reason: "must be 5, 7 or 10 (the variants with published optima)",
            });
        }
        Ok(Self {
            terms,
            noise_std: 0.0,
        })
    }

    /// The ch. 6 benchmark: `m = 10` (P5).
    pub fn ten() -> Self {
        Self {
            terms: 10,
            noise_std: 0.0,
        }
    }

    /// The same function with observation noise `N(0, noise_std²)`.
    pub fn with_noise(self, noise_std: f64) -> Result<Self, SyntheticError> {
        Ok(Self {
            noise_std: check_noise_std(noise_std)?,
            ..self
        })
    }

    /// Number of terms `m`.
    pub fn terms(&self) -> usize {
        self.terms
    }

    fn name_str(&self) -> &str {
        match self.terms {
            5 => "shekel5",
            7 => "shekel7",
            _ => "shekel10",
        }
    }
    fn box_bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.0, 10.0); 4]
    }
    fn known_optimum(&self) -> f64 {
        let (_, min) = Self::PUBLISHED_MIN
            .iter()
            .find(|(m, _)| *m == self.terms)
            .copied()
            .unwrap_or(Self::PUBLISHED_MIN[2]);
        -min
    }
    fn known_optimizer(&self) -> Vec<f64> {
        match self.terms {
            5 => vec![4.000037, 4.000133, 4.000037, 4.000133],
            7 => vec![4.000573, 4.000689, 3.999490, 3.999606],
            _ => vec![4.000747, 4.000593, 3.999663, 3.999510],
        }
    }

    /// The maximisation form (no input check).
    pub fn value(&self, x: &[f64]) -> f64 {
        (0..self.terms)
            .map(|i| {
                let q: f64 = (0..4).map(|j| (x[j] - C[i][j]).powi(2)).sum();
                1.0 / (q + BETA[i])
            })
            .sum()
    }
}

closed_form_objective!(Shekel);
