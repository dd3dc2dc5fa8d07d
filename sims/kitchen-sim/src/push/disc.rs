//! Quasi-static disc pushing with a compliant pusher: the transition sampler of ch. 5 (BOIDP,
//! thesis §5.5.2 and Fig. 5-1, 5-6; ch. 5 spec §4.2), with obstacles.
//!
//! A dynamic disc (radius 1, mass 1) lies on a plane with Coulomb ground friction
//! (`μ_g m g = 2`, emulated as in [`super::world`]). A box pusher (thin side along the push,
//! no ground friction) is placed with its face centre 1.1 behind the disc centre along `−z`,
//! shifted laterally by `x`, and driven by a low-gain velocity controller (thesis Fig. 5-1):
//! `F = k_∥ (v_des − v)·ẑ ẑ + k_⊥ (v_des − v)·n̂ n̂` with `v_des` = speed × `ẑ`, and an
//! orientation hold `τ = −k_θ (θ − z) − c_θ ω`. After `Δt` the pusher is removed and the disc
//! settles (≤ 0.5 s). Execution noise: `z + N(0, 0.05²)`, `x + N(0, 0.1²)`,
//! speed × `(1 + N(0, 0.05²))`.
//!
//! **Where the modes come from** (the thesis: "the pusher has a velocity controller with low
//! gain, resulting in non-Gaussian transitions"). With `|x_exec|` below the face half-width the
//! disc meets the flat face: the contact normal is the push direction, the pusher carries the
//! disc straight on (`Δs ≈ (0.85, 0)` for `Δt = 2`). With `|x_exec|` beyond it the disc meets a
//! corner: the contact normal points sideways, and the pusher's low lateral gain lets the
//! reaction shove the light pusher aside, so it slips past the disc early and leaves it
//! behind (`Δs ≈ (0.3, −0.04)`). Contact friction keeps the disc on corners that are barely
//! off the face, so the two outcomes are separated by a gap instead of a continuum. At the
//! thesis' example `a = (0, 0.3, 2.0)` the offset noise puts about a third of the pushes on the
//! corner: two clusters (`tests/disc.rs`, `docs/pushing.md`).
//!
//! Action `a = (z, x, Δt) ∈ [0, 2π] × [−1, 1] × [0, 3]`. The pusher passes through static
//! obstacles; if the disc touches an obstacle or the workspace wall the transition stops there
//! and reports `collided` (the planner's terminal collision state).
//!
//! The thesis gives the disc radius (1.0), the action box, the example action and "low gain";
//! its Box2D code is not published, so every other constant is reconstructed (ch. 5 spec
//! §4.2 marks them [R]). **Assumptions** that differ from the spec's list, all chosen so that
//! the thesis' example is multi-modal (the spec asks to tune for exactly that), each a field of
//! [`DiscPushParams`]:
//! * `k_∥ = 4`, not 2: with `k_p = 2` and `v_des = 1` the largest push force `k_p v_des = 2`
//!   equals the disc's sliding friction, so the pusher stalls on contact.
//! * Lateral gain `k_⊥ = 0.25` (the spec has one isotropic gain): the low-gain, compliant
//!   direction.
//! * Pusher face 0.5 wide (half-width 0.25; spec 1.0) and mass 0.25 (spec 1): the face edge sits
//!   near the example's `x = 0.3`, and a light pusher is pushed aside quickly.
//! * Orientation held stiffly, `k_θ = 20`, `c_θ = 0.8` (about critically damped; spec 0.5 and
//!   "weak"): with a weak hold the rotating face re-centres the disc and the outcome is one
//!   skewed cloud (the earlier reconstruction, `docs/pushing.md`).
//! * Pusher–disc friction 0.1 (spec 0.3): 0.3 keeps the disc stuck on the corner for most
//!   corner contacts, so the second mode almost vanishes; 0 lets barely-off-face contacts slip
//!   slowly, which fills the gap between the modes.

use rand::{Rng, RngCore, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rayon::prelude::*;

use super::rollout::Frame;
use super::world::{
    BodyRole, BodySpec, GroundFriction, PushWorld, Rect, Shape, WorldParams, Wrench,
};
use crate::error::{check_box, finite, non_negative, positive, SimError};

const TASK: &str = "disc-push";

/// Bounds of the action `(z, x, Δt)`.
pub const DISC_PUSH_BOUNDS: [(f64, f64); 3] =
    [(0.0, 2.0 * std::f64::consts::PI), (-1.0, 1.0), (0.0, 3.0)];

/// Shortest duration used when sampling training data (ch. 5 pitfall P12: `T_min = 0.05`).
pub const DISC_PUSH_MIN_SAMPLED_DURATION: f64 = 0.05;

/// A push `a = (z, x, Δt)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscPushAction {
    /// Push direction `z` (rad).
    pub direction: f64,
    /// Lateral offset `x` of the pusher's face centre from the disc centre.
    pub offset: f64,
    /// Duration `Δt` (s).
    pub duration: f64,
}

