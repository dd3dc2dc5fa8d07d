//! The black-box interface: what the BO loop, EBO and BOIDP optimise.
//!
//! An objective never knows who calls it. Everything **maximises**: a benchmark defined as a
//! minimisation is negated by its implementation, and its known optimum is reported in that
//! maximisation form.

use rand::RngCore;
use thiserror::Error;

/// Why an objective could not be evaluated.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EvalError {
    /// `x` has the wrong number of coordinates.
    #[error("objective {name} takes {expected} inputs, got {got}")]
    DimensionMismatch {
        /// Objective name.
        name: String,
        /// Its dimension.
        expected: usize,
        /// Length of the given `x`.
        got: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("objective {name}: input x[{index}] = {value} is not finite")]
    NonFiniteInput {
        /// Objective name.
        name: String,
        /// Coordinate index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A coordinate lies outside the objective's box.
    #[error("objective {name}: input x[{index}] = {value} is outside [{lo}, {hi}]")]
    OutOfBounds {
        /// Objective name.
        name: String,
        /// Coordinate index.
        index: usize,
        /// The value.
        value: f64,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// The evaluation itself failed (a simulation exploded, a training run diverged, ...).
    #[error("objective {name} failed: {reason}")]
    Failed {
        /// Objective name.
        name: String,
        /// What happened.
        reason: String,
    },
}

/// A function `f: [lo, hi] ⊂ R^d → R` to maximise.
pub trait Objective: Send + Sync {
    /// A short name used in logs and reports (e.g. `"branin"`).
    fn name(&self) -> &str;

    /// Input dimension `d`.
    fn dim(&self) -> usize;

    /// The box `[(lo_j, hi_j)]` in the objective's own units.
    fn bounds(&self) -> Vec<(f64, f64)>;

    /// The noise-free value `f(x)` (used for regret). `x` is in the objective's own units.
    fn eval(&self, x: &[f64]) -> Result<f64, EvalError>;

    /// A noisy observation `y = f(x) + ε`. Deterministic objectives keep the default.
    fn eval_noisy(&self, x: &[f64], rng: &mut dyn RngCore) -> Result<f64, EvalError> {
        let _ = rng;
        self.eval(x)
    }

    /// The known maximum value `f*`, if any.
    fn optimum(&self) -> Option<f64> {
        None
    }

    /// A known maximiser `x*`, if any.
    fn optimizer(&self) -> Option<Vec<f64>> {
        None
    }
}

/// Checks `x` against an objective's dimension and box; every benchmark calls this first.
pub fn check_input(obj: &(impl Objective + ?Sized), x: &[f64]) -> Result<(), EvalError> {
    let bounds = obj.bounds();
    if x.len() != bounds.len() {
        return Err(EvalError::DimensionMismatch {
            name: obj.name().to_string(),
            expected: bounds.len(),
            got: x.len(),
        });
    }
    for (index, (&value, &(lo, hi))) in x.iter().zip(&bounds).enumerate() {
        if !value.is_finite() {
            return Err(EvalError::NonFiniteInput {
                name: obj.name().to_string(),
                index,
                value,
            });
        }
        if value < lo || value > hi {
            return Err(EvalError::OutOfBounds {
                name: obj.name().to_string(),
                index,
                value,
                lo,
                hi,
            });
        }
    }
    Ok(())
}

/// Maps a point of the unit cube to the box: `x = lo + u ⊙ (hi − lo)` (ch. 6 §0).
pub fn from_unit(bounds: &[(f64, f64)], u: &[f64]) -> Vec<f64> {
    u.iter()
        .zip(bounds)
        .map(|(&u, &(lo, hi))| lo + u * (hi - lo))
        .collect()
}

/// Maps a point of the box to the unit cube (inverse of [`from_unit`]).
pub fn to_unit(bounds: &[(f64, f64)], x: &[f64]) -> Vec<f64> {
    x.iter()
        .zip(bounds)
        .map(|(&x, &(lo, hi))| (x - lo) / (hi - lo))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Sphere;
    impl Objective for Sphere {
        fn name(&self) -> &str {
            "sphere"
        }
        fn dim(&self) -> usize {
            2
        }
        fn bounds(&self) -> Vec<(f64, f64)> {
            vec![(-1.0, 1.0), (0.0, 4.0)]
        }
        fn eval(&self, x: &[f64]) -> Result<f64, EvalError> {
            check_input(self, x)?;
            Ok(-(x[0] * x[0] + x[1] * x[1]))
        }
    }

    #[test]
    fn bad_inputs_are_named() {
        let e = Sphere.eval(&[0.0]).unwrap_err();
        assert!(matches!(
            e,
            EvalError::DimensionMismatch {
                expected: 2,
                got: 1,
                ..
            }
        ));
        let e = Sphere.eval(&[0.0, f64::NAN]).unwrap_err();
        assert!(e.to_string().contains("x[1] = NaN"), "{e}");
        let e = Sphere.eval(&[2.0, 1.0]).unwrap_err();
        assert!(matches!(e, EvalError::OutOfBounds { index: 0, .. }));
    }

    #[test]
    fn unit_cube_round_trip() {
        let b = Sphere.bounds();
        let x = vec![0.25, 3.0];
        let u = to_unit(&b, &x);
        assert_eq!(u, vec![0.625, 0.75]);
        let back = from_unit(&b, &u);
        assert!((back[0] - x[0]).abs() < 1e-15 && (back[1] - x[1]).abs() < 1e-15);
    }
}
