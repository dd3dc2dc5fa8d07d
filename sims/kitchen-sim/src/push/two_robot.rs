//! Two robots pushing two objects: the 14-D benchmark of ch. 6 (E6) and ch. 8 (E3, E6)
//! (ch. 8 spec §5.3; ch. 6 spec §7 "Two-robot pushing, 14-D").
//!
//! Objects: a 1 × 1 box (half-extents 0.5) starting at `s₁ = (0, 2)` with goal
//! `g₁ = (4, 3.5)`, and a disc of radius 1 at `s₂ = (0, −2)` with goal `g₂ = (−4, 3.5)`
//! (both density 0.05, friction 0.01, ground friction 5 / 2). Hands: rectangles with
//! half-extents 1 × 0.3 (density 0.1, friction 0.1, ground friction 2 / 2).
//!
//! Parameters, in this order:
//! `[rx1, ry1, vx1, vy1, τ1, θ1, rx2, ry2, vx2, vy2, τ2, θ2, ω1, ω2]` with lower bounds
//! `[−5,−5,−10,−10,2,0,−5,−5,−10,−10,2,0,−5,−5]` and upper bounds
//! `[5,5,10,10,30,2π,5,5,10,10,30,2π,5,5]`: hand pose (position, angle θ), target linear
//! velocity, push duration τ (`⌊10τ⌋` steps) and target angular velocity ω. The target linear
//! velocities get `N(0, 0.01²)` noise once per rollout. Reward
//! `r = ‖g₁−s₁‖ + ‖g₂−s₂‖ − ‖g₁−e₁‖ − ‖g₂−e₂‖` (`e` = final object centres), at most
//! `f* = √18.25 + √46.25 ≈ 11.0727`.

use rand::RngCore;

use super::rollout::{simulate, HandCommand, Rollout, Scene, HAND_GAIN, SETTLE_STEPS};
use super::task::{check_noise_sd, dist, hand_spec, noisy_velocity, object_spec, push_steps, Task};
use super::world::{Shape, WorldParams};
use crate::error::{check_box, SimError};

/// Start of the box (object 1).
pub const PUSH14_BOX_START: [f64; 2] = [0.0, 2.0];
/// Goal of the box.
pub const PUSH14_BOX_GOAL: [f64; 2] = [4.0, 3.5];
/// Start of the disc (object 2).
pub const PUSH14_DISC_START: [f64; 2] = [0.0, -2.0];
/// Goal of the disc.
pub const PUSH14_DISC_GOAL: [f64; 2] = [-4.0, 3.5];
/// Half-extents of the box.
pub const PUSH14_BOX_HALF_EXTENTS: [f64; 2] = [0.5, 0.5];
/// Radius of the disc.
pub const PUSH14_DISC_RADIUS: f64 = 1.0;
/// Half-extents of both hands.
pub const PUSH14_HAND_HALF_EXTENTS: [f64; 2] = [1.0, 0.3];
/// Default velocity noise, `N(0, 0.01²)` per component.
pub const PUSH14_NOISE_SD: f64 = 0.01;

/// Lower bounds of the 14 parameters.
pub const PUSH14_LOWER: [f64; 14] = [
    -5.0, -5.0, -10.0, -10.0, 2.0, 0.0, -5.0, -5.0, -10.0, -10.0, 2.0, 0.0, -5.0, -5.0,
];
/// Upper bounds of the 14 parameters.
pub const PUSH14_UPPER: [f64; 14] = [
    5.0,
    5.0,
    10.0,
    10.0,
    30.0,
    2.0 * std::f64::consts::PI,
    5.0,
    5.0,
    10.0,
    10.0,
    30.0,
    2.0 * std::f64::consts::PI,
    5.0,
    5.0,
];

/// Names of the 14 parameters, in order.
pub const PUSH14_PARAM_NAMES: [&str; 14] = [
    "rx1", "ry1", "vx1", "vy1", "tau1", "theta1", "rx2", "ry2", "vx2", "vy2", "tau2", "theta2",
    "omega1", "omega2",
];

