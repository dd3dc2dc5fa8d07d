//! Errors of Kitchen3D: bad input is named by its value, a failed query (unreachable pose, no
//! path) says what was asked, and nothing panics or returns NaN.

use thiserror::Error;

/// Why a Kitchen3D model, query, primitive or score function refused to run.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum K3dError {
    /// The URDF file could not be read.
    #[error("cannot read URDF {path}: {reason}")]
    UrdfFile {
        /// The path asked for.
        path: String,
        /// The I/O error.
        reason: String,
    },
    /// The URDF text does not parse or describes no valid tree.
    #[error("malformed URDF: {0}")]
    UrdfMalformed(String),
    /// A named joint or link is not in the model.
    #[error("the model has no {kind} named {name:?}")]
    UnknownName {
        /// "joint" or "link".
        kind: &'static str,
        /// The missing name.
        name: String,
    },
    /// A joint vector has the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    DimensionMismatch {
        /// What the vector is for.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// An input is NaN or infinite.
    #[error("{what}: value [{index}] = {value} is not finite")]
    NonFinite {
        /// What the input is.
        what: &'static str,
        /// Its index.
        index: usize,
        /// The value.
        value: f64,
    },
    /// An input lies outside its range.
    #[error("{what}: value [{index}] ({name}) = {value} is outside [{lo}, {hi}]")]
    OutOfRange {
        /// What the input is.
        what: &'static str,
        /// Index.
        index: usize,
        /// Meaning of the coordinate.
        name: String,
        /// The value.
        value: f64,
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
    },
    /// IK found no joint vector within tolerance and limits.
    #[error("IK: target {target:?} is unreachable for the {arm} arm (best error {pos_err:.4} m, {rot_err:.4} rad after {restarts} restarts)")]
    Unreachable {
        /// Which arm.
        arm: &'static str,
        /// The target position (x, y, z).
        target: [f64; 3],
        /// Best position error reached.
        pos_err: f64,
        /// Best rotation error reached.
        rot_err: f64,
        /// Restarts tried.
        restarts: usize,
    },
    /// An object or target pose lies outside the table workspace.
    #[error("{what} at ({x:.3}, {y:.3}) lies outside the table workspace")]
    OutsideWorkspace {
        /// What was placed.
        what: String,
        /// x in metres.
        x: f64,
        /// y in metres.
        y: f64,
    },
    /// A start or goal configuration is in collision.
    #[error("{what} configuration is in collision ({detail})")]
    InCollision {
        /// "start" or "goal".
        what: &'static str,
        /// Which bodies touch.
        detail: String,
    },
    /// The motion planner found no path within its budget.
    #[error("RRT-Connect found no path after {iterations} iterations")]
    NoPath {
        /// Iterations tried.
        iterations: usize,
    },
    /// The physics produced a non-finite or exploded state.
    #[error("physics failure: {0}")]
    Physics(String),
}

/// Checks that every value is finite.
pub(crate) fn check_finite(what: &'static str, v: &[f64]) -> Result<(), K3dError> {
    for (index, &value) in v.iter().enumerate() {
        if !value.is_finite() {
            return Err(K3dError::NonFinite { what, index, value });
        }
    }
    Ok(())
}
