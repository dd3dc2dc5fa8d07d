//! Move, pick, place, push and fill (reference code `find_path`, `grasp`, `place`, `push`,
//! `get_liquid_from_faucet`; spec §4.1, §4.7).

use super::{check_in, go_to, MotionConfig, Outcome, Primitive};
use crate::k2d::consts::*;
use crate::k2d::error::K2dError;
use crate::k2d::geometry::Pose;
use crate::k2d::objects::ObjectKind;
use crate::k2d::scores::g_push;
use crate::k2d::world::{ObjectId, World};

/// Move the gripper to a pose along a bi-RRT path (spec §4.1).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Move {
    /// Speed and planner settings.
    pub motion: MotionConfig,
}

/// Parameters of [`Move`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MoveParams {
    /// Goal pose of the gripper.
    pub target: Pose,
    /// Angle at which the gripper translates.
    pub motion_angle: f64,
}

impl Primitive for Move {
    type P = MoveParams;

    fn name(&self) -> &'static str {
        "move"
    }

    /// Score 1 when the gripper ends within 0.1 of the target, −1 (illegal) when no path.
    fn execute(&self, world: &mut World, p: &MoveParams) -> Result<Outcome, K2dError> {
        let Some(steps) = go_to(world, p.target, p.motion_angle, &self.motion, &[])? else {
            return Ok(Outcome::illegal("no collision-free path", 0));
        };
        let err = world.gripper_pose().metric(&p.target);
        Ok(Outcome::pass_fail(
            err < 0.1,
            err,
            steps,
            "did not reach the target",
        ))
    }
}

/// Pick an object: approach from above, descend to the grasp at `grasp_ratio`, close, and
/// hold it if both fingers touch (reference code `grasp`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Pick {
    /// Speed and planner settings.
    pub motion: MotionConfig,
}

/// Parameters of [`Pick`].
#[derive(Debug, Clone, PartialEq)]
pub struct PickParams {
    /// Name of the object.
    pub object: String,
    /// Grasp height (cups, block) or position along the handle (spoon, stirrer), in `[0, 1]`.
    pub grasp_ratio: f64,
}

impl Primitive for Pick {
    type P = PickParams;

    fn name(&self) -> &'static str {
        "pick"
    }

    /// Score 1 when the object is held afterwards, −1 otherwise.
    fn execute(&self, world: &mut World, p: &PickParams) -> Result<Outcome, K2dError> {
        let id = world.find(&p.object)?;
        check_in("grasp ratio", p.grasp_ratio, 0.0, 1.0)?;
        if let Some(h) = world.held() {
            let reason = if h.object == id {
                "already holding it"
            } else {
                "the gripper holds another object"
            };
            return Ok(Outcome::illegal(reason, 0));
        }
        let kind = world.object(id)?.kind;
        if kind.grasp_width() > OPEN_WIDTH {
            return Ok(Outcome::illegal("wider than the open gripper", 0));
        }
        let pose = world.object_pose(id)?;
        if pose.angle.abs() > 0.05 {
            return Ok(Outcome::illegal("object is not upright", 0));
        }
        let mut steps = world.open_gripper(1.0)?;
        let off = kind.grasp_offset(p.grasp_ratio);
        let grasp = Pose::new(pose.x + off[0], pose.y + off[1], 0.0);
        let above = Pose::new(
            grasp.x,
            pose.y + kind.height() + 0.5 + FINGER_HEIGHT / 2.0,
            0.0,
        );
        let Some(s) = go_to(world, above, 0.0, &self.motion, &[])? else {
            return Ok(Outcome::illegal("no path above the object", steps));
        };
        steps += s;
        let Some(s) = go_to(world, grasp, 0.0, &self.motion, &[])? else {
            return Ok(Outcome::illegal("no path down to the grasp", steps));
        };
        steps += s;
        steps += world.close_gripper(1.0)?;
        let held = world.grasp(id)?;
        steps +=
            world.move_gripper_linear(Pose::new(grasp.x, grasp.y + EPS, 0.0), self.motion.speed)?;
        Ok(Outcome::pass_fail(
            held,
            f64::from(u8::from(held)),
            steps,
            "fingers did not both touch",
        ))
    }
}

