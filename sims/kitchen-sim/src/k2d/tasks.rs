//! Pour, scoop and push as score functions over `x = (θ | α)` with the layouts and ranges of
//! spec §4.2–4.4, ready for GP level-set learning (thesis §3.4.1).
//!
//! Each evaluation builds a fresh world from the seed, so calls are independent (and can run
//! in parallel); the same `(x, seed)` gives the same score bit for bit. Illegal start poses
//! score −1 without simulating (spec §7 pitfall 20). Inputs outside the box, NaN or of the wrong
//! length are an `Err`, never a score.

use std::f64::consts::PI;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use super::consts::*;
use super::error::{check_ranges, K2dError};
use super::geometry::{Part, Pose};
use super::objects::{CupSpec, ObjectKind, SpoonSpec};
use super::primitives::{
    Outcome, Pour, PourConfig, PourParams, Primitive, Scoop, ScoopConfig, ScoopParams,
};
use super::render::{Drawable, Role, SceneInfo};
use super::scores::g_push;
use super::world::{Liquid, Snapshot, World, WorldSettings};
use crate::push::{
    simulate, task::hand_spec, task::object_spec, HandCommand, Scene, Shape, WorldParams,
    HAND_GAIN, SETTLE_STEPS,
};

/// One evaluation with everything needed to draw it.
#[derive(Debug, Clone)]
pub struct Evaluation {
    /// What the primitive did; `outcome.score` is the task's score.
    pub outcome: Outcome,
    /// Recorded states (empty unless recording was asked for).
    pub frames: Vec<Snapshot>,
    /// The static description of the scene for drawing.
    pub scene: SceneInfo,
}

/// A primitive as a score function over `(θ | α)` (spec §6 `ScoreFunction`, §1.2).
pub trait ScoreTask: Send + Sync {
    /// Short name ("pour", "scoop", "push").
    fn name(&self) -> &'static str;
    /// Meaning of each coordinate.
    fn names(&self) -> &'static [&'static str];
    /// The box of `x`.
    fn bounds(&self) -> &[(f64, f64)];
    /// Indices of the action parameters θ in `x`.
    fn param_idx(&self) -> &[usize];
    /// Indices of the context α in `x`.
    fn context_idx(&self) -> &[usize];
    /// GP lengthscale bounds per coordinate from the reference code (spec §4.2–4.4).
    fn lengthscale_bounds(&self) -> Vec<(f64, f64)>;
    /// Runs one evaluation, recording a frame every `record_every` steps (0: none).
    fn evaluate(&self, x: &[f64], seed: u64, record_every: u64) -> Result<Evaluation, K2dError>;

    /// Input dimension.
    fn dim(&self) -> usize {
        self.bounds().len()
    }

    /// The score `g(θ, α)`; `> 0` means the primitive succeeded.
    fn score(&self, x: &[f64], seed: u64) -> Result<f64, K2dError> {
        Ok(self.evaluate(x, seed, 0)?.outcome.score)
    }

    /// A point drawn uniformly from the box.
    fn sample_uniform(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        use rand::Rng;
        self.bounds()
            .iter()
            .map(|&(lo, hi)| rng.random_range(lo..=hi))
            .collect()
    }
}

/// Pour names, spec §4.2 layout.
pub const POUR_NAMES: [&str; 8] = [
    "grasp_ratio",
    "rel_x",
    "rel_y",
    "dangle",
    "target_width",
    "target_height",
    "pour_width",
    "pour_height",
];

/// Pour ranges, spec §4.2 (target width up to 8 as in the paper, pitfall 11).
pub const POUR_BOUNDS: [(f64, f64); 8] = [
    (0.0, 1.0),
    (-10.0, 10.0),
    (1.0, 10.0),
    (PI / 2.0, PI),
    (4.0, 8.0),
    (4.0, 5.0),
    (3.0, 4.5),
    (3.0, 5.0),
];

/// The pour score function: `x = (grasp_ratio, rel_x, rel_y, dangle | cw_target, ch_target,
/// cw_pour, ch_pour)`, `g = exp(2(10 x − 9.5)) − 1` with `x` the fraction poured.
#[derive(Debug, Clone, PartialEq)]
pub struct PourTask {
    /// Box of `x`.
    pub bounds: Vec<(f64, f64)>,
    /// Particles in the pouring cup (500).
    pub particles: usize,
    /// Pour settings (the tilt etc.); rotating back is off, it does not change the score.
    pub config: PourConfig,
    /// Physics settings.
    pub world: WorldSettings,
}

impl Default for PourTask {
    fn default() -> Self {
        Self {
            bounds: POUR_BOUNDS.to_vec(),
            particles: POUR_PARTICLES,
            config: PourConfig {
                rotate_back: false,
                ..PourConfig::default()
            },
            world: WorldSettings::default(),
        }
    }
}

