//! Pour, scoop, dump and stir: the primitives that move liquid particles (spec §4.2, §4.3,
//! §4.7; reference code `pour`, `scoop`, `dump`, `stir`).

use std::collections::HashSet;
use std::f64::consts::FRAC_PI_2;

use super::{check_in, go_to, MotionConfig, Outcome, Primitive};
use crate::k2d::collision::{CollisionChecker, StaticCopy};
use crate::k2d::consts::*;
use crate::k2d::dmp::{linear_demo, Dmp, DmpSettings};
use crate::k2d::error::K2dError;
use crate::k2d::geometry::Pose;
use crate::k2d::objects::{CupSpec, ObjectKind, SpoonSpec};
use crate::k2d::scores::{g_pour, ScoopScoring};
use crate::k2d::world::{ObjectId, World};

fn cup_of(world: &World, name: &str) -> Result<(ObjectId, CupSpec), K2dError> {
    let id = world.find(name)?;
    let o = world.object(id)?;
    match o.kind {
        ObjectKind::Cup(s) => Ok((id, s)),
        k => Err(K2dError::WrongKind {
            name: o.name.clone(),
            actual: k.label(),
            expected: "a cup",
        }),
    }
}

fn held_of_kind(
    world: &World,
    primitive: &'static str,
    label: &'static str,
) -> Result<(ObjectId, Pose, ObjectKind), K2dError> {
    if let Some(h) = world.held() {
        let kind = world.object(h.object)?.kind;
        if kind.label() == label {
            return Ok((h.object, h.relative, kind));
        }
    }
    Err(K2dError::NotHolding {
        primitive,
        expected: format!("a {label}"),
    })
}

/// The reference code's `np.sign`: −1, 0 or 1.
pub(crate) fn sign0(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

/// Pour settings; defaults are the spec's (§4.2).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PourConfig {
    /// Tilt speed (rad/s).
    pub tilt_speed: f64,
    /// Longest time from the start of the tilt to the count (s).
    pub timeout: f64,
    /// Whether to rotate back upright after counting.
    pub rotate_back: bool,
    /// Speed of rotating back (rad/s).
    pub return_speed: f64,
    /// Approach motion.
    pub motion: MotionConfig,
}

impl Default for PourConfig {
    fn default() -> Self {
        Self {
            tilt_speed: POUR_TILT_SPEED,
            timeout: POUR_TIMEOUT,
            rotate_back: true,
            return_speed: POUR_RETURN_SPEED,
            motion: MotionConfig::default(),
        }
    }
}

/// Pour from the held cup into a target cup (spec §4.2).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pour {
    /// Settings.
    pub config: PourConfig,
}

/// Parameters of [`Pour`] (the θ of spec §4.2 without the grasp, which the pick did).
#[derive(Debug, Clone, PartialEq)]
pub struct PourParams {
    /// Name of the target cup.
    pub target: String,
    /// Gripper x relative to the target cup's bottom centre.
    pub rel_x: f64,
    /// Gripper y relative to the target cup's bottom centre.
    pub rel_y: f64,
    /// Tilt magnitude; the gripper turns by `dangle · sign(rel_x)` so the cup tips towards the
    /// target (and not at all when `rel_x = 0`, as `np.sign` does).
    pub dangle: f64,
}

impl Pour {
    /// Whether the pour from the current grasp at `(rel_x, rel_y)` is legal: the start pose is
    /// free and the tilting sweep misses everything (target cup, table), checked in a static
    /// copy. This is the spec's "return −1 without simulating" test.
    pub fn sweep_is_free(world: &World, pour_pose: Pose, tilt: f64) -> bool {
        let checker = StaticCopy::of_world(world, &[]);
        let tilted = Pose::new(pour_pose.x, pour_pose.y, pour_pose.angle + tilt);
        checker.pose_free(&pour_pose) && checker.path_free(&pour_pose, &tilted)
    }
}

impl Primitive for Pour {
    type P = PourParams;