impl DiscPushAction {
    /// The action as the vector `[z, x, Δt]`.
    pub fn to_vec(&self) -> [f64; 3] {
        [self.direction, self.offset, self.duration]
    }

    /// The action from `[z, x, Δt]`, checked against [`DISC_PUSH_BOUNDS`].
    pub fn from_slice(a: &[f64]) -> Result<Self, SimError> {
        check_box(TASK, a, &DISC_PUSH_BOUNDS)?;
        Ok(DiscPushAction {
            direction: a[0],
            offset: a[1],
            duration: a[2],
        })
    }
}

/// Execution noise of a push.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscPushNoise {
    /// Standard deviation of the executed direction (rad).
    pub direction_sd: f64,
    /// Standard deviation of the executed lateral offset.
    pub offset_sd: f64,
    /// Relative standard deviation of the executed speed.
    pub speed_rel_sd: f64,
}

/// Physical constants of the disc-pushing world (ch. 5 spec §4.2, all [R]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscPushParams {
    /// Disc radius (1.0).
    pub object_radius: f64,
    /// Disc mass (1.0).
    pub object_mass: f64,
    /// Sliding friction force `μ_g m g` (2.0).
    pub object_ground_force: f64,
    /// Largest ground friction torque on the disc (0.5; stops its spin quickly).
    pub object_ground_torque: f64,
    /// Coulomb coefficient of pusher–disc contacts (0.1; assumption, module docs).
    pub contact_friction: f64,
    /// Pusher half-extents: along the push, across it (0.2, 0.25; assumption, module docs).
    pub pusher_half_extents: [f64; 2],
    /// Pusher mass (0.25; assumption, module docs).
    pub pusher_mass: f64,
    /// Ground friction of the pusher (max force, max torque).
    pub pusher_ground: GroundFriction,
    /// Gain `k_∥` of the velocity controller along the push direction (4.0; module docs).
    pub linear_gain: f64,
    /// Gain `k_⊥` of the velocity controller across the push direction (0.25: the low-gain,
    /// compliant direction that lets a corner contact shove the pusher aside; module docs).
    pub lateral_gain: f64,
    /// Angular stiffness `k_θ` of the orientation hold (20; assumption, module docs).
    pub angle_gain: f64,
    /// Angular damping `c_θ` (0.8, about critical for `k_θ = 20`).
    pub angle_damping: f64,
    /// Distance of the pusher face centre behind the disc centre (1.1).
    pub standoff: f64,
    /// Commanded speed (1.0).
    pub speed: f64,
    /// Execution noise.
    pub noise: DiscPushNoise,
    /// Time step (1/120 s).
    pub dt: f64,
    /// Longest settling time after the pusher is removed (0.5 s).
    pub settle_time: f64,
    /// Solver iterations per step (4, rapier's default).
    pub solver_iterations: usize,
}

impl Default for DiscPushParams {
    fn default() -> Self {
        DiscPushParams {
            object_radius: 1.0,
            object_mass: 1.0,
            object_ground_force: 2.0,
            object_ground_torque: 0.5,
            contact_friction: 0.1,
            pusher_half_extents: [0.2, 0.25],
            pusher_mass: 0.25,
            pusher_ground: GroundFriction {
                max_force: 0.0,
                max_torque: 0.0,
            },
            linear_gain: 4.0,
            lateral_gain: 0.25,
            angle_gain: 20.0,
            angle_damping: 0.8,
            standoff: 1.1,
            speed: 1.0,
            noise: DiscPushNoise {
                direction_sd: 0.05,
                offset_sd: 0.1,
                speed_rel_sd: 0.05,
            },
            dt: 1.0 / 120.0,
            settle_time: 0.5,
            solver_iterations: 4,
        }
    }
}

