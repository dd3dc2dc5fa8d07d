//! Kitchen3D pour and scoop as score functions over `x = (θ | α)` (ch. 3 spec §4.5:
//! pour 11-D with 6 context dimensions, scoop 8-D with 3; the thesis gives no meanings, so
//! these are ours, documented here and in `docs/kitchen3d.md`).
//!
//! **Pour** `x = (grasp, rel_x, rel_y, rel_z, tilt | cup_r, cup_h, bowl_r, bowl_h, fill,
//! bowl_y)`. The right gripper holds the cup from the robot's side (tool x forward, z up, the
//! fingers closing across the cup) at height `grasp · cup_h` above the cup's bottom. The
//! upright cup's rim centre is placed at `(rel_x, rel_y, rel_z)` from the bowl's rim centre;
//! the bowl stands at `(0.65, −0.2 + bowl_y)` on the table. The cup holds particles up to
//! `fill · cup_h`. Execution: IK for the start pose (unreachable → −1), collision check of the
//! start and of the tilting sweep (robot and cup hull against table and bowl hull → −1),
//! 0.4 s settling, then the wrist rolls the cup by `tilt` (towards the bowl: the sign is that
//! of `rel_y`) at 2 rad/s, then waits until the particles rest (≤ 3 s). With `p` the fraction
//! of particles inside the bowl, the score is Kitchen2D's `g = exp(2(10p − 9.5)) − 1`
//! (`g > 0 ⇔ p > 0.95`).
//!
//! **Scoop** `x = (u1, v1, u2, v2, tilt | bowl_r, bowl_h, fill)`. The right gripper holds the
//! spoon's handle from above. `(u, v) ∈ [0, 1]²` map to the square `[−R, R]²` around the
//! bowl's axis, `R` = inner radius less the spoon head radius and 5 mm; a point outside the
//! disc of radius `R` is illegal (−1). The head enters vertically at `(u1, v1)` down to 4 mm
//! above the bowl's bottom (pressing into the bed), drags to `(u2, v2)`, then rises 8 cm above
//! the rim while pitching by `MAX_TILT · tilt` (2 rad at `tilt = 1`) about −y, the opening
//! turning towards the robot. Every waypoint is solved by IK from the
//! previous solution (failure → −1). With `n_in` particles inside the head, `n_out` outside
//! the bowl and `capacity = V_head / (2r)³`, `x = (n_in − n_out) / capacity` and the score is
//! the thesis' `g = x − 0.5`.

use k::nalgebra as na;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::collision::Attached;
use super::error::{check_finite, K3dError};
use super::ik::{solve_ik, solve_ik_free, IkSettings};
use super::model::{Arm, Iso};
use super::world::{
    ObjectKind, World, WorldSettings, SPOON_DEPTH, SPOON_HANDLE, SPOON_RADIUS, TABLE_HEIGHT, WALL,
};

/// What an evaluation produced.
#[derive(Debug, Clone, PartialEq)]
pub struct Outcome3d {
    /// Whether the start and the motion were legal (reachable and collision-free).
    pub legal: bool,
    /// The score `g`; −1 when illegal.
    pub score: f64,
    /// The raw measure (fraction poured, fill fraction of the spoon).
    pub measure: f64,
    /// Physics steps simulated.
    pub steps: u64,
    /// Why it was illegal, when it was.
    pub reason: Option<String>,
}

impl Outcome3d {
    fn illegal(reason: String, steps: u64) -> Self {
        Self {
            legal: false,
            score: -1.0,
            measure: 0.0,
            steps,
            reason: Some(reason),
        }
    }
}

