//! Pushing worlds: the physics ([`world`]), the open-loop hand rollouts ([`rollout`]), the
//! benchmark tasks push-3D / push-4D ([`single`]) and push-14D ([`two_robot`]), and the
//! ch. 5 disc-pushing transition sampler with obstacles ([`disc`]).

pub mod disc;
pub mod rollout;
pub mod single;
pub mod task;
pub mod two_robot;
pub mod world;

pub use disc::{
    DiscPushAction, DiscPushNoise, DiscPushOutcome, DiscPushParams, DiscPushSample, DiscPushWorld,
    DISC_PUSH_BOUNDS, MAP_M2_GOAL, MAP_M2_START,
};
pub use rollout::{simulate, Frame, HandCommand, Rollout, Scene, HAND_GAIN, SETTLE_STEPS};
pub use single::{random_goal, Push3, Push4, SINGLE_PUSH_MAX_REWARD};
pub use task::Task;
pub use two_robot::{push14_max_reward, Push14, PUSH14_PARAM_NAMES};
pub use world::{
    BodyId, BodyRole, BodySpec, BodyState, GroundFriction, PushWorld, Rect, Shape, WorldParams,
    Wrench,
};