impl DiscPushParams {
    fn validate(&self) -> Result<(), SimError> {
        positive("object radius", self.object_radius)?;
        positive("object mass", self.object_mass)?;
        non_negative("object ground force", self.object_ground_force)?;
        non_negative("object ground torque", self.object_ground_torque)?;
        non_negative("contact friction", self.contact_friction)?;
        positive("pusher half-extent (along)", self.pusher_half_extents[0])?;
        positive("pusher half-extent (across)", self.pusher_half_extents[1])?;
        positive("pusher mass", self.pusher_mass)?;
        non_negative("pusher ground force", self.pusher_ground.max_force)?;
        non_negative("pusher ground torque", self.pusher_ground.max_torque)?;
        non_negative("linear gain", self.linear_gain)?;
        non_negative("lateral gain", self.lateral_gain)?;
        non_negative("angle gain", self.angle_gain)?;
        non_negative("angle damping", self.angle_damping)?;
        positive("standoff", self.standoff)?;
        non_negative("speed", self.speed)?;
        non_negative("direction noise sd", self.noise.direction_sd)?;
        non_negative("offset noise sd", self.noise.offset_sd)?;
        non_negative("speed noise sd", self.noise.speed_rel_sd)?;
        positive("dt", self.dt)?;
        non_negative("settle time", self.settle_time)?;
        // The controller is integrated explicitly once per step: a gain whose velocity
        // correction per step exceeds the error itself would overshoot and diverge.
        let inertia = self.pusher_mass
            * (self.pusher_half_extents[0].powi(2) + self.pusher_half_extents[1].powi(2))
            / 3.0;
        for (what, value) in [
            (
                "linear gain × dt / pusher mass",
                self.linear_gain * self.dt / self.pusher_mass,
            ),
            (
                "lateral gain × dt / pusher mass",
                self.lateral_gain * self.dt / self.pusher_mass,
            ),
            (
                "angle damping × dt / pusher inertia",
                self.angle_damping * self.dt / inertia,
            ),
        ] {
            if value >= 1.0 {
                return Err(SimError::InvalidParameter {
                    what,
                    value,
                    reason: "must be below 1 (the explicit controller would diverge)",
                });
            }
        }
        Ok(())
    }
}

/// What a push did.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscPushOutcome {
    /// Disc centre afterwards (where it touched an obstacle, if `collided`).
    pub next_state: [f64; 2],
    /// `next_state − state`.
    pub delta: [f64; 2],
    /// Whether the disc touched an obstacle or the workspace wall.
    pub collided: bool,
    /// Steps simulated.
    pub steps: usize,
    /// Frames (disc, then pusher while it exists), if recording was asked for.
    pub frames: Vec<Frame>,
}

/// One free-space training sample `(x, Δt, Δs)` for a push along `z = 0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DiscPushSample {
    /// Lateral offset `x`.
    pub offset: f64,
    /// Duration `Δt`.
    pub duration: f64,
    /// Displacement of the disc.
    pub delta: [f64; 2],
}

/// A workspace with static obstacles in which discs are pushed.
#[derive(Debug, Clone, PartialEq)]
pub struct DiscPushWorld {
    /// Physical constants.
    pub params: DiscPushParams,
    /// The workspace; its boundary is a wall. `None`: unbounded free space.
    pub workspace: Option<Rect>,
    /// Static axis-aligned obstacles.
    pub obstacles: Vec<Rect>,
}

/// Thickness of the walls built around a workspace.
const WALL: f64 = 2.0;
/// A disc centre within this distance of `radius` from an obstacle counts as touching it
/// (Box2D's polygon skin radius, 0.01).
const TOUCH_TOLERANCE: f64 = 0.01;

impl DiscPushWorld {
    /// Unbounded free space (where the thesis collected its training data).
    pub fn free_space(params: DiscPushParams) -> Result<Self, SimError> {
        params.validate()?;
        Ok(DiscPushWorld {
            params,
            workspace: None,
            obstacles: Vec::new(),
        })
    }

    /// A workspace with obstacles.
    pub fn new(
        params: DiscPushParams,
        workspace: Rect,
        obstacles: Vec<Rect>,
    ) -> Result<Self, SimError> {
        params.validate()?;
        for r in std::iter::once(&workspace).chain(&obstacles) {
            for v in r.min.iter().chain(&r.max) {
                finite("obstacle corner", *v)?;
            }
            positive("rectangle width", r.max[0] - r.min[0])?;
            positive("rectangle height", r.max[1] - r.min[1])?;
        }
        Ok(DiscPushWorld {
            params,
            workspace: Some(workspace),
            obstacles,
        })
    }

