//! One robot pushing one disc to a goal: push-3D and push-4D (thesis §6.6.5; ch. 6 spec §7
//! "Robot pushing 3-D / 4-D").
//!
//! The object is a disc (radius 1, density 0.05, friction 0.01) at the origin, the pusher a
//! rectangle with half-extents 0.3 × 1 (density 0.1, friction 0.1) placed at `(r_x, r_y)`.
//! The pusher tracks a constant velocity pointing at the object's start for `⌊10 t_r⌋` steps,
//! then everything coasts for 100 steps. Each push draws one `N(0, 0.1²)` perturbation per
//! velocity component. Reward `5 − ‖goal − final object centre‖`, `f* = 5`.
//!
//! * push-3D, `x = (r_x, r_y, t_r) ∈ [−5,5]² × [1,30]`: initial angle `atan(r_y/r_x)`,
//!   speed 5.
//! * push-4D, `x = (r_x, r_y, r_θ, t_r) ∈ [−5,5]² × [0,2π] × [1,30]`: initial angle `r_θ`,
//!   speed 10.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::rollout::{simulate, HandCommand, Rollout, Scene, HAND_GAIN, SETTLE_STEPS};
use super::task::{check_noise_sd, dist, hand_spec, noisy_velocity, object_spec, push_steps, Task};
use super::world::{Shape, WorldParams};
use crate::error::{check_box, SimError};

/// Largest reward of push-3D / push-4D (object exactly on the goal).
pub const SINGLE_PUSH_MAX_REWARD: f64 = 5.0;

/// Default execution noise of push-3D / push-4D: `N(0, 0.1²)` per velocity component.
pub const SINGLE_PUSH_NOISE_SD: f64 = 0.1;

/// Half-extents of the single-robot pusher (0.3 × 1).
pub const SINGLE_PUSHER_HALF_EXTENTS: [f64; 2] = [0.3, 1.0];

/// Radius of the pushed disc.
pub const SINGLE_OBJECT_RADIUS: f64 = 1.0;

const PUSH3_BOUNDS: [(f64, f64); 3] = [(-5.0, 5.0), (-5.0, 5.0), (1.0, 30.0)];
const PUSH4_BOUNDS: [(f64, f64); 4] = [
    (-5.0, 5.0),
    (-5.0, 5.0),
    (0.0, 2.0 * std::f64::consts::PI),
    (1.0, 30.0),
];

/// A goal drawn uniformly from `[−5, 5]²` with a seeded ChaCha8 stream (the thesis' "20
/// random goal locations"; goal `i` of an experiment can use seed `base + i`).
pub fn random_goal(seed: u64) -> [f64; 2] {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    [rng.random_range(-5.0..=5.0), rng.random_range(-5.0..=5.0)]
}

fn check_goal(goal: [f64; 2]) -> Result<[f64; 2], SimError> {
    crate::error::finite("goal x", goal[0])?;
    crate::error::finite("goal y", goal[1])?;
    Ok(goal)
}

/// One single-robot push, before simulation.
struct SinglePush {
    task: &'static str,
    position: [f64; 2],
    angle: f64,
    speed: f64,
    duration: f64,
    goal: [f64; 2],
    noise_sd: f64,
}

/// Shared rollout of push-3D and push-4D.
fn single_push(
    push: SinglePush,
    mut noise: Option<&mut dyn RngCore>,
    world: &WorldParams,
    record_every: Option<usize>,
) -> Result<(f64, Rollout), SimError> {
    let SinglePush {
        task,
        position,
        angle,
        speed,
        duration,
        goal,
        noise_sd,
    } = push;
    // The fields are public: re-check what a caller may have set after construction.
    check_goal(goal)?;
    check_noise_sd(noise_sd)?;
    let norm = position[0].hypot(position[1]);
    if norm < 1e-9 {
        return Err(SimError::DegenerateAction {
            task,
            reason: format!(
                "pusher at ({}, {}) sits on the object centre: the push direction is undefined",
                position[0], position[1]
            ),
        });
    }
    let v = [-speed * position[0] / norm, -speed * position[1] / norm];
    let target = noisy_velocity(v, noise_sd, &mut noise);
    let scene = Scene {
        objects: vec![object_spec(
            "disc",
            Shape::Disc {
                radius: SINGLE_OBJECT_RADIUS,
            },
            [0.0, 0.0],
        )],
        hands: vec![(
            hand_spec("pusher", SINGLE_PUSHER_HALF_EXTENTS, position, angle),
            HandCommand {
                target_linvel: target,
                target_angvel: 0.0,
                steps: push_steps(duration),
            },
        )],
        gain: HAND_GAIN,
        settle_steps: SETTLE_STEPS,
    };
    let rollout = simulate(&scene, world, record_every)?;
    let reward = SINGLE_PUSH_MAX_REWARD - dist(goal, rollout.object_position(0));
    Ok((reward, rollout))
}