/// Position of the target cup in the pour and scoop scenes (the reference code's origin).
const TARGET_AT: Pose = Pose::new(0.0, 0.0, 0.0);

impl PourTask {
    /// The reference code's pour scene: target cup at the origin, the pouring cup held at
    /// `grasp_ratio` with the gripper at `(rel_x, rel_y)`, upright. Returns the world and
    /// whether the grasp holds (if not, the pour is illegal).
    pub fn scene(&self, x: &[f64], seed: u64) -> Result<(World, bool), K2dError> {
        check_ranges("pour", x, &POUR_NAMES, &self.bounds)?;
        let target = CupSpec::new(x[4], x[5])?;
        let pour = CupSpec::new(x[6], x[7])?;
        let mut w = World::new(self.world, seed)?;
        w.add_object("target", ObjectKind::Cup(target), TARGET_AT)?;
        let cup = w.add_object("pour", ObjectKind::Cup(pour), Pose::new(-15.0, 0.0, 0.0))?;
        let held = w.teleport_grasped(cup, x[0], Pose::new(x[1], x[2], 0.0))?;
        Ok((w, held))
    }
}

impl ScoreTask for PourTask {
    fn name(&self) -> &'static str {
        "pour"
    }
    fn names(&self) -> &'static [&'static str] {
        &POUR_NAMES
    }
    fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }
    fn param_idx(&self) -> &[usize] {
        &[0, 1, 2, 3]
    }
    fn context_idx(&self) -> &[usize] {
        &[4, 5, 6, 7]
    }
    fn lengthscale_bounds(&self) -> Vec<(f64, f64)> {
        [0.15, 0.5, 0.5, 0.2, 0.5, 0.5, 0.5, 0.5]
            .iter()
            .map(|&u| (0.1, u))
            .collect()
    }

    fn evaluate(&self, x: &[f64], seed: u64, record_every: u64) -> Result<Evaluation, K2dError> {
        let (mut w, held) = self.scene(x, seed)?;
        let pour_pose = Pose::new(x[1], x[2], 0.0);
        let tilt = x[3] * super::primitives::liquid::sign0(x[1]);
        let legal = held && Pour::sweep_is_free(&w, pour_pose, tilt);
        if !legal {
            let reason = if held {
                "start pose or tilting sweep collides"
            } else {
                "grasp failed"
            };
            w.record_now();
            return Ok(finish(w, Outcome::illegal(reason, 0)));
        }
        let cup = w.find("pour")?;
        w.fill_cup(cup, self.particles, Liquid::Water)?;
        w.record_every(record_every);
        w.hold((0.1 / self.world.dt).round() as usize)?;
        let outcome = Pour {
            config: self.config,
        }
        .execute(
            &mut w,
            &PourParams {
                target: "target".into(),
                rel_x: x[1],
                rel_y: x[2],
                dangle: x[3],
            },
        )?;
        if record_every > 0 {
            w.record_now();
        }
        Ok(finish(w, outcome))
    }
}

/// Scoop names, spec §4.3 layout.
pub const SCOOP_NAMES: [&str; 9] = [
    "rel_x1",
    "rel_y1",
    "rel_x2",
    "rel_y2",
    "rel_x3",
    "rel_y3",
    "grasp_ratio",
    "cup_width",
    "cup_height",
];

/// Scoop ranges, spec §4.3.
pub const SCOOP_BOUNDS: [(f64, f64); 9] = [
    (0.0, 1.0),
    (0.0, 1.0),
    (0.0, 1.0),
    (0.0, 1.0),
    (0.0, 1.0),
    (0.0, 1.5),
    (0.0, 1.0),
    (5.0, 10.0),
    (4.0, 8.0),
];

/// The scoop score function: `x = (rel_x1, rel_y1, rel_x2, rel_y2, rel_x3, rel_y3,
/// grasp_ratio | w, h)`, `g = x − 0.5` (thesis) or `5(x − 0.2)` (code) of the fill fraction.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoopTask {
    /// Box of `x`.
    pub bounds: Vec<(f64, f64)>,
    /// Particles in the cup (1000).
    pub particles: usize,
    /// Scoop settings, including the score variant.
    pub config: ScoopConfig,
    /// Physics settings.
    pub world: WorldSettings,
}

impl Default for ScoopTask {
    fn default() -> Self {
        Self {
            bounds: SCOOP_BOUNDS.to_vec(),
            particles: SCOOP_PARTICLES,
            config: ScoopConfig::default(),
            world: WorldSettings::default(),
        }
    }
}

