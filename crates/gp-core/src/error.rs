//! The one error type of gp-core. Every variant names the offending value so that a user can
//! find it in their data without a debugger.

use thiserror::Error;

/// Everything that can go wrong when building, fitting or querying a GP.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum GpError {
    /// `fit` was given no observations.
    #[error("no data: a GP needs at least one observation")]
    NoData,
    /// Two sizes that must agree do not (e.g. rows of X vs length of y, or the kernel's
    /// input dimension vs the columns of X).
    #[error("dimension mismatch in {what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// Which quantity has the wrong size.
        what: &'static str,
        /// The size that was required.
        expected: usize,
        /// The size that was given.
        got: usize,
    },
    /// A NaN or infinite value in an input matrix or vector.
    #[error("non-finite value {value} in {what} at row {row}, column {col}")]
    NonFinite {
        /// Which input (`"X"`, `"y"`, `"x"`, ...).
        what: &'static str,
        /// Row (observation index, or element index for a vector).
        row: usize,
        /// Column (input dimension; 0 for a vector).
        col: usize,
        /// The offending value.
        value: f64,
    },
    /// Two identical input rows while the noise variance is too small to keep the Gram
    /// matrix non-singular (see `ExactGp::fit`).
    #[error("duplicate input points: rows {first} and {second} of X are identical and the noise variance {noise_var} is too small to tell them apart")]
    DuplicatePoints {
        /// First row index.
        first: usize,
        /// Second row index.
        second: usize,
        /// The noise variance in force.
        noise_var: f64,
    },
    /// A hyperparameter that must be positive and finite is not.
    #[error("invalid hyperparameter {name} = {value}: {reason}")]
    InvalidHyperparameter {
        /// Name of the hyperparameter (e.g. `"lengthscale[2]"`).
        name: String,
        /// The value given (in natural, not log, units where that applies).
        value: f64,
        /// What was expected.
        reason: &'static str,
    },
    /// The Gram matrix is not positive definite even after the jitter escalation.
    #[error("Gram matrix of size {n} is not positive definite: Cholesky failed at pivot {pivot} after {retries} jitter retries (last jitter {last_jitter:e} added to the diagonal)")]
    NotPositiveDefinite {
        /// Matrix size.
        n: usize,
        /// Index of the first non-positive pivot in the last attempt.
        pivot: usize,
        /// Number of retries with added jitter.
        retries: usize,
        /// The largest jitter tried.
        last_jitter: f64,
    },
    /// An argument outside its valid range (a group layout, a sampler setting, ...).
    #[error("invalid argument {what}: {reason}")]
    InvalidArgument {
        /// Which argument.
        what: &'static str,
        /// Why it is invalid.
        reason: String,
    },
    /// An optimiser or sampler produced a non-finite objective everywhere it looked.
    #[error("numerical failure in {what}: {reason}")]
    Numerical {
        /// Which computation.
        what: &'static str,
        /// What happened.
        reason: String,
    },
}

/// Shorthand for `Result<T, GpError>`.
pub type Result<T> = std::result::Result<T, GpError>;

/// Checks that every entry of a row-major slice view is finite.
pub(crate) fn check_finite_mat(what: &'static str, x: faer::MatRef<'_, f64>) -> Result<()> {
    for j in 0..x.ncols() {
        for i in 0..x.nrows() {
            let v = x[(i, j)];
            if !v.is_finite() {
                return Err(GpError::NonFinite {
                    what,
                    row: i,
                    col: j,
                    value: v,
                });
            }
        }
    }
    Ok(())
}

/// Checks that every entry of a vector is finite.
pub(crate) fn check_finite_vec(what: &'static str, y: &[f64]) -> Result<()> {
    match y.iter().position(|v| !v.is_finite()) {
        Some(i) => Err(GpError::NonFinite {
            what,
            row: i,
            col: 0,
            value: y[i],
        }),
        None => Ok(()),
    }
}