    fn name(&self) -> &'static str {
        "pour"
    }

    /// Moves to the pour pose, tilts at `tilt_speed` until the particles above the target stop
    /// (`|v_y| ≤ 0.01`) or the timeout, counts the fraction `x` of the cup's particles that
    /// are in the target cup and scores `g_pour(x)`.
    fn execute(&self, world: &mut World, p: &PourParams) -> Result<Outcome, K2dError> {
        let (target, tspec) = cup_of(world, &p.target)?;
        let (cup, _, _) = held_of_kind(world, "pour", "cup")?;
        check_in("pour rel_x", p.rel_x, -20.0, 20.0)?;
        check_in("pour rel_y", p.rel_y, -20.0, 30.0)?;
        check_in("pour dangle", p.dangle, 0.0, 2.0 * std::f64::consts::PI)?;
        let cfg = &self.config;
        let tpose = world.object_pose(target)?;
        let pour_pose = Pose::new(tpose.x + p.rel_x, tpose.y + p.rel_y, 0.0);
        let tilt = p.dangle * sign0(p.rel_x);
        let Some(mut steps) = go_to(world, pour_pose, 0.0, &cfg.motion, &[])? else {
            return Ok(Outcome::illegal("no path to the pour pose", 0));
        };
        if !Pour::sweep_is_free(world, pour_pose, tilt) {
            return Ok(Outcome::illegal("the tilting sweep collides", steps));
        }
        let poured: Vec<usize> = world.particles_in_cup(cup)?;
        if poured.is_empty() {
            return Ok(Outcome::illegal("nothing to pour", steps));
        }
        let dt = world.settings().dt;
        let tilted = Pose::new(pour_pose.x, pour_pose.y, tilt);
        let mut t = world.move_gripper_linear(tilted, cfg.tilt_speed)?;
        let half = tspec.width / 2.0;
        let stopped = |w: &World| {
            (0..w.particles().len()).all(|i| {
                let q = w.particle_position(i);
                let v = w.particle_velocity(i);
                (q[0] - tpose.x).abs() >= half || q[1] < tpose.y + 0.1 || v[1].abs() <= 0.01
            })
        };
        while (t as f64) * dt < cfg.timeout && !stopped(world) {
            world.run(2)?;
            t += 2;
        }
        steps += t;
        let in_target: HashSet<usize> = world.particles_in_cup(target)?.into_iter().collect();
        let hit = poured.iter().filter(|i| in_target.contains(i)).count();
        let fraction = hit as f64 / poured.len() as f64;
        if cfg.rotate_back {
            steps += world.move_gripper_linear(pour_pose, cfg.return_speed)?;
        }
        let score = g_pour(fraction);
        Ok(Outcome {
            legal: true,
            score,
            success: score > 0.0,
            measure: fraction,
            steps,
            reason: if score > 0.0 {
                None
            } else {
                Some("less than 95% reached the target")
            },
        })
    }
}

/// Scoop settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoopConfig {
    /// Speed of the demonstration the DMP is fitted to.
    pub speed: f64,
    /// Score variant (thesis `x − 0.5` by default).
    pub scoring: ScoopScoring,
    /// DMP gains.
    pub dmp: DmpSettings,
    /// Balancing rounds at the end (10 steps each) until the spoon's particles stop.
    pub balance_rounds: usize,
    /// Approach motion.
    pub motion: MotionConfig,
}

impl Default for ScoopConfig {
    fn default() -> Self {
        Self {
            speed: SCOOP_SPEED,
            scoring: ScoopScoring::THESIS,
            dmp: DmpSettings::default(),
            balance_rounds: 10,
            motion: MotionConfig::default(),
        }
    }
}

/// Scoop with the held spoon from a cup (spec §4.3).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Scoop {
    /// Settings.
    pub config: ScoopConfig,
}

/// Parameters of [`Scoop`]: three waypoints normalised to the cup's usable interior.
#[derive(Debug, Clone, PartialEq)]
pub struct ScoopParams {
    /// Name of the cup.
    pub cup: String,
    /// Start (spoon upright), each coordinate in `[0, 1]`.
    pub p1: [f64; 2],
    /// Middle (spoon upright), in `[0, 1]²`.
    pub p2: [f64; 2],
    /// End of the scoop (spoon turned to −π/2), x in `[0, 1]`, y in `[0, 1.5]`.
    pub p3: [f64; 2],
}

