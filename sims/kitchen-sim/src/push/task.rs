//! The common face of the pushing tasks, and the materials of the thesis' Box2D setups.

use rand::RngCore;
use rand_distr::{Distribution, Normal};

use super::rollout::Rollout;
use super::world::{BodyRole, BodySpec, GroundFriction, Shape};
use crate::error::SimError;

/// A pushing task as a plain reward function over a box of action parameters.
///
/// `reward(x, None)` is the noise-free, bit-for-bit deterministic value; with
/// `Some(rng)` the task's execution noise is drawn from `rng` (the thesis' stochastic `f`).
pub trait Task: Send + Sync {
    /// Short name ("push3", "push14", ...).
    fn name(&self) -> &'static str;

    /// The parameter box, in the task's own units and order.
    fn bounds(&self) -> &[(f64, f64)];

    /// Largest achievable reward, where known (`f*`).
    fn max_reward(&self) -> Option<f64>;

    /// Goal positions of the objects (for pictures), in object order.
    fn goals(&self) -> Vec<[f64; 2]>;

    /// Simulates action `x`; returns the reward and the rollout. `record_every = Some(k)`
    /// keeps a frame every `k` steps.
    fn rollout(
        &self,
        x: &[f64],
        noise: Option<&mut dyn RngCore>,
        record_every: Option<usize>,
    ) -> Result<(f64, Rollout), SimError>;

    /// The reward of action `x` (see the trait docs for `noise`).
    fn reward(&self, x: &[f64], noise: Option<&mut dyn RngCore>) -> Result<f64, SimError> {
        self.rollout(x, noise, None).map(|(r, _)| r)
    }
}

/// Box2D friction-joint limits of the thesis' pushed objects (max force 5, max torque 2).
pub const OBJECT_GROUND: GroundFriction = GroundFriction {
    max_force: 5.0,
    max_torque: 2.0,
};

/// Box2D friction-joint limits of the thesis' hands (max force 2, max torque 2).
pub const HAND_GROUND: GroundFriction = GroundFriction {
    max_force: 2.0,
    max_torque: 2.0,
};

/// Density of the pushed objects (0.05).
pub const OBJECT_DENSITY: f64 = 0.05;
/// Body–body friction of the pushed objects (0.01).
pub const OBJECT_FRICTION: f64 = 0.01;
/// Density of the hands (0.1).
pub const HAND_DENSITY: f64 = 0.1;
/// Body–body friction of the hands (0.1).
pub const HAND_FRICTION: f64 = 0.1;

/// A pushed object of the thesis' setups at `position`.
pub fn object_spec(name: &str, shape: Shape, position: [f64; 2]) -> BodySpec {
    BodySpec {
        name: name.to_string(),
        role: BodyRole::Object,
        shape,
        density: OBJECT_DENSITY,
        friction: OBJECT_FRICTION,
        ground: OBJECT_GROUND,
        position,
        angle: 0.0,
    }
}

/// A rectangular hand of the thesis' setups.
pub fn hand_spec(name: &str, half_extents: [f64; 2], position: [f64; 2], angle: f64) -> BodySpec {
    BodySpec {
        name: name.to_string(),
        role: BodyRole::Pusher,
        shape: Shape::Rect { half_extents },
        density: HAND_DENSITY,
        friction: HAND_FRICTION,
        ground: HAND_GROUND,
        position,
        angle,
    }
}

/// Number of steps of a push of duration parameter `tau`: `⌊10 τ⌋` (the thesis code's
/// `int(tau * 10)`).
pub fn push_steps(tau: f64) -> usize {
    (10.0 * tau).floor() as usize
}

/// Adds independent `N(0, sd²)` noise to each component of `v` when `rng` is given and
/// `sd > 0`; otherwise returns `v` unchanged and draws nothing.
pub fn noisy_velocity(v: [f64; 2], sd: f64, rng: &mut Option<&mut dyn RngCore>) -> [f64; 2] {
    match rng {
        Some(rng) if sd > 0.0 => {
            // sd is validated finite and positive by the tasks' constructors.
            let normal = Normal::new(0.0, sd).expect("finite positive sd");
            [v[0] + normal.sample(rng), v[1] + normal.sample(rng)]
        }
        _ => v,
    }
}

/// Validates a noise standard deviation (finite, ≥ 0).
pub(crate) fn check_noise_sd(sd: f64) -> Result<f64, SimError> {
    crate::error::non_negative("velocity noise sd", sd)
}

/// Euclidean distance.
pub(crate) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}
