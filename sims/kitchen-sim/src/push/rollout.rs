//! Open-loop hand rollouts: the control loop shared by push-3D, push-4D and push-14D.
//!
//! The thesis' Box2D code (ch. 6 spec §7, ch. 8 spec §5.3) drives each hand for `steps_i`
//! steps with the wrench `F = m (v_target − v)·30`, `τ = m (ω_target − ω)·30` (the hand's
//! *mass* in both, not its inertia), then stops actuating and lets everything coast for 100
//! more steps: `max_i steps_i + 100` steps in total.

use super::world::{BodyId, BodySpec, BodyState, PushWorld, WorldParams, Wrench};
use crate::error::SimError;

/// Gain of the hands' velocity controller (`forceunit = 30` in the thesis code).
pub const HAND_GAIN: f64 = 30.0;

/// Steps simulated after the last hand stops actuating.
pub const SETTLE_STEPS: usize = 100;

/// What one hand does: track a velocity for a number of steps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandCommand {
    /// Target linear velocity (already including any execution noise).
    pub target_linvel: [f64; 2],
    /// Target angular velocity.
    pub target_angvel: f64,
    /// Number of actuated steps.
    pub steps: usize,
}

/// A pushing scene: objects, hands with their commands, and the controller settings.
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Pushed objects.
    pub objects: Vec<BodySpec>,
    /// Hands and what each does.
    pub hands: Vec<(BodySpec, HandCommand)>,
    /// Controller gain ([`HAND_GAIN`]).
    pub gain: f64,
    /// Steps after the last actuated step ([`SETTLE_STEPS`]).
    pub settle_steps: usize,
}

/// Poses of all bodies at one instant, in scene order (objects, then hands).
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Steps done when the frame was taken.
    pub step: usize,
    /// `(centre, angle)` per body.
    pub poses: Vec<([f64; 2], f64)>,
    /// Total kinetic energy of the world at that instant.
    pub kinetic_energy: f64,
}

/// The result of a rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    /// Body specifications in scene order (objects, then hands), for drawing.
    pub bodies: Vec<BodySpec>,
    /// Number of objects (the first `n_objects` entries of `bodies`).
    pub n_objects: usize,
    /// Final state of every body, in scene order.
    pub final_states: Vec<BodyState>,
    /// Recorded frames (empty unless asked for), the first at step 0, the last at the end.
    pub frames: Vec<Frame>,
    /// Total steps simulated.
    pub steps: usize,
    /// Largest total kinetic energy seen after any step.
    pub max_kinetic_energy: f64,
}

impl Rollout {
    /// Final centre of object `i`.
    pub fn object_position(&self, i: usize) -> [f64; 2] {
        self.final_states[i].position
    }
}

/// Runs a scene: `max_i steps_i + settle_steps` steps; hand `i` gets its wrench while
/// `t < steps_i`. With `record_every = Some(k)`, a frame is kept every `k` steps.
pub fn simulate(
    scene: &Scene,
    params: &WorldParams,
    record_every: Option<usize>,
) -> Result<Rollout, SimError> {
    let mut world = PushWorld::new(*params)?;
    let mut ids = Vec::with_capacity(scene.objects.len() + scene.hands.len());
    for spec in &scene.objects {
        ids.push(world.add_body(spec.clone())?);
    }
    let mut hands: Vec<(BodyId, f64, HandCommand)> = Vec::with_capacity(scene.hands.len());
    for (spec, cmd) in &scene.hands {
        let id = world.add_body(spec.clone())?;
        ids.push(id);
        hands.push((id, world.mass(id)?, *cmd));
    }
    let total = hands.iter().map(|h| h.2.steps).max().unwrap_or(0) + scene.settle_steps;
    let record_every = record_every.map(|k| k.max(1));
    let mut frames = Vec::new();
    let snapshot = |world: &PushWorld, step: usize| -> Result<Frame, SimError> {
        let mut poses = Vec::with_capacity(ids.len());
        for &id in &ids {
            let s = world.state(id)?;
            poses.push((s.position, s.angle));
        }
        Ok(Frame {
            step,
            poses,
            kinetic_energy: world.kinetic_energy(),
        })
    };
    if record_every.is_some() {
        frames.push(snapshot(&world, 0)?);
    }
    let mut wrenches = Vec::with_capacity(hands.len());
    let mut max_kinetic_energy: f64 = 0.0;
    for t in 0..total {
        wrenches.clear();
        for &(id, mass, cmd) in &hands {
            if t < cmd.steps {
                let s = world.state(id)?;
                let force = [
                    mass * (cmd.target_linvel[0] - s.linvel[0]) * scene.gain,
                    mass * (cmd.target_linvel[1] - s.linvel[1]) * scene.gain,
                ];
                let torque = mass * (cmd.target_angvel - s.angvel) * scene.gain;
                wrenches.push((id, Wrench { force, torque }));
            }
        }
        world.step(&wrenches)?;
        max_kinetic_energy = max_kinetic_energy.max(world.kinetic_energy());
        if let Some(k) = record_every {
            if (t + 1) % k == 0 || t + 1 == total {
                frames.push(snapshot(&world, t + 1)?);
            }
        }
    }
    let mut final_states = Vec::with_capacity(ids.len());
    for &id in &ids {
        final_states.push(world.state(id)?);
    }
    let mut bodies = scene.objects.clone();
    bodies.extend(scene.hands.iter().map(|(s, _)| s.clone()));
    Ok(Rollout {
        bodies,
        n_objects: scene.objects.len(),
        final_states,
        frames,
        steps: total,
        max_kinetic_energy,
    })
}