/// The key poses of a scoop (reference code `get_scoop_init_end_pose` and `scoop`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoopPoses {
    /// Gripper pose at the start.
    pub start: Pose,
    /// Gripper pose at the middle waypoint.
    pub middle: Pose,
    /// Gripper pose at the end of the scoop.
    pub end: Pose,
    /// Gripper pose after lifting the spoon out of the cup.
    pub lift: Pose,
}

/// Usable interior of a cup for a held tool: the lower-left corner where the tool's reference
/// point may go and the extent `(w, h)` of that rectangle (reference code `get_cup_feasible`:
/// interior less wall, tool clearance and `EPS`). `None` when the rectangle is empty.
pub fn cup_interior(
    cup_pose: Pose,
    cup: &CupSpec,
    offset_left: f64,
    offset_right: f64,
) -> Option<([f64; 2], [f64; 2])> {
    let corner = [
        cup_pose.x - cup.width / 2.0 + cup.wall + offset_left + EPS,
        cup_pose.y + cup.wall + EPS,
    ];
    let extent = [
        cup.width - 2.0 * cup.wall - offset_left - offset_right - 2.0 * EPS,
        cup.height - cup.wall - EPS,
    ];
    (extent[0] > 0.0 && extent[1] > 0.0).then_some((corner, extent))
}

impl Scoop {
    /// The scoop's key poses for a spoon held at distance `delta` above its bowl bottom.
    pub fn poses(
        cup_pose: Pose,
        cup: &CupSpec,
        spoon: &SpoonSpec,
        delta: f64,
        p: &ScoopParams,
    ) -> Option<ScoopPoses> {
        let off_l = FINGER_WIDTH + spoon.thickness / 2.0;
        let off_r = spoon.bowl_radius.max(off_l);
        let (corner, ext) = cup_interior(cup_pose, cup, off_l, off_r)?;
        let at = |q: [f64; 2]| [corner[0] + q[0] * ext[0], corner[1] + q[1] * ext[1]];
        let a1 = at(p.p1);
        let a2 = at(p.p2);
        let a3 = at(p.p3);
        let start = Pose::new(a1[0], a1[1] + delta, 0.0);
        let middle = Pose::new(a2[0], a2[1] + delta, 0.0);
        let end = Pose::new(a3[0] + delta, a3[1], -FRAC_PI_2);
        let lift = Pose::new(
            end.x,
            cup_pose.y + cup.height + spoon.bowl_radius + 1.0,
            -FRAC_PI_2,
        );
        Some(ScoopPoses {
            start,
            middle,
            end,
            lift,
        })
    }
}

impl Primitive for Scoop {
    type P = ScoopParams;

