//! # tamp-stream
//!
//! A STRIPStream / PDDLStream-style planner (thesis ch. 3 §3.1; Garrett, Lozano-Pérez and
//! Kaelbling, ICAPS 2020). Symbolic actions are written in PDDL; their continuous parameters
//! (poses, grasps, configurations, controls) come from *streams*: conditional generators
//! declared in a `stream.pddl` file and implemented in Rust.
//!
//! Layers, bottom up:
//! - [`pddl`]: s-expression reader with line/column errors, the AST, file parsers;
//! - [`model`]: typing and validation (undefined names, arities, types);
//! - [`normalize`]: compiles away quantifiers, implications and disjunctions;
//! - [`ground`]: relaxed-reachability grounding, ground axioms;
//! - [`search`]: GBFS and A* with h_max / h_add / h_FF, helpful actions, lazy evaluation;
//! - [`validate`]: an independent plan validator on the AST;
//! - [`planner`]: plain classical planning;
//! - [`stream`]: stream declarations, the [`stream::StreamFn`] trait, registry, statistics;
//! - [`algorithms`]: the incremental and focused algorithms for problems with streams.
//!
//! Library code never prints; it logs through `tracing`. Everything is deterministic for a
//! given seed.

pub mod algorithms;
pub mod bitset;
pub mod domains;
pub mod error;
pub mod fxhash;
pub mod ground;
pub mod model;
pub mod normalize;
pub mod pddl;
pub mod planner;
pub mod search;
pub mod stream;
pub mod validate;

/// The items most programs need.
pub mod prelude {
    pub use crate::algorithms::{
        solve_focused, solve_incremental, FocusedOptions, IncrementalOptions, RunStats, TampPlan,
        TampProblem, TampSolution, TampStep,
    };
    pub use crate::error::{Error, ModelError, ParseError, StreamError};
    pub use crate::planner::{solve_pddl, Outcome, PddlSolution, PddlTask, Plan};
    pub use crate::search::{Algorithm, HeuristicKind, Limit, SearchOptions};
    pub use crate::stream::{
        Batch, Feedback, PlanContext, StreamFn, StreamInstance, StreamRegistry, StreamStats, Value,
    };
    pub use crate::validate::{PlanStep, ValidationError};
}