/// Place the held object upright on the table (or on another object) at `x` (reference code
/// `place`, and the coffee task's `stack`).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Place {
    /// Speed and planner settings.
    pub motion: MotionConfig,
}

/// Parameters of [`Place`].
#[derive(Debug, Clone, PartialEq)]
pub struct PlaceParams {
    /// x of the object's reference point after placing.
    pub x: f64,
    /// Name of the object to stand on (its top is the support), or `None` for the table.
    pub on: Option<String>,
}

impl Primitive for Place {
    type P = PlaceParams;

    fn name(&self) -> &'static str {
        "place"
    }

    /// Score 1 when the object rests upright within 0.2 of the target, −1 otherwise.
    fn execute(&self, world: &mut World, p: &PlaceParams) -> Result<Outcome, K2dError> {
        check_in("place x", p.x, WORLD_X.0, WORLD_X.1)?;
        let Some(held) = world.held() else {
            return Err(K2dError::NotHolding {
                primitive: "place",
                expected: "an object".into(),
            });
        };
        let support_y = match &p.on {
            None => 0.0,
            Some(name) => {
                let sid = world.find(name)?;
                if sid == held.object {
                    return Ok(Outcome::illegal("cannot place an object on itself", 0));
                }
                world.object_pose(sid)?.y + world.object(sid)?.kind.height()
            }
        };
        let target_obj = Pose::new(p.x, support_y + EPS, 0.0);
        let inv = held.relative.relative(&Pose::default());
        let gripper_goal = target_obj.compose(&inv);
        let Some(mut steps) = go_to(world, gripper_goal, 0.0, &self.motion, &[])? else {
            return Ok(Outcome::illegal(
                "no collision-free path to the placement",
                0,
            ));
        };
        let object = held.object;
        steps += world.open_gripper(1.0)?;
        let kind_h = world.object(object)?.kind.height();
        let up = Pose::new(
            gripper_goal.x,
            support_y + kind_h + 0.5 + FINGER_HEIGHT / 2.0,
            0.0,
        );
        steps += world.move_gripper_linear(up, self.motion.speed)?;
        world.run(50)?;
        steps += 50;
        let pose = world.object_pose(object)?;
        let err = (pose.x - p.x).abs();
        let ok = err < 0.2 && pose.angle.abs() < 0.1 && (pose.y - support_y).abs() < 0.2;
        Ok(Outcome::pass_fail(
            ok,
            err,
            steps,
            "object did not come to rest at the target",
        ))
    }
}

/// Push an object along the table to `goal_x` with the closed gripper (reference code
/// `push`); score `g_push = 2 − |x_final − goal|` (spec §4.4's form).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Push {
    /// Speed and planner settings.
    pub motion: MotionConfig,
}

/// Parameters of [`Push`].
#[derive(Debug, Clone, PartialEq)]
pub struct PushParams {
    /// Name of the pushed object.
    pub object: String,
    /// x the object's reference point should reach.
    pub goal_x: f64,
    /// Horizontal gap between the gripper and the object before the push starts (> 0).
    pub gap: f64,
    /// Pushing speed.
    pub speed: f64,
}

impl Primitive for Push {
    type P = PushParams;

