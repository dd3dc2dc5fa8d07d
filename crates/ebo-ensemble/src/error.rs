//! The one error type of ebo-ensemble. Every variant names the offending value.

use thiserror::Error;

/// Everything that can go wrong in EBO, SKL and the baselines.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EboError {
    /// A setting or an argument is out of its range; `what` names it, `reason` gives the value.
    #[error("invalid {what}: {reason}")]
    InvalidArgument {
        /// Which setting or argument.
        what: &'static str,
        /// What is wrong with it (the value included).
        reason: String,
    },
    /// Two sizes that must agree do not.
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// Which quantity has the wrong size.
        what: &'static str,
        /// The size that was required.
        expected: usize,
        /// The size that was given.
        got: usize,
    },
    /// A NaN or infinite value where a finite one is required.
    #[error("non-finite value {value} in {what} (index {index})")]
    NonFinite {
        /// Which input.
        what: &'static str,
        /// Index of the value (coordinate, or observation).
        index: usize,
        /// The value.
        value: f64,
    },
    /// A checkpoint was written by a run with another configuration or problem.
    #[error("checkpoint does not match this run: {field} is {in_checkpoint} in the checkpoint but {in_run} here")]
    CheckpointMismatch {
        /// The first differing field.
        field: String,
        /// Its value in the checkpoint (JSON).
        in_checkpoint: String,
        /// Its value in the configuration of this run (JSON).
        in_run: String,
    },
    /// Reading or writing a checkpoint failed.
    #[error("checkpoint {path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// What happened.
        reason: String,
    },
    /// A GP computation failed.
    #[error(transparent)]
    Gp(#[from] gp_core::GpError),
    /// An acquisition computation failed.
    #[error(transparent)]
    Acq(#[from] bo_acquisition::AcqError),
    /// A numerical failure (no candidate with a finite likelihood, ...).
    #[error("numerical failure in {what}: {reason}")]
    Numerical {
        /// Where.
        what: &'static str,
        /// What happened.
        reason: String,
    },
}

/// Result alias of this crate.
pub type Result<T> = std::result::Result<T, EboError>;

/// `Err(InvalidArgument)` unless `ok`.
pub(crate) fn ensure(ok: bool, what: &'static str, reason: impl FnOnce() -> String) -> Result<()> {
    if ok {
        Ok(())
    } else {
        Err(EboError::InvalidArgument {
            what,
            reason: reason(),
        })
    }
}

/// `Err(NonFinite)` at the first non-finite entry of `v`.
pub(crate) fn check_finite(what: &'static str, v: &[f64]) -> Result<()> {
    match v.iter().position(|x| !x.is_finite()) {
        Some(index) => Err(EboError::NonFinite {
            what,
            index,
            value: v[index],
        }),
        None => Ok(()),
    }
}
