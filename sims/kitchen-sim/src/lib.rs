//! # kitchen-sim
//!
//! Physics worlds for the thesis' robot tasks, as plain reward functions and transition
//! samplers (no GP or BO code; `bo-benchmarks` adapts them to `Objective`s).
//!
//! * [`push`]: rapier2d pushing worlds — push-3D / push-4D (ch. 6), two-robot push-14D
//!   (ch. 6 and 8) and the multi-modal disc-pushing transitions with obstacles (ch. 5).
//! * [`k2d`]: Kitchen2D (ch. 3) — gripper, cups, spoon, stirrer, coaster, faucet and liquid
//!   particles; the nine primitives; pour, scoop and push as score functions over (θ, α).
//!
//! Every task checks its input (dimension, finiteness, box) and returns a [`SimError`] that
//! names the offending value; a simulation that produces a non-finite or exploded state is an
//! error too, never a returned number. With noise off, every call is bit-for-bit
//! deterministic.
//!
//! ```
//! use kitchen_sim::prelude::*;
//! let task = Push14::new();
//! let x = [-1.5, 1.4, 9.0, 3.4, 5.0, 5.1, 1.2, -3.0, -5.0, 9.0, 6.0, 0.0, 0.0, 0.0];
//! let r = task.reward(&x, None).unwrap();
//! assert!(r <= task.max_reward().unwrap());
//! ```

pub mod error;
pub mod k2d;
pub mod k3d;
pub mod push;

pub use error::{check_box, SimError};

/// The names most users need: `use kitchen_sim::prelude::*;`.
pub mod prelude {
    pub use crate::error::{check_box, SimError};
    pub use crate::k2d::{
        K2dError, Outcome, Pose as K2dPose, PourTask, Primitive, PushTask, ScoopTask, ScoreTask,
        World as Kitchen2D,
    };
    pub use crate::push::{
        push14_max_reward, random_goal, simulate, BodyId, BodyRole, BodySpec, BodyState,
        DiscPushAction, DiscPushOutcome, DiscPushParams, DiscPushWorld, Frame, GroundFriction,
        HandCommand, Push14, Push3, Push4, PushWorld, Rect, Rollout, Scene, Shape, Task,
        WorldParams, Wrench,
    };
}
