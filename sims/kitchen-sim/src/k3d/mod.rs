//! Kitchen3D on rapier3d with a URDF PR2 (thesis ch. 3, §3.4.2; ch. 3 spec §4.5 and §6; see
//! `docs/kitchen3d.md`).
//!
//! * [`model`]: the shipped PR2 URDF (`data/pr2/pr2.urdf`, derived by `cargo xtask pr2-urdf`
//!   from the reference facts), read with `urdf-rs`, forward kinematics with `k`.
//! * [`ik`]: damped-least-squares IK with joint limits and random restarts.
//! * [`collision`]: parry3d self-collision (adjacent links filtered) and robot-vs-scene checks.
//! * [`rrt`]: RRT-Connect with shortcut smoothing, for an arm's joints and for the base.
//! * [`world`]: the rapier3d kitchen — table, cups, bowls, spoon, stirrer, block, granular
//!   particles — with the PR2's links as kinematic bodies.
//! * [`primitives`]: move arm, move base, pick, place, push, stir; [`tasks`]: pour (11-D) and
//!   scoop (8-D) as score functions over `(θ | α)`.
//! * [`render`]: a software renderer to PNG from a fixed camera.
pub mod collision;
pub mod error;
pub mod ik;
pub mod model;
pub mod primitives;
pub mod render;
pub mod rrt;
pub mod tasks;
pub mod world;

pub use collision::{CollisionModel, Obstacle};
pub use error::K3dError;
pub use ik::{solve_ik, IkSettings, IkSolution};
pub use model::{Arm, Iso, JointInfo, LinkShape, Pr2, PR2_URDF};
pub use rrt::{plan_arm, plan_base, rrt_connect, RrtSettings};
pub use tasks::{Outcome3d, Pour3d, Scoop3d, Task3d};
pub use world::{ObjectId, ObjectKind, World, WorldSettings};