/// A Kitchen3D score function over `(θ | α)`.
pub trait Task3d: Send + Sync {
    /// Name.
    fn name(&self) -> &'static str;
    /// Meaning of each coordinate.
    fn names(&self) -> &'static [&'static str];
    /// The box of `x`.
    fn bounds(&self) -> &'static [(f64, f64)];
    /// Indices of θ.
    fn param_idx(&self) -> &'static [usize];
    /// Indices of α.
    fn context_idx(&self) -> &'static [usize];
    /// Runs one evaluation; `record_every > 0` keeps frames in the returned world.
    fn run(&self, x: &[f64], record_every: u64) -> Result<(Outcome3d, World), K3dError>;
    /// The score `g(θ, α)`.
    fn score(&self, x: &[f64]) -> Result<f64, K3dError> {
        Ok(self.run(x, 0)?.0.score)
    }
    /// Checks length, finiteness and box.
    fn check(&self, x: &[f64]) -> Result<(), K3dError> {
        let b = self.bounds();
        if x.len() != b.len() {
            return Err(K3dError::DimensionMismatch {
                what: self.name(),
                expected: b.len(),
                got: x.len(),
            });
        }
        check_finite(self.name(), x)?;
        for (i, (&v, &(lo, hi))) in x.iter().zip(b).enumerate() {
            if v < lo || v > hi {
                return Err(K3dError::OutOfRange {
                    what: self.name(),
                    index: i,
                    name: self.names()[i].into(),
                    value: v,
                    lo,
                    hi,
                });
            }
        }
        Ok(())
    }
}

/// Kitchen3D pour (11-D, 6 context dimensions); layout in the module docs.
#[derive(Debug, Clone, Default)]
pub struct Pour3d {
    /// Physics settings.
    pub settings: WorldSettings,
}

const POUR_NAMES: [&str; 11] = [
    "grasp", "rel_x", "rel_y", "rel_z", "tilt", "cup_r", "cup_h", "bowl_r", "bowl_h", "fill",
    "bowl_y",
];
const POUR_BOUNDS: [(f64, f64); 11] = [
    (0.3, 0.8),
    (-0.12, 0.12),
    (-0.15, 0.15),
    (0.0, 0.15),
    (1.2, 2.8),
    (0.03, 0.04),
    (0.08, 0.12),
    (0.06, 0.10),
    (0.04, 0.07),
    (0.3, 0.7),
    (-0.1, 0.1),
];

/// Where the bowl stands (x, nominal y) in pour and scoop.
pub const BOWL_SPOT: [f64; 2] = [0.65, -0.2];

fn iso(p: [f64; 3], r: na::UnitQuaternion<f64>) -> Iso {
    Iso::from_parts(na::Translation3::new(p[0], p[1], p[2]), r)
}

fn ik_settings() -> IkSettings {
    IkSettings {
        pos_tol: 5e-4,
        rot_tol: 5e-3,
        ..IkSettings::default()
    }
}