/// Push-3D: `x = (r_x, r_y, t_r)`, reward `5 − ‖goal − final‖`.
#[derive(Debug, Clone, PartialEq)]
pub struct Push3 {
    /// Goal of the disc.
    pub goal: [f64; 2],
    /// Standard deviation of the velocity noise (0.1 in the thesis; 0 disables it).
    pub velocity_noise_sd: f64,
    /// Solver settings.
    pub world: WorldParams,
}

impl Push3 {
    /// The thesis task with goal `goal`.
    pub fn new(goal: [f64; 2]) -> Result<Self, SimError> {
        Ok(Push3 {
            goal: check_goal(goal)?,
            velocity_noise_sd: SINGLE_PUSH_NOISE_SD,
            world: WorldParams::box2d_like(),
        })
    }

    /// The thesis task with a goal drawn by [`random_goal`]`(seed)`.
    pub fn with_random_goal(seed: u64) -> Self {
        Push3 {
            goal: random_goal(seed),
            velocity_noise_sd: SINGLE_PUSH_NOISE_SD,
            world: WorldParams::box2d_like(),
        }
    }

    /// Same task with another velocity-noise level.
    pub fn with_noise_sd(mut self, sd: f64) -> Result<Self, SimError> {
        self.velocity_noise_sd = check_noise_sd(sd)?;
        Ok(self)
    }
}

impl Task for Push3 {
    fn name(&self) -> &'static str {
        "push3"
    }

    fn bounds(&self) -> &[(f64, f64)] {
        &PUSH3_BOUNDS
    }

    fn max_reward(&self) -> Option<f64> {
        Some(SINGLE_PUSH_MAX_REWARD)
    }

    fn goals(&self) -> Vec<[f64; 2]> {
        vec![self.goal]
    }

    fn rollout(
        &self,
        x: &[f64],
        noise: Option<&mut dyn RngCore>,
        record_every: Option<usize>,
    ) -> Result<(f64, Rollout), SimError> {
        check_box(self.name(), x, self.bounds())?;
        // atan (not atan2), as in the thesis code; r_x = 0 gives ±π/2.
        let angle = (x[1] / x[0]).atan();
        let push = SinglePush {
            task: self.name(),
            position: [x[0], x[1]],
            angle: if angle.is_finite() { angle } else { 0.0 },
            speed: 5.0,
            duration: x[2],
            goal: self.goal,
            noise_sd: self.velocity_noise_sd,
        };
        single_push(push, noise, &self.world, record_every)
    }
}

/// Push-4D: `x = (r_x, r_y, r_θ, t_r)`, reward `5 − ‖goal − final‖`.
#[derive(Debug, Clone, PartialEq)]
pub struct Push4 {
    /// Goal of the disc.
    pub goal: [f64; 2],
    /// Standard deviation of the velocity noise (0.1 in the thesis; 0 disables it).
    pub velocity_noise_sd: f64,
    /// Solver settings.
    pub world: WorldParams,
}

impl Push4 {
    /// The thesis task with goal `goal`.
    pub fn new(goal: [f64; 2]) -> Result<Self, SimError> {
        Ok(Push4 {
            goal: check_goal(goal)?,
            velocity_noise_sd: SINGLE_PUSH_NOISE_SD,
            world: WorldParams::box2d_like(),
        })
    }

    /// The thesis task with a goal drawn by [`random_goal`]`(seed)`.
    pub fn with_random_goal(seed: u64) -> Self {
        Push4 {
            goal: random_goal(seed),
            velocity_noise_sd: SINGLE_PUSH_NOISE_SD,
            world: WorldParams::box2d_like(),
        }
    }

    /// Same task with another velocity-noise level.
    pub fn with_noise_sd(mut self, sd: f64) -> Result<Self, SimError> {
        self.velocity_noise_sd = check_noise_sd(sd)?;
        Ok(self)
    }
}

impl Task for Push4 {
    fn name(&self) -> &'static str {
        "push4"
    }

    fn bounds(&self) -> &[(f64, f64)] {
        &PUSH4_BOUNDS
    }

    fn max_reward(&self) -> Option<f64> {
        Some(SINGLE_PUSH_MAX_REWARD)
    }

    fn goals(&self) -> Vec<[f64; 2]> {
        vec![self.goal]
    }

    fn rollout(
        &self,
        x: &[f64],
        noise: Option<&mut dyn RngCore>,
        record_every: Option<usize>,
    ) -> Result<(f64, Rollout), SimError> {
        check_box(self.name(), x, self.bounds())?;
        let push = SinglePush {
            task: self.name(),
            position: [x[0], x[1]],
            angle: x[2],
            speed: 10.0,
            duration: x[3],
            goal: self.goal,
            noise_sd: self.velocity_noise_sd,
        };
        single_push(push, noise, &self.world, record_every)
    }
}
