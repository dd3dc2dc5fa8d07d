//! The score functions `g` of thesis §3.4.1 (spec §4.2–4.4), shifted so that the primitive
//! succeeds exactly when `g > 0`.

/// Pour: `g(x) = exp(2(10x − 9.5)) − 1` for the fraction `x` of particles that reach the
/// target cup; positive iff `x > 0.95`, in `[e^{−19} − 1, e − 1]` for `x ∈ [0, 1]`.
pub fn g_pour(fraction: f64) -> f64 {
    (2.0 * (10.0 * fraction - 9.5)).exp() - 1.0
}

/// Push: `g = 2 − ‖x_final − x_goal‖`.
pub fn g_push(final_pos: [f64; 2], goal: [f64; 2]) -> f64 {
    2.0 - ((final_pos[0] - goal[0]).powi(2) + (final_pos[1] - goal[1]).powi(2)).sqrt()
}

/// Scoop: `g = scale · (x − threshold)` for the filled fraction `x` of the spoon. The thesis
/// uses `x − 0.5`; the reference code `5 (x − 0.2)` (spec §7 pitfall 10): same level-set shape,
/// different threshold.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoopScoring {
    /// Fill fraction at which `g = 0`.
    pub threshold: f64,
    /// Factor in front.
    pub scale: f64,
}

impl ScoopScoring {
    /// The thesis' `g = x − 0.5` (the default).
    pub const THESIS: Self = Self {
        threshold: 0.5,
        scale: 1.0,
    };
    /// The reference code's `g = 5 (x − 0.2)`.
    pub const CODE: Self = Self {
        threshold: 0.2,
        scale: 5.0,
    };

    /// The score of a fill fraction.
    pub fn g(&self, fraction: f64) -> f64 {
        self.scale * (fraction - self.threshold)
    }
}

impl Default for ScoopScoring {
    fn default() -> Self {
        Self::THESIS
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pour_threshold_is_95_percent() {
        assert!(g_pour(0.95).abs() < 1e-12);
        assert!(g_pour(0.951) > 0.0 && g_pour(0.949) < 0.0);
        assert!((g_pour(1.0) - (1f64.exp() - 1.0)).abs() < 1e-12);
        assert!((g_pour(0.0) - ((-19f64).exp() - 1.0)).abs() < 1e-15);
    }

    #[test]
    fn scoop_variants() {
        assert_eq!(ScoopScoring::default().g(0.5), 0.0);
        assert!((ScoopScoring::CODE.g(0.2)).abs() < 1e-15);
        assert!((ScoopScoring::CODE.g(0.4) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn push_is_two_minus_distance() {
        assert!((g_push([3.0, 4.0], [0.0, 0.0]) + 3.0).abs() < 1e-12);
    }
}
