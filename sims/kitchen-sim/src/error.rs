//! The one error type of kitchen-sim: bad input named by value, and physics failures reported
//! instead of returned as numbers.

use thiserror::Error;

/// Why a world could not be built, stepped or a task evaluated.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum SimError {
    /// A task got the wrong number of parameters.
    #[error("task {task} takes {expected} parameters, got {got}")]
    DimensionMismatch {
        /// Task name.
        task: &'static str,
        /// Its dimension.
        expected: usize,
        /// Length of the given parameter vector.
        got: usize,
    },
    /// A parameter is NaN or infinite.
    #[error("task {task}: parameter x[{index}] = {value} is not finite")]
    NonFiniteInput {
        /// Task name.
        task: &'static str,
        /// Parameter index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// A parameter lies outside the task's box.
    #[error("task {task}: parameter x[{index}] = {value} is outside [{lo}, {hi}]")]
    OutOfBounds {
        /// Task name.
        task: &'static str,
        /// Parameter index.
        index: usize,
        /// The value.
        value: f64,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// An action inside the box that still has no physical meaning (e.g. a pusher placed
    /// exactly at the object centre, so the push direction is undefined).
    #[error("task {task}: {reason}")]
    DegenerateAction {
        /// Task name.
        task: &'static str,
        /// What is wrong.
        reason: String,
    },
    /// A start state the task cannot be run from (outside the workspace, inside an obstacle).
    #[error("task {task}: state ({x}, {y}) is invalid: {reason}")]
    InvalidState {
        /// Task name.
        task: &'static str,
        /// State x.
        x: f64,
        /// State y.
        y: f64,
        /// Why.
        reason: &'static str,
    },
    /// A world or body parameter is invalid (non-positive size or density, NaN force, ...).
    #[error("invalid {what} = {value}: {reason}")]
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A body id that this world never handed out (or that was removed).
    #[error("unknown body id {0}")]
    UnknownBody(usize),
    /// The simulation produced a non-finite or exploded state; nothing is returned from it.
    #[error("simulation exploded at step {step}: body '{body}' {detail}")]
    Exploded {
        /// Step index (0-based) after which the state was found bad.
        step: usize,
        /// Name of the offending body.
        body: String,
        /// What was wrong (the value that tripped the check).
        detail: String,
    },
}

/// Checks a parameter vector against a task's box: dimension, finiteness, bounds (in that
/// order, first failure reported).
pub fn check_box(task: &'static str, x: &[f64], bounds: &[(f64, f64)]) -> Result<(), SimError> {
    if x.len() != bounds.len() {
        return Err(SimError::DimensionMismatch {
            task,
            expected: bounds.len(),
            got: x.len(),
        });
    }
    for (index, (&value, &(lo, hi))) in x.iter().zip(bounds).enumerate() {
        if !value.is_finite() {
            return Err(SimError::NonFiniteInput { task, index, value });
        }
        if value < lo || value > hi {
            return Err(SimError::OutOfBounds {
                task,
                index,
                value,
                lo,
                hi,
            });
        }
    }
    Ok(())
}

/// Rejects a non-finite or non-positive physical parameter.
pub(crate) fn positive(what: &'static str, value: f64) -> Result<f64, SimError> {
    if !value.is_finite() {
        return Err(SimError::InvalidParameter {
            what,
            value,
            reason: "must be finite",
        });
    }
    if value <= 0.0 {
        return Err(SimError::InvalidParameter {
            what,
            value,
            reason: "must be positive",
        });
    }
    Ok(value)
}

/// Rejects a non-finite or negative physical parameter.
pub(crate) fn non_negative(what: &'static str, value: f64) -> Result<f64, SimError> {
    if !value.is_finite() {
        return Err(SimError::InvalidParameter {
            what,
            value,
            reason: "must be finite",
        });
    }
    if value < 0.0 {
        return Err(SimError::InvalidParameter {
            what,
            value,
            reason: "must be non-negative",
        });
    }
    Ok(value)
}

/// Rejects a non-finite value.
pub(crate) fn finite(what: &'static str, value: f64) -> Result<f64, SimError> {
    if !value.is_finite() {
        return Err(SimError::InvalidParameter {
            what,
            value,
            reason: "must be finite",
        });
    }
    Ok(value)
}