    fn name(&self) -> &'static str {
        "scoop"
    }

    /// Start pose → middle → end (turning to −π/2) → lift, tracked by a DMP; then the filled
    /// fraction `x = (in spoon − spilled) / capacity` (0 if the spoon is stuck in the cup)
    /// scores `g_scoop(x)`.
    fn execute(&self, world: &mut World, p: &ScoopParams) -> Result<Outcome, K2dError> {
        let (cup, cspec) = cup_of(world, &p.cup)?;
        let (spoon, rel, kind) = held_of_kind(world, "scoop", "spoon")?;
        let ObjectKind::Spoon(sspec) = kind else {
            unreachable!("held_of_kind checked the label")
        };
        for (what, v, hi) in [
            ("scoop p1.x", p.p1[0], 1.0),
            ("scoop p1.y", p.p1[1], 1.0),
            ("scoop p2.x", p.p2[0], 1.0),
            ("scoop p2.y", p.p2[1], 1.0),
            ("scoop p3.x", p.p3[0], 1.0),
            ("scoop p3.y", p.p3[1], 1.5),
        ] {
            check_in(what, v, 0.0, hi)?;
        }
        let cfg = &self.config;
        let delta = (rel.x * rel.x + rel.y * rel.y).sqrt();
        let cpose = world.object_pose(cup)?;
        let Some(poses) = Scoop::poses(cpose, &cspec, &sspec, delta, p) else {
            return Ok(Outcome::illegal(
                "cup too small to scoop with this spoon",
                0,
            ));
        };
        let checker = StaticCopy::of_world(world, &[]);
        if !checker.pose_free(&poses.start) || !checker.pose_free(&poses.lift) {
            return Ok(Outcome::illegal("start or end pose collides", 0));
        }
        let Some(mut steps) = go_to(world, poses.start, 0.0, &cfg.motion, &[])? else {
            return Ok(Outcome::illegal("no path to the scoop start", 0));
        };
        let initial = world.particles_in_cup(cup)?.len();
        let dt = world.settings().dt;
        let waypoints = [world.gripper_pose(), poses.middle, poses.end, poses.lift];
        let demo = linear_demo(&waypoints, cfg.speed, dt)?;
        let dmp = Dmp::fit(&demo, dt, cfg.dmp)?;
        let track = dmp.rollout(dt, demo.len() + 2);
        let guard = StaticCopy::of_world(world, &[]);
        let (n, mut blocked) = world.follow_poses_guarded(&track, &guard)?;
        steps += n;
        let (n, b) = world.move_gripper_guarded(poses.lift, cfg.speed, &guard)?;
        steps += n;
        blocked += b;
        for _ in 0..cfg.balance_rounds {
            world.run(10)?;
            steps += 10;
            let moving = world.particles_in_spoon(spoon)?.iter().any(|&i| {
                let v = world.particle_velocity(i);
                (v[0] * v[0] + v[1] * v[1]).sqrt() > 0.1
            });
            if !moving {
                break;
            }
        }
        let in_spoon = world.particles_in_spoon(spoon)?;
        let in_cup: HashSet<usize> = world.particles_in_cup(cup)?.into_iter().collect();
        let stuck = in_spoon.iter().any(|i| in_cup.contains(i));
        let fraction = if stuck {
            0.0
        } else {
            let spilled = initial as f64 - in_spoon.len() as f64 - in_cup.len() as f64;
            (in_spoon.len() as f64 - spilled.max(0.0)) / sspec.capacity()
        };
        let score = cfg.scoring.g(fraction);
        Ok(Outcome {
            legal: true,
            score,
            success: score > 0.0,
            measure: fraction,
            steps,
            reason: if stuck {
                Some("spoon stuck in the cup")
            } else if blocked > 0 && score <= 0.0 {
                Some("the spoon was blocked by the cup on its way")
            } else if score > 0.0 {
                None
            } else {
                Some("spoon not filled enough")
            },
        })
    }
}

/// Dump the spoon's content into a cup (reference code `dump`). Score: fraction of the
/// spoon's particles that end in the cup.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Dump {
    /// Approach motion.
    pub motion: MotionConfig,
}

/// Parameters of [`Dump`].
#[derive(Debug, Clone, PartialEq)]
pub struct DumpParams {
    /// Name of the target cup.
    pub target: String,
    /// Where over the cup the spoon ends, `0` (left rim) … `1` (right rim); the coffee
    /// task's stream uses 0.8.
    pub rel_x: f64,
}

impl Primitive for Dump {
    type P = DumpParams;

    fn name(&self) -> &'static str {
        "dump"
    }

    fn execute(&self, world: &mut World, p: &DumpParams) -> Result<Outcome, K2dError> {
        let (target, tspec) = cup_of(world, &p.target)?;
        let (spoon, rel, kind) = held_of_kind(world, "dump", "spoon")?;
        let ObjectKind::Spoon(sspec) = kind else {
            unreachable!("held_of_kind checked the label")
        };
        check_in("dump rel_x", p.rel_x, 0.0, 1.0)?;
        let delta = (rel.x * rel.x + rel.y * rel.y).sqrt();
        let spoon_d = sspec.bowl_radius.max(FINGER_WIDTH);
        let tpose = world.object_pose(target)?;
        let pos_x = delta - tspec.width / 2.0 + p.rel_x * tspec.width;
        let over = Pose::new(
            tpose.x + pos_x,
            tpose.y + tspec.height + spoon_d + 1.0,
            -FRAC_PI_2,
        );
        let tipped = Pose::new(over.x - delta, over.y + delta, 0.0);
        let carried = world.particles_in_spoon(spoon)?;
        let Some(mut steps) = go_to(world, over, -FRAC_PI_2, &self.motion, &[])? else {
            return Ok(Outcome::illegal("no path over the target cup", 0));
        };
        let guard = StaticCopy::of_world(world, &[]);
        steps += world.move_gripper_guarded(tipped, 0.5, &guard)?.0;
        world.run(150)?;
        steps += 150;
        let in_target: HashSet<usize> = world.particles_in_cup(target)?.into_iter().collect();
        let fraction = if carried.is_empty() {
            0.0
        } else {
            carried.iter().filter(|i| in_target.contains(i)).count() as f64 / carried.len() as f64
        };
        Ok(Outcome {
            legal: true,
            score: fraction,
            success: fraction > 0.5,
            measure: fraction,
            steps,
            reason: if carried.is_empty() {
                Some("the spoon was empty")
            } else if fraction > 0.5 {
                None
            } else {
                Some("most of the spoon's content missed the cup")
            },
        })
    }
}

