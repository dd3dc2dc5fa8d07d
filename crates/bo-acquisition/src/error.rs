//! The error type of bo-acquisition. Every variant names the offending value.

use crate::objective::EvalError;
use gp_core::GpError;
use thiserror::Error;

/// Everything that can go wrong when building, optimising or running an acquisition.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum AcqError {
    /// The surrogate failed (bad query point, factorisation failure, ...).
    #[error("surrogate error: {0}")]
    Gp(#[from] GpError),
    /// The objective failed or returned a non-finite value; the point is kept pending.
    #[error("objective error: {0}")]
    Eval(#[from] EvalError),
    /// An argument outside its valid range.
    #[error("invalid argument {what}: {reason}")]
    InvalidArgument {
        /// Which argument.
        what: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// Two sizes that must agree do not.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// Which quantity.
        what: &'static str,
        /// Required size.
        expected: usize,
        /// Given size.
        got: usize,
    },
    /// A value that must be finite is not.
    #[error("non-finite value {value} in {what}")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// The value.
        value: f64,
    },
    /// A point told to the optimiser lies outside the problem's box.
    #[error("point told to the optimiser has x[{index}] = {value} outside [{lo}, {hi}]")]
    OutOfBounds {
        /// Coordinate index.
        index: usize,
        /// The value.
        value: f64,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// A saved state belongs to another problem.
    #[error("state belongs to problem {state_problem}, not {given}")]
    WrongProblem {
        /// What the state says.
        state_problem: String,
        /// The problem it was resumed on.
        given: String,
    },
    /// Writing the iteration log failed.
    #[error("iteration log {path}: {reason}")]
    Log {
        /// The log file.
        path: String,
        /// The I/O error.
        reason: String,
    },
    /// A numerical procedure could not produce a finite answer.
    #[error("numerical failure in {what}: {reason}")]
    Numerical {
        /// Which computation.
        what: &'static str,
        /// What happened.
        reason: String,
    },
}

/// Shorthand for `Result<T, AcqError>`.
pub type Result<T> = std::result::Result<T, AcqError>;

/// `Err(InvalidArgument)` unless `cond`.
pub(crate) fn ensure(
    cond: bool,
    what: &'static str,
    reason: impl FnOnce() -> String,
) -> Result<()> {
    if cond {
        Ok(())
    } else {
        Err(AcqError::InvalidArgument {
            what,
            reason: reason(),
        })
    }
}

/// `Err(NonFinite)` unless `value` is finite.
pub(crate) fn ensure_finite(what: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(AcqError::NonFinite { what, value })
    }
}