    /// Map M2 of the ch. 5 spec (§4.2, [R]): workspace `[0, 30]²`, walls `[8, 12] × [0, 18]`
    /// and `[18, 22] × [12, 30]`. Start `(3, 3)` and goal disc `(26, 26)`, radius 2.5, are
    /// the planner's business ([`MAP_M2_START`], [`MAP_M2_GOAL`]).
    pub fn map_m2(params: DiscPushParams) -> Result<Self, SimError> {
        Self::new(
            params,
            Rect::new(0.0, 30.0, 0.0, 30.0),
            vec![
                Rect::new(8.0, 12.0, 0.0, 18.0),
                Rect::new(18.0, 22.0, 12.0, 30.0),
            ],
        )
    }

    /// Rectangles the disc may not touch: the obstacles plus the four walls.
    pub fn blocking_rects(&self) -> Vec<Rect> {
        let mut rects = self.obstacles.clone();
        if let Some(w) = self.workspace {
            let (x0, x1, y0, y1) = (w.min[0], w.max[0], w.min[1], w.max[1]);
            rects.push(Rect::new(x0 - WALL, x1 + WALL, y0 - WALL, y0));
            rects.push(Rect::new(x0 - WALL, x1 + WALL, y1, y1 + WALL));
            rects.push(Rect::new(x0 - WALL, x0, y0, y1));
            rects.push(Rect::new(x1, x1 + WALL, y0, y1));
        }
        rects
    }

    fn touches(&self, rects: &[Rect], p: [f64; 2]) -> bool {
        rects
            .iter()
            .any(|r| r.distance(p) <= self.params.object_radius + TOUCH_TOLERANCE)
    }

    /// Simulates push `action` of the disc at `state`. `noise = None` executes it exactly
    /// (bit-for-bit deterministic); `Some(rng)` draws the execution noise.
    /// `record_every = Some(k)` keeps a frame every `k` steps.
    pub fn transition(
        &self,
        state: [f64; 2],
        action: &DiscPushAction,
        noise: Option<&mut dyn RngCore>,
        record_every: Option<usize>,
    ) -> Result<DiscPushOutcome, SimError> {
        check_box(TASK, &action.to_vec(), &DISC_PUSH_BOUNDS)?;
        // `params` is a public field: re-check it, so that a NaN noise level is an error and
        // not a panic in the noise sampler.
        self.params.validate()?;
        let bad_state = |reason| SimError::InvalidState {
            task: TASK,
            x: state[0],
            y: state[1],
            reason,
        };
        if !(state[0].is_finite() && state[1].is_finite()) {
            return Err(bad_state("not finite"));
        }
        if let Some(w) = self.workspace {
            if !w.contains(state) {
                return Err(bad_state("outside the workspace"));
            }
        }
        let rects = self.blocking_rects();
        if self.touches(&rects, state) {
            return Err(bad_state("the disc overlaps an obstacle or the wall"));
        }

        let p = &self.params;
        let (mut z, mut x, mut speed) = (action.direction, action.offset, p.speed);
        if let Some(rng) = noise {
            z += gaussian(rng, p.noise.direction_sd);
            x += gaussian(rng, p.noise.offset_sd);
            speed *= 1.0 + gaussian(rng, p.noise.speed_rel_sd);
        }
        let (dir, normal) = ([z.cos(), z.sin()], [-z.sin(), z.cos()]);
        let back = p.standoff + p.pusher_half_extents[0];
        let pusher_pos = [
            state[0] - back * dir[0] + x * normal[0],
            state[1] - back * dir[1] + x * normal[1],
        ];
        let v_des = [speed * dir[0], speed * dir[1]];

        let mut world = PushWorld::new(WorldParams {
            solver_iterations: p.solver_iterations,
            ..WorldParams::with_dt(p.dt)
        })?;
        for r in &rects {
            world.add_obstacle(*r)?;
        }
        let radius = p.object_radius;
        let disc = world.add_body(BodySpec {
            name: "disc".into(),
            role: BodyRole::Object,
            shape: Shape::Disc { radius },
            density: p.object_mass / (std::f64::consts::PI * radius * radius),
            friction: p.contact_friction,
            ground: GroundFriction {
                max_force: p.object_ground_force,
                max_torque: p.object_ground_torque,
            },
            position: state,
            angle: 0.0,
        })?;
        let half = p.pusher_half_extents;
        let pusher = world.add_body(BodySpec {
            name: "pusher".into(),
            role: BodyRole::Pusher,
            shape: Shape::Rect { half_extents: half },
            density: p.pusher_mass / (4.0 * half[0] * half[1]),
            friction: p.contact_friction,
            ground: p.pusher_ground,
            position: pusher_pos,
            angle: z,
        })?;

        let push_steps = (action.duration / p.dt).round() as usize;
        let settle_steps = (p.settle_time / p.dt).round() as usize;
        let record_every = record_every.map(|k| k.max(1));
        let mut frames = Vec::new();
        let snapshot = |world: &PushWorld, step: usize, with_pusher: bool| {
            let mut poses = Vec::with_capacity(2);
            let ids: &[_] = if with_pusher {
                &[disc, pusher]
            } else {
                &[disc]
            };
            for &id in ids {
                let s = world.state(id)?;
                poses.push((s.position, s.angle));
            }
            Ok::<_, SimError>(Frame {
                step,
                poses,
                kinetic_energy: world.kinetic_energy(),
            })
        };
        if record_every.is_some() {
            frames.push(snapshot(&world, 0, true)?);
        }
        let mut collided = false;
        let mut steps = 0;
        for t in 0..push_steps + settle_steps {
            let pushing = t < push_steps;
            if t == push_steps {
                world.remove_body(pusher)?;
            }
            if pushing {
                let s = world.state(pusher)?;
                let angle_err = wrap_angle(s.angle - z);
                let err = [v_des[0] - s.linvel[0], v_des[1] - s.linvel[1]];
                let e_par = err[0] * dir[0] + err[1] * dir[1];
                let e_lat = err[0] * normal[0] + err[1] * normal[1];
                let wrench = Wrench {
                    force: [
                        p.linear_gain * e_par * dir[0] + p.lateral_gain * e_lat * normal[0],
                        p.linear_gain * e_par * dir[1] + p.lateral_gain * e_lat * normal[1],
                    ],
                    torque: -p.angle_gain * angle_err - p.angle_damping * s.angvel,
                };
                world.step(&[(pusher, wrench)])?;
            } else {
                world.step(&[])?;
            }
            steps = t + 1;
            let d = world.state(disc)?;
            if let Some(k) = record_every {
                if steps % k == 0 {
                    frames.push(snapshot(&world, steps, pushing)?);
                }
            }
            if self.touches(&rects, d.position) {
                collided = true;
                break;
            }
            let at_rest = d.linvel == [0.0, 0.0] && d.angvel == 0.0;
            if !pushing && at_rest {
                break;
            }
        }
        let end = world.state(disc)?.position;
        if let Some(k) = record_every {
            if steps % k != 0 {
                frames.push(snapshot(&world, steps, steps <= push_steps)?);
            }
        }
        Ok(DiscPushOutcome {
            next_state: end,
            delta: [end[0] - state[0], end[1] - state[1]],
            collided,
            steps,
            frames,
        })
    }