impl ScoopTask {
    /// The reference code's scoop scene: the cup at the origin, the spoon held at
    /// `grasp_ratio` and placed upright at the scoop's start pose. Returns the world, whether
    /// the grasp holds, and the key poses (None when the cup leaves no room).
    pub fn scene(
        &self,
        x: &[f64],
        seed: u64,
    ) -> Result<(World, bool, Option<super::primitives::liquid::ScoopPoses>), K2dError> {
        check_ranges("scoop", x, &SCOOP_NAMES, &self.bounds)?;
        let cup = CupSpec::new(x[7], x[8])?;
        let spoon = SpoonSpec::default();
        let mut w = World::new(self.world, seed)?;
        w.add_object("cup", ObjectKind::Cup(cup), TARGET_AT)?;
        let sid = w.add_object("spoon", ObjectKind::Spoon(spoon), Pose::new(5.0, 10.0, 0.0))?;
        let off = ObjectKind::Spoon(spoon).grasp_offset(x[6]);
        let delta = (off[0] * off[0] + off[1] * off[1]).sqrt();
        let params = scoop_params(x);
        let poses = Scoop::poses(TARGET_AT, &cup, &spoon, delta, &params);
        let start = poses
            .map(|p| p.start)
            .unwrap_or(Pose::new(5.0, 10.0 + delta, 0.0));
        let held = w.teleport_grasped(sid, x[6], start)?;
        Ok((w, held, poses))
    }
}

fn scoop_params(x: &[f64]) -> ScoopParams {
    ScoopParams {
        cup: "cup".into(),
        p1: [x[0], x[1]],
        p2: [x[2], x[3]],
        p3: [x[4], x[5]],
    }
}

impl ScoreTask for ScoopTask {
    fn name(&self) -> &'static str {
        "scoop"
    }
    fn names(&self) -> &'static [&'static str] {
        &SCOOP_NAMES
    }
    fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }
    fn param_idx(&self) -> &[usize] {
        &[0, 1, 2, 3, 4, 5, 6]
    }
    fn context_idx(&self) -> &[usize] {
        &[7, 8]
    }
    fn lengthscale_bounds(&self) -> Vec<(f64, f64)> {
        (0..9)
            .map(|i| if i < 7 { (0.01, 0.1) } else { (0.01, 2.0) })
            .collect()
    }

    fn evaluate(&self, x: &[f64], seed: u64, record_every: u64) -> Result<Evaluation, K2dError> {
        let (mut w, held, poses) = self.scene(x, seed)?;
        let Some(poses) = poses.filter(|_| held) else {
            w.record_now();
            return Ok(finish(
                w,
                Outcome::illegal("grasp failed or no room to scoop", 0),
            ));
        };
        let checker = super::collision::StaticCopy::of_world(&w, &[]);
        use super::collision::CollisionChecker;
        if !checker.pose_free(&poses.start) || !checker.pose_free(&poses.lift) {
            w.record_now();
            return Ok(finish(w, Outcome::illegal("start or end pose collides", 0)));
        }
        let cup = w.find("cup")?;
        w.fill_cup(cup, self.particles, Liquid::Sugar)?;
        w.record_every(record_every);
        w.hold((0.1 / self.world.dt).round() as usize)?;
        let outcome = Scoop {
            config: self.config,
        }
        .execute(&mut w, &scoop_params(x))?;
        if record_every > 0 {
            w.record_now();
        }
        Ok(finish(w, outcome))
    }
}

/// Push names, spec §4.4 layout.
pub const PUSH_NAMES: [&str; 6] = ["x0", "y0", "angle", "duration", "goal_x", "goal_y"];

/// Push ranges, spec §4.4.
pub const PUSH_BOUNDS: [(f64, f64); 6] = [
    (-5.0, 5.0),
    (-5.0, 5.0),
    (0.0, 2.0 * PI),
    (0.0, 2.0),
    (-5.0, 5.0),
    (-5.0, 5.0),
];

/// The top-down push score function (spec §4.4; bird's-eye, no gravity): a disc of radius 1
/// at the origin, a 0.6 × 2 pusher starting at `(x0, y0)` turned to `angle` and driven at
/// speed 10 along `angle` for `duration × 100` steps, then 100 coasting steps;
/// `g = 2 − ‖disc − goal‖`. Runs on the pushing world of [`crate::push`].
#[derive(Debug, Clone, PartialEq)]
pub struct PushTask {
    /// Box of `x`.
    pub bounds: Vec<(f64, f64)>,
    /// Pusher speed.
    pub speed: f64,
    /// Standard deviation of the velocity perturbation per component (reference code 0.01),
    /// drawn from the seed.
    pub velocity_noise: f64,
    /// Physics settings of the pushing world.
    pub world: WorldParams,
}

