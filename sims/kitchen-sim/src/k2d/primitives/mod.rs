//! The nine motor primitives of Kitchen2D (thesis §3.4.1, spec §4.1 and §4.7): move, pick,
//! place, push, fill ([`handling`]) and pour, scoop, dump, stir ([`liquid`]).
//!
//! Each one is `execute(world, params) -> Result<Outcome, K2dError>`. `Err` is for input that
//! makes no sense (NaN, a ratio outside `[0, 1]`, an object not in the scene, holding the wrong
//! thing); a request that is well formed but cannot be carried out (no collision-free path, a
//! start pose in collision) is an [`Outcome`] with `legal = false` and score −1, reached
//! without simulating the action itself (spec §7 pitfall 20).

pub mod handling;
pub mod liquid;

pub use handling::{
    Fill, FillParams, Move, MoveParams, Pick, PickParams, Place, PlaceParams, Push, PushParams,
};
pub use liquid::{
    Dump, DumpParams, Pour, PourConfig, PourParams, Scoop, ScoopConfig, ScoopParams, Stir,
    StirParams,
};

use super::collision::StaticCopy;
use super::consts::*;
use super::error::K2dError;
use super::geometry::Pose;
use super::rrt::{plan_motion, RrtSettings};
use super::world::{ObjectId, World};

/// What executing a primitive achieved.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome {
    /// Whether the action could be started (poses and paths collision-free); if not, nothing
    /// of the action itself was simulated.
    pub legal: bool,
    /// The primitive's score: `g` of spec §4.2–4.4 for pour, scoop and push; otherwise the
    /// measure below, or ±1 for pass/fail primitives. −1 when illegal.
    pub score: f64,
    /// Whether the primitive achieved its effect (`score > 0` for the learned ones).
    pub success: bool,
    /// The raw quantity behind the score (fraction poured, fill fraction, distance, ...).
    pub measure: f64,
    /// Physics steps simulated by this call.
    pub steps: usize,
    /// Why it was illegal or failed, when it was.
    pub reason: Option<&'static str>,
}

impl Outcome {
    /// An illegal request: score −1, nothing simulated beyond `steps`.
    pub fn illegal(reason: &'static str, steps: usize) -> Self {
        Self {
            legal: false,
            score: -1.0,
            success: false,
            measure: 0.0,
            steps,
            reason: Some(reason),
        }
    }

    /// A pass/fail result: score 1 or −1.
    pub fn pass_fail(ok: bool, measure: f64, steps: usize, reason: &'static str) -> Self {
        Self {
            legal: true,
            score: if ok { 1.0 } else { -1.0 },
            success: ok,
            measure,
            steps,
            reason: if ok { None } else { Some(reason) },
        }
    }
}

/// A parameterized motor primitive (spec §6).
pub trait Primitive {
    /// Its parameters.
    type P;
    /// Short name.
    fn name(&self) -> &'static str;
    /// Runs the primitive in `world`.
    fn execute(&self, world: &mut World, params: &Self::P) -> Result<Outcome, K2dError>;
}

/// How primitives move the gripper between their key poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionConfig {
    /// Gripper speed along planned paths (per coordinate).
    pub speed: f64,
    /// Motion planner settings.
    pub rrt: RrtSettings,
    /// Clearance the planner keeps from obstacles.
    pub margin: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            speed: MOVE_SPEED,
            rrt: RrtSettings::default(),
            margin: 0.0,
        }
    }
}

/// Plans with the bi-directional RRT in a static copy of the world (ignoring `ignore`) and
/// follows the path; `Ok(None)` when no path is found (nothing simulated). A goal within the
/// reference code's 0.1 of the current pose is reached by a straight move.
pub fn go_to(
    world: &mut World,
    goal: Pose,
    motion_angle: f64,
    cfg: &MotionConfig,
    ignore: &[ObjectId],
) -> Result<Option<usize>, K2dError> {
    let start = world.gripper_pose();
    if !goal.is_finite() || !motion_angle.is_finite() {
        return Err(K2dError::InvalidParameter {
            what: "motion goal",
            value: f64::NAN,
            reason: "must be finite",
        });
    }
    cfg.rrt.validate()?;
    super::error::positive("motion speed", cfg.speed)?;
    if start.metric(&goal) < 0.1 {
        return world.move_gripper_linear(goal, cfg.speed).map(Some);
    }
    let checker = StaticCopy::of_world(world, ignore).with_margin(cfg.margin);
    let Some(path) = plan_motion(
        &checker,
        start,
        goal,
        motion_angle,
        &cfg.rrt,
        &mut world.rng,
    ) else {
        return Ok(None);
    };
    let mut steps = 0;
    for wp in path.iter().skip(1) {
        steps += world.move_gripper_linear(*wp, cfg.speed)?;
    }
    Ok(Some(steps))
}

/// Checks that `value` lies in `[lo, hi]` (and is finite).
pub(crate) fn check_in(what: &'static str, value: f64, lo: f64, hi: f64) -> Result<f64, K2dError> {
    if !value.is_finite() {
        return Err(K2dError::InvalidParameter {
            what,
            value,
            reason: "must be finite",
        });
    }
    if value < lo || value > hi {
        return Err(K2dError::ParameterOutOfRange {
            what,
            value,
            lo,
            hi,
        });
    }
    Ok(value)
}