impl Task3d for Pour3d {
    fn name(&self) -> &'static str {
        "pour3d"
    }
    fn names(&self) -> &'static [&'static str] {
        &POUR_NAMES
    }
    fn bounds(&self) -> &'static [(f64, f64)] {
        &POUR_BOUNDS
    }
    fn param_idx(&self) -> &'static [usize] {
        &[0, 1, 2, 3, 4]
    }
    fn context_idx(&self) -> &'static [usize] {
        &[5, 6, 7, 8, 9, 10]
    }

    fn run(&self, x: &[f64], record_every: u64) -> Result<(Outcome3d, World), K3dError> {
        self.check(x)?;
        let [grasp, rx, ry, rz, tilt, cup_r, cup_h, bowl_r, bowl_h, fill, bowl_y] =
            <[f64; 11]>::try_from(x).map_err(|_| K3dError::DimensionMismatch {
                what: "pour3d",
                expected: 11,
                got: x.len(),
            })?;
        let mut w = World::new(self.settings.clone())?;
        w.record_every = record_every;
        let by = BOWL_SPOT[1] + bowl_y;
        let bowl = w.add_object(
            "bowl",
            ObjectKind::Bowl {
                radius: bowl_r,
                height: bowl_h,
            },
            BOWL_SPOT[0],
            by,
            0.0,
        )?;
        let rim = [BOWL_SPOT[0] + rx, by + ry, TABLE_HEIGHT + bowl_h + rz];
        // Cup frame = bottom centre; tool at the grasp height on the cup axis.
        let cup_base = [rim[0], rim[1], rim[2] - cup_h];
        let in_tool = iso([0.0, 0.0, -grasp * cup_h], na::UnitQuaternion::identity());
        let tool_target = iso(
            [cup_base[0], cup_base[1], cup_base[2] + grasp * cup_h],
            na::UnitQuaternion::identity(),
        );
        let q0 = w.pr2().home();
        // Collision model with the cup's hull attached, for a collision-free IK solution.
        let mut model = w.collision_model()?;
        model.attached.push(cup_hull(cup_r, cup_h, in_tool));
        let sol = match solve_ik_free(
            w.pr2(),
            &model,
            Arm::Right,
            &tool_target,
            &q0,
            &ik_settings(),
            20,
        ) {
            Ok(s) => s,
            Err(K3dError::Unreachable { .. }) => {
                return Ok((Outcome3d::illegal("pour pose unreachable".into(), 0), w))
            }
            Err(K3dError::InCollision { detail, .. }) => {
                return Ok((
                    Outcome3d::illegal(format!("pour pose collides: {detail}"), 0),
                    w,
                ))
            }
            Err(e) => return Err(e),
        };
        // The cup is created at the grasp pose (held from the start).
        let cup = w.add_object_held(
            "cup",
            ObjectKind::Cup {
                radius: cup_r,
                height: cup_h,
            },
            Arm::Right,
            in_tool,
            &sol.q,
        )?;
        let q_start = w.config().to_vec();
        // Legality of the start and of the tilting sweep.
        let roll = w.pr2().joint_index("r_wrist_roll_joint")?;
        let sign = if ry >= 0.0 { 1.0 } else { -1.0 };
        for k in 0..=12 {
            let mut q = q_start.clone();
            q[roll] += sign * tilt * k as f64 / 12.0;
            if let Some(c) = model.check(w.pr2(), &q)? {
                let why = format!("{} touches {} at {}/12 of the tilt", c.a, c.b, k);
                return Ok((Outcome3d::illegal(why, 0), w));
            }
        }
        w.set_config(&q_start)?;
        let n = w.fill(cup, fill)?;
        if n == 0 {
            return Err(K3dError::Physics("the cup holds no particles".into()));
        }
        let dt = w.settings().dt;
        w.run((0.4 / dt) as usize)?;
        // Tilt at 2 rad/s.
        let n_tilt = ((tilt / (2.0 * dt)).ceil() as usize).max(1);
        for s in 1..=n_tilt {
            let mut q = q_start.clone();
            q[roll] += sign * tilt * s as f64 / n_tilt as f64;
            w.set_config(&q)?;
            w.step()?;
        }
        let mut waited = 0.0;
        while waited < 3.0 {
            w.run(12)?;
            waited += 12.0 * dt;
            if waited > 0.5 && w.max_particle_speed() < 0.05 {
                break;
            }
        }
        let inside = w.count_inside(bowl)?;
        let p = inside as f64 / n as f64;
        let out = Outcome3d {
            legal: true,
            score: (2.0 * (10.0 * p - 9.5)).exp() - 1.0,
            measure: p,
            steps: w.steps(),
            reason: None,
        };
        Ok((out, w))
    }
}