    /// `n` free-space samples `(x, Δt, Δs)` of pushes along `z = 0` with execution noise,
    /// `x ~ U[−1, 1]`, `Δt ~ U[0.05, 3]` (the thesis' training set; ch. 5 §4.2). Sample `i`
    /// uses its own ChaCha8 stream seeded from `(seed, i)`, so the result does not depend on the
    /// number of rayon threads.
    pub fn generate_dataset(
        params: DiscPushParams,
        n: usize,
        seed: u64,
    ) -> Result<Vec<DiscPushSample>, SimError> {
        let world = Self::free_space(params)?;
        (0..n)
            .into_par_iter()
            .map(|i| {
                let mut rng = ChaCha8Rng::seed_from_u64(seed);
                rng.set_stream(i as u64);
                let offset = rng.random_range(-1.0..=1.0);
                let duration = rng.random_range(DISC_PUSH_MIN_SAMPLED_DURATION..=3.0);
                let action = DiscPushAction {
                    direction: 0.0,
                    offset,
                    duration,
                };
                let out = world.transition([0.0, 0.0], &action, Some(&mut rng), None)?;
                Ok(DiscPushSample {
                    offset,
                    duration,
                    delta: out.delta,
                })
            })
            .collect()
    }
}

/// Start state of map M2.
pub const MAP_M2_START: [f64; 2] = [3.0, 3.0];
/// Goal disc (centre, radius) of map M2.
pub const MAP_M2_GOAL: ([f64; 2], f64) = ([26.0, 26.0], 2.5);

fn gaussian(rng: &mut dyn RngCore, sd: f64) -> f64 {
    if sd > 0.0 {
        // sd validated finite and positive.
        Normal::new(0.0, sd)
            .expect("finite positive sd")
            .sample(rng)
    } else {
        0.0
    }
}

/// Wraps an angle to `(−π, π]`.
fn wrap_angle(a: f64) -> f64 {
    use std::f64::consts::PI;
    let r = a.rem_euclid(2.0 * PI);
    if r > PI {
        r - 2.0 * PI
    } else {
        r
    }
}