/// Stir a cup with the held stirrer (reference code `stir`). Score: fraction of the cup's
/// particles still in it afterwards (1 = nothing spilled).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Stir {
    /// Approach motion.
    pub motion: MotionConfig,
}

/// Parameters of [`Stir`].
#[derive(Debug, Clone, PartialEq)]
pub struct StirParams {
    /// Name of the cup.
    pub cup: String,
    /// One end of the stroke, normalised to the usable interior (`[0, 1]²`).
    pub p1: [f64; 2],
    /// The other end.
    pub p2: [f64; 2],
    /// Number of back-and-forth strokes.
    pub strokes: usize,
}

impl Primitive for Stir {
    type P = StirParams;

    fn name(&self) -> &'static str {
        "stir"
    }

    fn execute(&self, world: &mut World, p: &StirParams) -> Result<Outcome, K2dError> {
        let (cup, cspec) = cup_of(world, &p.cup)?;
        let (_, rel, kind) = held_of_kind(world, "stir", "stirrer")?;
        for (what, v) in [
            ("stir p1.x", p.p1[0]),
            ("stir p1.y", p.p1[1]),
            ("stir p2.x", p.p2[0]),
            ("stir p2.y", p.p2[1]),
        ] {
            check_in(what, v, 0.0, 1.0)?;
        }
        if p.strokes > 100 {
            return Err(K2dError::ParameterOutOfRange {
                what: "stir strokes",
                value: p.strokes as f64,
                lo: 0.0,
                hi: 100.0,
            });
        }
        let delta = (rel.x * rel.x + rel.y * rel.y).sqrt();
        let off = FINGER_WIDTH + kind.grasp_width() / 2.0;
        let cpose = world.object_pose(cup)?;
        let Some((corner, ext)) = cup_interior(cpose, &cspec, off, off) else {
            return Ok(Outcome::illegal("cup too small to stir", 0));
        };
        let at = |q: [f64; 2]| {
            Pose::new(
                corner[0] + q[0] * ext[0],
                corner[1] + q[1] * ext[1] + delta,
                0.0,
            )
        };
        let (a, b) = (at(p.p1), at(p.p2));
        let before = world.particles_in_cup(cup)?;
        let Some(mut steps) = go_to(world, a, 0.0, &self.motion, &[])? else {
            return Ok(Outcome::illegal("no path into the cup", 0));
        };
        let guard = StaticCopy::of_world(world, &[]);
        for _ in 0..p.strokes {
            steps += world.move_gripper_guarded(b, 1.0, &guard)?.0;
            steps += world.move_gripper_guarded(a, 1.0, &guard)?.0;
        }
        let now: HashSet<usize> = world.particles_in_cup(cup)?.into_iter().collect();
        let kept = if before.is_empty() {
            1.0
        } else {
            before.iter().filter(|i| now.contains(i)).count() as f64 / before.len() as f64
        };
        Ok(Outcome {
            legal: true,
            score: kept,
            success: kept >= 0.95,
            measure: kept,
            steps,
            reason: if kept >= 0.95 {
                None
            } else {
                Some("stirring spilled liquid")
            },
        })
    }
}