    fn name(&self) -> &'static str {
        "push"
    }

    fn execute(&self, world: &mut World, p: &PushParams) -> Result<Outcome, K2dError> {
        let id = world.find(&p.object)?;
        check_in("push goal x", p.goal_x, WORLD_X.0, WORLD_X.1)?;
        check_in("push gap", p.gap, 1e-3, 10.0)?;
        check_in("push speed", p.speed, 1e-3, 10.0)?;
        if world.held().is_some() {
            return Err(K2dError::NotHolding {
                primitive: "push",
                expected: "nothing".into(),
            });
        }
        let pose = world.object_pose(id)?;
        let width = match world.object(id)?.kind {
            ObjectKind::Cup(s) => s.width,
            k => k.grasp_width(),
        };
        let start_x = pose.x;
        if p.goal_x == start_x {
            return Ok(Outcome {
                legal: true,
                score: 2.0,
                success: true,
                measure: 0.0,
                steps: 0,
                reason: None,
            });
        }
        let dir = (p.goal_x - start_x).signum();
        let mut steps = world.close_gripper(1.0)?;
        let y = pose.y + FINGER_HEIGHT / 2.0 + EPS;
        let start = Pose::new(start_x - dir * (width / 2.0 + p.gap + FINGER_WIDTH), y, 0.0);
        let Some(s) = go_to(world, start, 0.0, &self.motion, &[])? else {
            return Ok(Outcome::illegal("no path to the push start", steps));
        };
        steps += s;
        let end = Pose::new(p.goal_x - dir * (width / 2.0 + FINGER_WIDTH), y, 0.0);
        steps += world.move_gripper_linear(end, p.speed)?;
        world.run(20)?;
        steps += 20;
        let fin = world.object_pose(id)?;
        let score = g_push([fin.x, 0.0], [p.goal_x, 0.0]);
        Ok(Outcome {
            legal: true,
            score,
            success: score > 0.0,
            measure: (fin.x - p.goal_x).abs(),
            steps,
            reason: if score > 0.0 {
                None
            } else {
                Some("object far from the goal")
            },
        })
    }
}

/// Fill the held cup under the faucet for `duration` seconds (reference code
/// `get_liquid_from_faucet`). Score: fraction of the released particles caught by the cup.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Fill {
    /// Speed and planner settings.
    pub motion: MotionConfig,
}

/// Parameters of [`Fill`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FillParams {
    /// Time under the faucet (s).
    pub duration: f64,
}

impl Fill {
    /// Gripper pose that puts the held cup's mouth under the nozzle.
    fn under_faucet(world: &World, cup: ObjectId, rel: Pose) -> Result<Pose, K2dError> {
        let f = world.faucet().ok_or_else(|| K2dError::UnknownObject {
            name: "faucet".into(),
            known: world
                .objects()
                .iter()
                .map(|o| o.name.as_str())
                .collect::<Vec<_>>()
                .join(", "),
        })?;
        let nozzle = f.spec.nozzle();
        let h = world.object(cup)?.kind.height();
        // Gripper above the cup's reference point by -rel (upright grasp).
        let grip_above_bottom = -rel.y;
        let top_of_fingers = grip_above_bottom + FINGER_HEIGHT / 2.0;
        let clear_y = nozzle[1] - 0.1;
        let gy = if top_of_fingers > h {
            clear_y - FINGER_HEIGHT / 2.0
        } else {
            clear_y - h + grip_above_bottom
        };
        Ok(Pose::new(nozzle[0] - rel.x, gy, 0.0))
    }
}

impl Primitive for Fill {
    type P = FillParams;

    fn name(&self) -> &'static str {
        "fill"
    }

    fn execute(&self, world: &mut World, p: &FillParams) -> Result<Outcome, K2dError> {
        check_in("fill duration", p.duration, 0.0, 600.0)?;
        let held = match world.held() {
            Some(h) if matches!(world.object(h.object)?.kind, ObjectKind::Cup(_)) => h,
            _ => {
                return Err(K2dError::NotHolding {
                    primitive: "fill",
                    expected: "a cup".into(),
                })
            }
        };
        let goal = Self::under_faucet(world, held.object, held.relative)?;
        let Some(mut steps) = go_to(world, goal, 0.0, &self.motion, &[])? else {
            return Ok(Outcome::illegal("no path under the faucet", 0));
        };
        let before = world.particles_in_cup(held.object)?.len();
        let released_before = world.particles().len();
        let n = (p.duration / world.settings().dt).round() as usize;
        world.run(n)?;
        world.run(100)?;
        steps += n + 100;
        let caught = world
            .particles_in_cup(held.object)?
            .len()
            .saturating_sub(before);
        let released = world.particles().len() - released_before;
        let fraction = if released > 0 {
            caught as f64 / released as f64
        } else {
            0.0
        };
        Ok(Outcome {
            legal: true,
            score: fraction,
            success: caught > 0,
            measure: caught as f64,
            steps,
            reason: if caught > 0 {
                None
            } else {
                Some("no liquid reached the cup")
            },
        })
    }
}
