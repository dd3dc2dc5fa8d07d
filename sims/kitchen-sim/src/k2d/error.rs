//! Errors of Kitchen2D: bad input is named by its value, and a physics failure is reported
//! instead of being returned as a number.

use thiserror::Error;

/// Why a Kitchen2D world, primitive or score function refused to run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum K2dError {
    /// A score function got the wrong number of inputs.
    #[error("{task}: expected {expected} inputs, got {got}")]
    DimensionMismatch {
        /// Task name.
        task: &'static str,
        /// Its input dimension.
        expected: usize,
        /// Length of the given vector.
        got: usize,
    },
    /// An input is NaN or infinite.
    #[error("{task}: input x[{index}] ({name}) = {value} is not finite")]
    NonFinite {
        /// Task or primitive name.
        task: &'static str,
        /// Coordinate index.
        index: usize,
        /// What the coordinate means.
        name: &'static str,
        /// The value.
        value: f64,
    },
    /// An input lies outside its range.
    #[error("{task}: input x[{index}] ({name}) = {value} is outside [{lo}, {hi}]")]
    OutOfRange {
        /// Task or primitive name.
        task: &'static str,
        /// Coordinate index.
        index: usize,
        /// What the coordinate means.
        name: &'static str,
        /// The value.
        value: f64,
        /// Lower end of the range.
        lo: f64,
        /// Upper end of the range.
        hi: f64,
    },
    /// A geometric or physical parameter that makes no object (a cup of zero width, a wall
    /// thicker than half the cup, a negative density, ...).
    #[error("invalid {what} = {value}: {reason}")]
    InvalidParameter {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// Why it is rejected.
        reason: &'static str,
    },
    /// A primitive parameter lies outside its range.
    #[error("{what} = {value} is outside [{lo}, {hi}]")]
    ParameterOutOfRange {
        /// Which parameter.
        what: &'static str,
        /// The offending value.
        value: f64,
        /// Lower end.
        lo: f64,
        /// Upper end.
        hi: f64,
    },
    /// A primitive or query asked for an object that the scene does not contain.
    #[error("no object named '{name}' in the scene (objects: {known})")]
    UnknownObject {
        /// The name asked for.
        name: String,
        /// The names the scene does contain, comma separated.
        known: String,
    },
    /// A second object with a name the scene already has.
    #[error("the scene already has an object named '{0}'")]
    DuplicateObject(String),
    /// An object id that this world never handed out.
    #[error("object id {0} is not in this world")]
    UnknownObjectId(usize),
    /// The object is of the wrong kind for the request (pouring from a spoon, ...).
    #[error("object '{name}' is a {actual}, but {expected} is needed")]
    WrongKind {
        /// Object name.
        name: String,
        /// What it is.
        actual: &'static str,
        /// What the request needs.
        expected: &'static str,
    },
    /// The requested particles do not fit into the cup.
    #[error("cup '{name}' cannot hold {requested} particles ({capacity} fit below its rim)")]
    CupTooSmall {
        /// Cup name.
        name: String,
        /// Particles asked for.
        requested: usize,
        /// How many fit.
        capacity: usize,
    },
    /// The primitive needs the gripper to hold something (or something else).
    #[error("the gripper must hold {expected} for {primitive}")]
    NotHolding {
        /// Primitive name.
        primitive: &'static str,
        /// What it must hold.
        expected: String,
    },
    /// The simulation produced a non-finite or escaped state.
    #[error("simulation failed at step {step}: {detail}")]
    Exploded {
        /// Physics step at which the state was found bad.
        step: u64,
        /// What was wrong.
        detail: String,
    },
    /// The top-down pushing world refused (see [`crate::error::SimError`]).
    #[error(transparent)]
    Push(#[from] crate::error::SimError),
    /// Writing a picture failed.
    #[error("rendering failed: {0}")]
    Render(String),
}

/// Rejects a non-finite or non-positive parameter.
pub(crate) fn positive(what: &'static str, value: f64) -> Result<f64, K2dError> {
    if !value.is_finite() {
        return Err(K2dError::InvalidParameter {
            what,
            value,
            reason: "must be finite",
        });
    }
    if value <= 0.0 {
        return Err(K2dError::InvalidParameter {
            what,
            value,
            reason: "must be positive",
        });
    }
    Ok(value)
}

/// Rejects a non-finite parameter.
pub(crate) fn finite(what: &'static str, value: f64) -> Result<f64, K2dError> {
    if !value.is_finite() {
        return Err(K2dError::InvalidParameter {
            what,
            value,
            reason: "must be finite",
        });
    }
    Ok(value)
}

/// Checks a vector against named ranges: dimension, finiteness, range (first failure wins).
pub(crate) fn check_ranges(
    task: &'static str,
    x: &[f64],
    names: &[&'static str],
    bounds: &[(f64, f64)],
) -> Result<(), K2dError> {
    if x.len() != bounds.len() {
        return Err(K2dError::DimensionMismatch {
            task,
            expected: bounds.len(),
            got: x.len(),
        });
    }
    for (index, ((&value, &(lo, hi)), &name)) in x.iter().zip(bounds).zip(names).enumerate() {
        if !value.is_finite() {
            return Err(K2dError::NonFinite {
                task,
                index,
                name,
                value,
            });
        }
        if value < lo || value > hi {
            return Err(K2dError::OutOfRange {
                task,
                index,
                name,
                value,
                lo,
                hi,
            });
        }
    }
    Ok(())
}
