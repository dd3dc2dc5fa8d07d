//! Kitchen2D on rapier2d (thesis §3.4.1; ch. 3 spec §4.1–4.4, §4.7).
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