/// `f* = ‖g₁ − s₁‖ + ‖g₂ − s₂‖ = √18.25 + √46.25`.
pub fn push14_max_reward() -> f64 {
    dist(PUSH14_BOX_GOAL, PUSH14_BOX_START) + dist(PUSH14_DISC_GOAL, PUSH14_DISC_START)
}

/// The 14-D two-robot pushing task.
#[derive(Debug, Clone, PartialEq)]
pub struct Push14 {
    /// Standard deviation of the target-velocity noise (0.01 in the thesis; 0 disables it).
    pub velocity_noise_sd: f64,
    /// Solver settings.
    pub world: WorldParams,
    bounds: [(f64, f64); 14],
}

impl Default for Push14 {
    fn default() -> Self {
        Self::new()
    }
}

impl Push14 {
    /// The thesis task.
    pub fn new() -> Self {
        let mut bounds = [(0.0, 0.0); 14];
        for (b, (&lo, &hi)) in bounds
            .iter_mut()
            .zip(PUSH14_LOWER.iter().zip(&PUSH14_UPPER))
        {
            *b = (lo, hi);
        }
        Push14 {
            velocity_noise_sd: PUSH14_NOISE_SD,
            world: WorldParams::box2d_like(),
            bounds,
        }
    }

    /// Same task with another velocity-noise level.
    pub fn with_noise_sd(mut self, sd: f64) -> Result<Self, SimError> {
        self.velocity_noise_sd = check_noise_sd(sd)?;
        Ok(self)
    }
}

impl Task for Push14 {
    fn name(&self) -> &'static str {
        "push14"
    }

    fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }

    fn max_reward(&self) -> Option<f64> {
        Some(push14_max_reward())
    }

    fn goals(&self) -> Vec<[f64; 2]> {
        vec![PUSH14_BOX_GOAL, PUSH14_DISC_GOAL]
    }

    fn rollout(
        &self,
        x: &[f64],
        mut noise: Option<&mut dyn RngCore>,
        record_every: Option<usize>,
    ) -> Result<(f64, Rollout), SimError> {
        check_box(self.name(), x, self.bounds())?;
        // The field is public: re-check what a caller may have set after construction.
        check_noise_sd(self.velocity_noise_sd)?;
        // Noise order as in the thesis code: hand 1's (vx, vy), then hand 2's.
        let v1 = noisy_velocity([x[2], x[3]], self.velocity_noise_sd, &mut noise);
        let v2 = noisy_velocity([x[8], x[9]], self.velocity_noise_sd, &mut noise);
        let scene = Scene {
            objects: vec![
                object_spec(
                    "box",
                    Shape::Rect {
                        half_extents: PUSH14_BOX_HALF_EXTENTS,
                    },
                    PUSH14_BOX_START,
                ),
                object_spec(
                    "disc",
                    Shape::Disc {
                        radius: PUSH14_DISC_RADIUS,
                    },
                    PUSH14_DISC_START,
                ),
            ],
            hands: vec![
                (
                    hand_spec("hand 1", PUSH14_HAND_HALF_EXTENTS, [x[0], x[1]], x[5]),
                    HandCommand {
                        target_linvel: v1,
                        target_angvel: x[12],
                        steps: push_steps(x[4]),
                    },
                ),
                (
                    hand_spec("hand 2", PUSH14_HAND_HALF_EXTENTS, [x[6], x[7]], x[11]),
                    HandCommand {
                        target_linvel: v2,
                        target_angvel: x[13],
                        steps: push_steps(x[10]),
                    },
                ),
            ],
            gain: HAND_GAIN,
            settle_steps: SETTLE_STEPS,
        };
        let rollout = simulate(&scene, &self.world, record_every)?;
        let reward = push14_max_reward()
            - dist(PUSH14_BOX_GOAL, rollout.object_position(0))
            - dist(PUSH14_DISC_GOAL, rollout.object_position(1));
        Ok((reward, rollout))
    }
}