impl Default for PushTask {
    fn default() -> Self {
        Self {
            bounds: PUSH_BOUNDS.to_vec(),
            speed: 10.0,
            velocity_noise: 0.01,
            world: WorldParams::box2d_like(),
        }
    }
}

impl ScoreTask for PushTask {
    fn name(&self) -> &'static str {
        "push"
    }
    fn names(&self) -> &'static [&'static str] {
        &PUSH_NAMES
    }
    fn bounds(&self) -> &[(f64, f64)] {
        &self.bounds
    }
    fn param_idx(&self) -> &[usize] {
        &[0, 1, 2, 3]
    }
    fn context_idx(&self) -> &[usize] {
        &[4, 5]
    }
    fn lengthscale_bounds(&self) -> Vec<(f64, f64)> {
        vec![(0.1, 0.5); 6]
    }

    fn evaluate(&self, x: &[f64], seed: u64, record_every: u64) -> Result<Evaluation, K2dError> {
        check_ranges("push", x, &PUSH_NAMES, &self.bounds)?;
        if !(self.velocity_noise.is_finite() && self.velocity_noise >= 0.0) {
            return Err(K2dError::InvalidParameter {
                what: "push velocity noise",
                value: self.velocity_noise,
                reason: "must be a finite non-negative standard deviation",
            });
        }
        if !(self.speed.is_finite() && self.speed >= 0.0) {
            return Err(K2dError::InvalidParameter {
                what: "push speed",
                value: self.speed,
                reason: "must be finite and non-negative",
            });
        }
        let noise =
            Normal::new(0.0, self.velocity_noise).map_err(|_| K2dError::InvalidParameter {
                what: "push velocity noise",
                value: self.velocity_noise,
                reason: "must be a finite non-negative standard deviation",
            })?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let (s, c) = x[2].sin_cos();
        let vel = [
            self.speed * c + noise.sample(&mut rng),
            self.speed * s + noise.sample(&mut rng),
        ];
        let steps = (x[3] * 100.0) as usize;
        let scene = Scene {
            objects: vec![object_spec("disc", Shape::Disc { radius: 1.0 }, [0.0, 0.0])],
            hands: vec![(
                hand_spec("pusher", [0.3, 1.0], [x[0], x[1]], x[2]),
                HandCommand {
                    target_linvel: vel,
                    target_angvel: 0.0,
                    steps,
                },
            )],
            gain: HAND_GAIN,
            settle_steps: SETTLE_STEPS,
        };
        let rec = (record_every > 0).then_some(record_every as usize);
        let roll = simulate(&scene, &self.world, rec)?;
        let disc = roll.object_position(0);
        let score = g_push(disc, [x[4], x[5]]);
        let start_dist = (x[4] * x[4] + x[5] * x[5]).sqrt();
        let outcome = Outcome {
            legal: true,
            score,
            success: score > 0.0,
            measure: ((disc[0] - x[4]).powi(2) + (disc[1] - x[5]).powi(2)).sqrt(),
            steps: roll.steps,
            reason: (score <= 0.0).then_some(if start_dist < 2.0 {
                "disc pushed away from a nearby goal"
            } else {
                "disc ended more than 2 from the goal"
            }),
        };
        let frames = roll
            .frames
            .iter()
            .map(|f| Snapshot {
                step: f.step as u64,
                objects: f
                    .poses
                    .iter()
                    .map(|(p, a)| Pose::new(p[0], p[1], *a))
                    .collect(),
                gripper: Pose::default(),
                finger_offsets: [0.0; 2],
                particles: Vec::new(),
            })
            .collect();
        let scene = SceneInfo {
            env: Vec::new(),
            bodies: vec![
                Drawable {
                    name: "disc".into(),
                    role: Role::Disc,
                    parts: vec![Part::Circle {
                        center: [0.0, 0.0],
                        radius: 1.0,
                    }],
                },
                Drawable {
                    name: "pusher".into(),
                    role: Role::Pusher,
                    parts: vec![Part::Box {
                        center: [0.0, 0.0],
                        half: [0.3, 1.0],
                    }],
                },
            ],
            show_gripper: false,
            goal: Some([x[4], x[5]]),
            liquids: Vec::new(),
            view: Some((-8.0, 8.0, -6.0, 6.0)),
        };
        Ok(Evaluation {
            outcome,
            frames,
            scene,
        })
    }
}

/// Packs a finished kitchen evaluation.
fn finish(mut w: World, outcome: Outcome) -> Evaluation {
    let frames = w.take_frames();
    let scene = SceneInfo::of_world(&w);
    Evaluation {
        outcome,
        frames,
        scene,
    }
}
