//! Kitchen2D on rapier2d (thesis §3.4.1; ch. 3 spec §4.1–4.4, §4.7; see `docs/kitchen2d.md`).
//!
//! * [`world`]: the rapier world — table, walls, objects ([`objects`]), liquid particles, the
//!   faucet — and the kinematic gripper ([`gripper`]).
//! * [`collision`] and [`rrt`]: collision checks in a static copy of the world and the
//!   bi-directional RRT; [`dmp`]: the scoop's trajectory tracker.
//! * [`primitives`]: move, pick, place, push, fill, pour, scoop, dump, stir.
//! * [`scores`] and [`tasks`]: the score functions `g` and pour / scoop / push as
//!   [`ScoreTask`]s over `(θ | α)` with the spec's layouts and ranges.
//! * [`scene`]: the coffee task's kitchen; [`render`]: PNG strips and GIFs.
//!
//! ```no_run
//! use kitchen_sim::k2d::{PourTask, ScoreTask};
//! let pour = PourTask::default();
//! let g = pour.score(&[0.5, 2.5, 9.0, 3.1, 5.0, 4.0, 3.5, 4.0], 0).unwrap();
//! assert!(g > 0.0); // all 500 particles reach the target cup
//! ```
pub mod collision;
pub mod consts;
pub mod dmp;
pub mod error;
pub mod geometry;
pub mod gripper;
pub mod objects;
pub mod primitives;
pub mod render;
pub mod rrt;
pub mod scene;
pub mod scores;
pub mod tasks;
pub mod world;

pub use collision::{CollisionChecker, StaticCopy};
pub use error::K2dError;
pub use geometry::{Part, Pose};
pub use objects::{BlockSpec, CupSpec, FaucetSpec, ObjectKind, SpoonSpec, StirrerSpec};
pub use primitives::{Outcome, Primitive};
pub use scene::{coffee_scene, CoffeeSceneConfig};
pub use tasks::{Evaluation, PourTask, PushTask, ScoopTask, ScoreTask};
pub use world::{Liquid, Object, ObjectId, Snapshot, World, WorldSettings};