/// The solid hull of a held cup for collision checks.
fn cup_hull(r: f64, h: f64, in_tool: Iso) -> Attached {
    let c = iso(
        [0.0, 0.0, h / 2.0],
        na::UnitQuaternion::from_axis_angle(&na::Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
    );
    Attached {
        arm: Arm::Right,
        in_tool: in_tool * c,
        shape: rapier3d::prelude::SharedShape::cylinder((h / 2.0) as f32, r as f32),
    }
}

/// Kitchen3D scoop (8-D, 3 context dimensions); layout in the module docs.
#[derive(Debug, Clone)]
pub struct Scoop3d {
    /// Physics settings (smaller particles than pour by default).
    pub settings: WorldSettings,
}

impl Default for Scoop3d {
    fn default() -> Self {
        Self {
            settings: WorldSettings {
                particle_radius: 0.0075,
                ..WorldSettings::default()
            },
        }
    }
}

const SCOOP_NAMES: [&str; 8] = ["u1", "v1", "u2", "v2", "tilt", "bowl_r", "bowl_h", "fill"];
const SCOOP_BOUNDS: [(f64, f64); 8] = [
    (0.0, 1.0),
    (0.0, 1.0),
    (0.0, 1.0),
    (0.0, 1.0),
    (0.0, 1.0),
    (0.08, 0.11),
    (0.04, 0.06),
    (0.25, 0.5),
];

/// Largest pitch of the spoon head during the lift (rad), reached at `tilt = 1`: beyond
/// π/2 the head's opening faces down and its load falls out.
pub const MAX_TILT: f64 = 2.0;

/// Start solutions tried for a scoop's joint path (the first from home).
pub const SCOOP_STARTS: u64 = 6;

/// Capacity of the spoon head in particles of radius `r`: `V_head / (2r)³`.
pub fn spoon_capacity(r: f64) -> f64 {
    let ri = SPOON_RADIUS - WALL;
    std::f64::consts::PI * ri * ri * (SPOON_DEPTH - WALL) / (8.0 * r * r * r)
}

impl Task3d for Scoop3d {
    fn name(&self) -> &'static str {
        "scoop3d"
    }
    fn names(&self) -> &'static [&'static str] {
        &SCOOP_NAMES
    }
    fn bounds(&self) -> &'static [(f64, f64)] {
        &SCOOP_BOUNDS
    }
    fn param_idx(&self) -> &'static [usize] {
        &[0, 1, 2, 3, 4]
    }
    fn context_idx(&self) -> &'static [usize] {
        &[5, 6, 7]
    }

    fn run(&self, x: &[f64], record_every: u64) -> Result<(Outcome3d, World), K3dError> {
        self.check(x)?;
        let [u1, v1, u2, v2, tilt, bowl_r, bowl_h, fill] =
            <[f64; 8]>::try_from(x).map_err(|_| K3dError::DimensionMismatch {
                what: "scoop3d",
                expected: 8,
                got: x.len(),
            })?;
        let mut w = World::new(self.settings.clone())?;
        w.record_every = record_every;
        let (bx, by) = (BOWL_SPOT[0], BOWL_SPOT[1]);
        let bowl = w.add_object(
            "bowl",
            ObjectKind::Bowl {
                radius: bowl_r,
                height: bowl_h,
            },
            bx,
            by,
            0.0,
        )?;
        let big_r = bowl_r - WALL - SPOON_RADIUS - 0.005;
        let p1 = [(2.0 * u1 - 1.0) * big_r, (2.0 * v1 - 1.0) * big_r];
        let p2 = [(2.0 * u2 - 1.0) * big_r, (2.0 * v2 - 1.0) * big_r];
        for (name, p) in [("entry", p1), ("exit", p2)] {
            if p[0].hypot(p[1]) > big_r {
                return Ok((
                    Outcome3d::illegal(format!("{name} point outside the bowl"), 0),
                    w,
                ));
            }
        }
        let n = w.fill(bowl, fill)?;
        let dt = w.settings().dt;
        // Tool frame: x pointing down (top grasp of the handle), y along world y.
        let down = na::UnitQuaternion::from_axis_angle(
            &na::Vector3::y_axis(),
            std::f64::consts::FRAC_PI_2,
        );
        let grip_z = SPOON_DEPTH + SPOON_HANDLE - 0.03;
        let handle_x = SPOON_RADIUS - WALL / 2.0;
        // Spoon frame in the tool frame: tool = spoon · (handle_x, 0, grip_z) · down.
        let tool_in_spoon = iso([handle_x, 0.0, grip_z], down);
        let in_tool = tool_in_spoon.inverse();
        // Pitch axis −y: a positive pitch turns the head's opening towards the robot (−x),
        // the wrist bending forward.
        let axis = -na::Vector3::y_axis();
        // Head poses along the motion as (centre xy, height of the head's lowest point,
        // pitch); the frame (head bottom centre) is raised by r·sin(pitch) so the pitched
        // head's leading edge keeps the clearance.
        let bottom = TABLE_HEIGHT + WALL + 0.004;
        let above = TABLE_HEIGHT + bowl_h + 0.05;
        let spoon_at = |p: [f64; 2], zlow: f64, pitch: f64| {
            iso(
                [
                    bx + p[0],
                    by + p[1],
                    zlow + SPOON_RADIUS * pitch.sin().max(0.0),
                ],
                na::UnitQuaternion::from_axis_angle(&axis, pitch),
            )
        };
        type Key = ([f64; 2], f64, f64);
        let keys: Vec<(Key, usize)> = vec![
            ((p1, above, 0.0), 0),
            ((p1, bottom, 0.0), (0.6 / dt) as usize),
            ((p2, bottom, 0.0), (1.0 / dt) as usize),
            ((p2, above + 0.03, MAX_TILT * tilt), (1.0 / dt) as usize),
        ];
        let q0 = w.pr2().home();
        let (k0, _) = keys[0];
        let first = spoon_at(k0.0, k0.1, k0.2) * tool_in_spoon;
        // The robot (not the spoon, which must enter the bowl) must stay clear of the scene.
        let model = w.collision_model()?;
        let step_ik = IkSettings {
            max_iters: 100,
            restarts: 0,
            pos_tol: 1e-3,
            rot_tol: 1e-2,
            ..IkSettings::default()
        };
        let mut targets = Vec::new();
        for k in 1..keys.len() {
            let (a, b) = (keys[k - 1].0, keys[k].0);
            let steps = keys[k].1.max(1);
            for s in 1..=steps {
                let t = s as f64 / steps as f64;
                let lerp = |u: f64, v: f64| u + t * (v - u);
                let xy = [lerp(a.0[0], b.0[0]), lerp(a.0[1], b.0[1])];
                targets.push((
                    k,
                    spoon_at(xy, lerp(a.1, b.1), lerp(a.2, b.2)) * tool_in_spoon,
                ));
            }
        }
        // The joint path is planned before any physics: a start solution (from home, then
        // from seeded random arm configurations), then every waypoint by IK from the previous
        // one, the robot checked against the scene; the first start whose whole path is
        // feasible is used.
        let idx = w.pr2().arm_indices(Arm::Right);
        let mut path = None;
        let mut why = String::from("scoop start unreachable");
        for attempt in 0..SCOOP_STARTS {
            let mut start = q0.clone();
            if attempt > 0 {
                let mut rng = ChaCha8Rng::seed_from_u64(0x5c00 + attempt);
                for &i in &idx {
                    let j = &w.pr2().joints()[i];
                    start[i] = rng.random_range(j.lower..=j.upper);
                }
            }
            let mut q = match solve_ik(w.pr2(), Arm::Right, &first, &start, &ik_settings()) {
                Ok(sol) => sol.q,
                Err(K3dError::Unreachable { .. }) => continue,
                Err(e) => return Err(e),
            };
            if let Some(c) = model.check(w.pr2(), &q)? {
                why = format!("scoop start collides: {} touches {}", c.a, c.b);
                continue;
            }
            let mut qs = vec![q.clone()];
            for (k, target) in &targets {
                match solve_ik(w.pr2(), Arm::Right, target, &q, &step_ik) {
                    Ok(sol) => q = sol.q,
                    Err(K3dError::Unreachable { .. }) => {
                        why = format!("scoop path unreachable in segment {k}");
                        break;
                    }
                    Err(e) => return Err(e),
                }
                if let Some(c) = model.check(w.pr2(), &q)? {
                    why = format!("{} touches {} in segment {k}", c.a, c.b);
                    break;
                }
                qs.push(q.clone());
            }
            if qs.len() == targets.len() + 1 {
                path = Some(qs);
                break;
            }
        }
        let Some(qs) = path else {
            w.set_config(&q0)?;
            return Ok((Outcome3d::illegal(why, 0), w));
        };
        let spoon = w.add_object_held("spoon", ObjectKind::Spoon, Arm::Right, in_tool, &qs[0])?;
        w.run((0.4 / dt) as usize)?;
        for q in &qs[1..] {
            w.set_config(q)?;
            w.step()?;
        }
        w.run((0.5 / dt) as usize)?;
        let in_spoon = w.count_inside(spoon)? as f64;
        let in_bowl = w.count_inside(bowl)?;
        let outside = n.saturating_sub(in_bowl).saturating_sub(in_spoon as usize) as f64;
        let cap = spoon_capacity(w.settings().particle_radius);
        let xm = (in_spoon - outside) / cap;
        let out = Outcome3d {
            legal: true,
            score: xm - 0.5,
            measure: xm,
            steps: w.steps(),
            reason: None,
        };
        Ok((out, w))
    }
}
