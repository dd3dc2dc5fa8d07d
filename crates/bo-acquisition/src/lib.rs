//! # bo-acquisition
//!
//! Bayesian optimisation on top of `gp-core`. For now this crate holds the [`Objective`]
//! trait — the interface every benchmark, simulator task and user experiment implements —
//! and the unit-cube mapping that the BO loop applies to every box (thesis ch. 6 §0).

pub mod objective;

pub use objective::{check_input, from_unit, to_unit, EvalError, Objective};

/// The names most users need: `use bo_acquisition::prelude::*;`.
pub mod prelude {
    pub use crate::objective::{check_input, from_unit, to_unit, EvalError, Objective};
}
