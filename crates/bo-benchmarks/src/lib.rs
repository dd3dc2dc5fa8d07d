//! # bo-benchmarks
//!
//! Benchmark objectives for the BO, EBO and BOIDP code, all maximised and all implementing
//! [`bo_acquisition::Objective`]:
//!
//! * [`rover`]: the rover trajectory task, 60-D (ch. 8 §5.4), with its obstacle list as data
//!   ([`rover_obstacles`]);
//! * [`push`]: thin adapters that make kitchen-sim's pushing tasks (push-3D, push-4D,
//!   push-14D) `Objective`s;
//! * [`synthetic`]: the ch. 6 §7 test functions (Branin, Hartmann 3/6, Eggholder, Shekel,
//!   Michalewicz) and seeded GP / additive-GP prior draws with exact maxima;
//! * [`datasets`]: the Boston housing and breast-cancer CSVs of the ch. 6 E3 NN-tuning tasks;
//! * [`nn_tuning`]: those tasks as objectives (a `tanh` network trained by Levenberg–Marquardt
//!   with candle, scored on validation data);
//! * [`walker`]: the ch. 6 §7 planar biped walker, 25-D (the three-link walker of Westervelt
//!   et al. 2007 under a feedback-linearising controller, RK45 with event location; score:
//!   walking speed).

pub mod datasets;
pub mod nn_tuning;
pub mod push;
pub mod rover;
pub mod rover_obstacles;
pub mod synthetic;
pub mod walker;

pub use nn_tuning::{NnTask, NnTuning};
pub use push::{push14, push3, push3_random_goal, push4, push4_random_goal, PushObjective};
pub use rover::{EndpointMode, Rover60};
pub use walker::{Gait, Walker25};

/// The names most users need: `use bo_benchmarks::prelude::*;`.
pub mod prelude {
    pub use crate::nn_tuning::{NnTask, NnTuning};
    pub use crate::push::{
        push14, push3, push3_random_goal, push4, push4_random_goal, PushObjective,
    };
    pub use crate::rover::{EndpointMode, Rover60};
    pub use crate::synthetic::prelude::*;
    pub use crate::walker::{Gait, Walker25};
    pub use bo_acquisition::objective::{EvalError, Objective};
}
