//! The free-flying 3-DOF gripper (spec §4.1) with the substitute of spec §7 pitfall 19.
//!
//! The gripper is one kinematic-position body (the palm) carrying the two finger boxes
//! (0.6 × 2.0) as colliders, so it follows commanded poses exactly. Opening and closing move
//! the fingers along the palm's x axis at the motor speed 5; a closing finger stops where it
//! meets an object (found by a shape cast, so it never squeezes into it). A grasp counts when
//! both fingers touch the object; the object is then held by a fixed joint to the palm, with
//! contacts between palm and object switched off. Motions track speed-capped straight-line
//! interpolations (reference code `apply_lowlevel_control`) or DMP rollouts.

use rapier2d::math::{Pose as RPose, Vector as RVec};
use rapier2d::parry::query::{self, ShapeCastOptions};
use rapier2d::prelude::*;

use super::collision::CollisionChecker;
use super::consts::*;
use super::error::{positive, K2dError};
use super::geometry::{rotate, Pose};
use super::world::{ObjectId, World, COMBINE};

/// Distance below which a finger counts as touching an object.
pub const TOUCH_DISTANCE: f64 = 0.02;
/// Gap a closing finger keeps from what it meets.
const CLOSE_GAP: f64 = 0.005;

/// What the gripper holds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Held {
    /// The held object.
    pub object: ObjectId,
    /// Its pose in the gripper frame.
    pub relative: Pose,
    joint: ImpulseJointHandle,
}

/// The gripper's state.
#[derive(Debug, Clone)]
pub struct Gripper {
    pub(crate) palm: RigidBodyHandle,
    pub(crate) fingers: [ColliderHandle; 2],
    /// Commanded pose (the palm reaches it at the end of the current step).
    pub(crate) pose: Pose,
    /// Distance from the palm centre to the inner face of the left and the right finger.
    pub(crate) offsets: [f64; 2],
    applied_offsets: [f64; 2],
    pub(crate) held: Option<Held>,
}

fn finger_center(side: usize, offset: f64) -> [f64; 2] {
    let x = offset + FINGER_WIDTH / 2.0;
    if side == 0 {
        [-x, 0.0]
    } else {
        [x, 0.0]
    }
}

impl Gripper {
    pub(crate) fn new(phys: &mut PhysicsWorld, pose: Pose) -> Self {
        let palm =
            phys.insert_body(RigidBodyBuilder::kinematic_position_based().pose(pose.to_rapier()));
        let open = OPEN_WIDTH / 2.0;
        let mk = |side: usize| {
            let c = finger_center(side, open);
            ColliderBuilder::cuboid((FINGER_WIDTH / 2.0) as f32, (FINGER_HEIGHT / 2.0) as f32)
                .translation(RVec::new(c[0] as f32, c[1] as f32))
                .density(FINGER_DENSITY as f32)
                .friction(FINGER_FRICTION as f32)
                .friction_combine_rule(COMBINE)
        };
        let left = phys.insert_collider(mk(0), Some(palm));
        let right = phys.insert_collider(mk(1), Some(palm));
        Self {
            palm,
            fingers: [left, right],
            pose,
            offsets: [open, open],
            applied_offsets: [open, open],
            held: None,
        }
    }

    /// Hands the commanded pose and finger offsets to rapier before a step.
    pub(crate) fn push_targets(&mut self, phys: &mut PhysicsWorld) {
        phys.bodies[self.palm].set_next_kinematic_position(self.pose.to_rapier());
        if self.offsets != self.applied_offsets {
            for side in 0..2 {
                let c = finger_center(side, self.offsets[side]);
                if let Some(col) = phys.colliders.get_mut(self.fingers[side]) {
                    col.set_position_wrt_parent(Pose::new(c[0], c[1], 0.0).to_rapier());
                }
            }
            self.applied_offsets = self.offsets;
        }
    }

    /// World poses and shapes of the two fingers at the commanded state.
    pub(crate) fn finger_shapes(&self) -> Vec<(RPose, SharedShape)> {
        (0..2)
            .map(|side| (self.finger_pose(side, self.offsets[side]), finger_shape()))
            .collect()
    }

    fn finger_pose(&self, side: usize, offset: f64) -> RPose {
        let c = finger_center(side, offset);
        self.pose.compose(&Pose::new(c[0], c[1], 0.0)).to_rapier()
    }
}

pub(crate) fn finger_shape() -> SharedShape {
    SharedShape::cuboid((FINGER_WIDTH / 2.0) as f32, (FINGER_HEIGHT / 2.0) as f32)
}

impl World {
    /// The gripper's commanded pose.
    pub fn gripper_pose(&self) -> Pose {
        self.gripper.pose
    }

    /// The gripper pose rapier actually has (equal to the commanded one after a step).
    pub fn gripper_body_pose(&self) -> Pose {
        Pose::from_rapier(self.phys.bodies[self.gripper.palm].position())
    }

    /// Distances from the gripper centre to the inner faces of the left and right finger.
    pub fn finger_offsets(&self) -> [f64; 2] {
        self.gripper.offsets
    }

    /// What the gripper holds, if anything.
    pub fn held(&self) -> Option<Held> {
        self.gripper.held
    }

    /// Teleports the gripper (and what it holds) without simulating. Meant for setting up a
    /// scene; particles are not carried along.
    pub fn teleport_gripper(&mut self, pose: Pose) -> Result<(), K2dError> {
        check_pose("gripper pose", &pose)?;
        self.gripper.pose = pose;
        let palm = &mut self.phys.bodies[self.gripper.palm];
        palm.set_position(pose.to_rapier(), true);
        palm.set_next_kinematic_position(pose.to_rapier());
        if let Some(h) = self.gripper.held {
            let body = self.objects[h.object.0].body;
            let b = &mut self.phys.bodies[body];
            b.set_position(pose.compose(&h.relative).to_rapier(), true);
            b.set_linvel(RVec::ZERO, true);
            b.set_angvel(0.0, true);
        }
        Ok(())
    }

    /// Moves the gripper along the straight line to `target`, every coordinate at most
    /// `max_speed` per second (units/s for x and y, rad/s for the angle), all three arriving
    /// together; returns the number of steps simulated.
    pub fn move_gripper_linear(&mut self, target: Pose, max_speed: f64) -> Result<usize, K2dError> {
        check_pose("gripper target", &target)?;
        positive("gripper max speed", max_speed)?;
        let poses = linear_poses(self.gripper.pose, target, max_speed, self.settings().dt);
        for p in &poses {
            self.gripper.pose = *p;
            self.step()?;
        }
        self.gripper.pose = target;
        Ok(poses.len())
    }

    /// Moves the gripper through `poses`, one per step.
    pub fn follow_poses(&mut self, poses: &[Pose]) -> Result<usize, K2dError> {
        for p in poses {
            check_pose("gripper trajectory pose", p)?;
        }
        for p in poses {
            self.gripper.pose = *p;
            self.step()?;
        }
        Ok(poses.len())
    }

    /// Follows `poses`, one per step, where the straight move from the current pose to the
    /// next is free in `checker` (a static copy without liquid); a blocked pose is skipped and
    /// the gripper stays, as a force-limited gripper pressing against a wall would, and later
    /// poses are tried from there. This keeps the kinematic gripper from shoving cups through
    /// the table. Returns `(steps, blocked steps)`.
    pub fn follow_poses_guarded<C: CollisionChecker>(
        &mut self,
        poses: &[Pose],
        checker: &C,
    ) -> Result<(usize, usize), K2dError> {
        for p in poses {
            check_pose("gripper trajectory pose", p)?;
        }
        let mut blocked = 0;
        for p in poses {
            if checker.path_free(&self.gripper.pose, p) {
                self.gripper.pose = *p;
            } else {
                blocked += 1;
            }
            self.step()?;
        }
        Ok((poses.len(), blocked))
    }

    /// [`World::move_gripper_linear`] through [`World::follow_poses_guarded`].
    pub fn move_gripper_guarded<C: CollisionChecker>(
        &mut self,
        target: Pose,
        max_speed: f64,
        checker: &C,
    ) -> Result<(usize, usize), K2dError> {
        check_pose("gripper target", &target)?;
        positive("gripper max speed", max_speed)?;
        let poses = linear_poses(self.gripper.pose, target, max_speed, self.settings().dt);
        self.follow_poses_guarded(&poses, checker)
    }

    /// Keeps the gripper still for `steps` steps.
    pub fn hold(&mut self, steps: usize) -> Result<(), K2dError> {
        self.run(steps)
    }

    /// Releases what the gripper holds and opens the fingers at the motor speed for at most
    /// `timeout` seconds; returns the steps simulated.
    pub fn open_gripper(&mut self, timeout: f64) -> Result<usize, K2dError> {
        check_timeout(timeout)?;
        self.release();
        let max_steps = (timeout / self.settings().dt).round() as usize;
        let step = FINGER_MOTOR_SPEED * self.settings().dt;
        let open = OPEN_WIDTH / 2.0;
        let mut n = 0;
        while n < max_steps && self.gripper.offsets.iter().any(|&o| o < open) {
            for o in &mut self.gripper.offsets {
                *o = (*o + step).min(open);
            }
            self.step()?;
            n += 1;
        }
        Ok(n)
    }

    /// Closes the fingers at the motor speed for at most `timeout` seconds; each finger stops
    /// where it meets an object or at the centre. Returns the steps simulated.
    pub fn close_gripper(&mut self, timeout: f64) -> Result<usize, K2dError> {
        check_timeout(timeout)?;
        let max_steps = (timeout / self.settings().dt).round() as usize;
        let step = FINGER_MOTOR_SPEED * self.settings().dt;
        let mut n = 0;
        let mut blocked = [false; 2];
        while n < max_steps && !(blocked[0] && blocked[1]) {
            for (side, done) in blocked.iter_mut().enumerate() {
                if *done {
                    continue;
                }
                let want = step.min(self.gripper.offsets[side]);
                let free = self.finger_free_travel(side, want);
                self.gripper.offsets[side] -= free;
                if free < want || self.gripper.offsets[side] <= 0.0 {
                    *done = true;
                }
            }
            self.step()?;
            n += 1;
        }
        Ok(n)
    }

    /// How far finger `side` can move inwards, up to `want`, before touching an object.
    fn finger_free_travel(&self, side: usize, want: f64) -> f64 {
        if want <= 0.0 {
            return 0.0;
        }
        let dir_local = if side == 0 { [1.0, 0.0] } else { [-1.0, 0.0] };
        let d = rotate(dir_local, self.gripper.pose.angle);
        let vel = RVec::new((d[0] * want) as f32, (d[1] * want) as f32);
        let fpose = self.gripper.finger_pose(side, self.gripper.offsets[side]);
        let fshape = finger_shape();
        let mut toi = 1.0f64;
        for o in &self.objects {
            let body_pose = *self.phys.bodies[o.body].position();
            for p in &o.parts {
                let (shape, local) = p.shape();
                let opts = ShapeCastOptions {
                    max_time_of_impact: 1.0,
                    target_distance: CLOSE_GAP as f32,
                    stop_at_penetration: true,
                    compute_impact_geometry_on_penetration: false,
                };
                if let Ok(Some(hit)) = query::cast_shapes(
                    &fpose,
                    vel,
                    fshape.as_ref(),
                    &(body_pose * local),
                    RVec::ZERO,
                    shape.as_ref(),
                    opts,
                ) {
                    toi = toi.min(hit.time_of_impact as f64);
                }
            }
        }
        (toi * want).max(0.0)
    }

    /// Whether both fingers touch `object` (distance below [`TOUCH_DISTANCE`]).
    pub fn fingers_touch(&self, object: ObjectId) -> Result<bool, K2dError> {
        let o = self.object(object)?;
        let body_pose = *self.phys.bodies[o.body].position();
        let parts: Vec<_> = o.parts.iter().map(|p| p.shape()).collect();
        let touches = |side: usize| {
            let fpose = self.gripper.finger_pose(side, self.gripper.offsets[side]);
            let fshape = finger_shape();
            parts.iter().any(|(shape, local)| {
                query::distance(
                    &fpose,
                    fshape.as_ref(),
                    &(body_pose * *local),
                    shape.as_ref(),
                )
                .map(|d| (d.distance as f64) < TOUCH_DISTANCE)
                .unwrap_or(false)
            })
        };
        Ok(touches(0) && touches(1))
    }

    /// If both fingers touch `object`, holds it with a fixed joint; returns whether it did.
    pub fn grasp(&mut self, object: ObjectId) -> Result<bool, K2dError> {
        if let Some(h) = self.gripper.held {
            return Ok(h.object == object);
        }
        if !self.fingers_touch(object)? {
            return Ok(false);
        }
        let relative = self.gripper.pose.relative(&self.object_pose(object)?);
        let body = self.objects[object.0].body;
        let joint = FixedJointBuilder::new()
            .local_frame1(relative.to_rapier())
            .local_frame2(RPose::IDENTITY)
            .contacts_enabled(false);
        let joint = self
            .phys
            .insert_impulse_joint(self.gripper.palm, body, joint);
        self.gripper.held = Some(Held {
            object,
            relative,
            joint,
        });
        Ok(true)
    }

    /// Lets go of the held object (the fingers stay where they are).
    pub fn release(&mut self) {
        if let Some(h) = self.gripper.held.take() {
            self.phys.remove_impulse_joint(h.joint);
        }
    }

    /// Sets up a grasp without simulating (reference code `set_grasped`): the gripper at
    /// `gripper_pose`, the object below it so that the grasp is at `ratio` of its height
    /// (or along its handle), fingers at the object's width, joint made. Returns whether both
    /// fingers touch (if not, nothing is held).
    pub fn teleport_grasped(
        &mut self,
        object: ObjectId,
        ratio: f64,
        gripper_pose: Pose,
    ) -> Result<bool, K2dError> {
        check_pose("gripper pose", &gripper_pose)?;
        if !(0.0..=1.0).contains(&ratio) {
            return Err(K2dError::InvalidParameter {
                what: "grasp ratio",
                value: ratio,
                reason: "must lie in [0, 1]",
            });
        }
        self.release();
        let kind = self.object(object)?.kind;
        if kind.grasp_width() > OPEN_WIDTH {
            return Ok(false);
        }
        let off = kind.grasp_offset(ratio);
        let obj_pose = gripper_pose.compose(&Pose::new(-off[0], -off[1], 0.0));
        self.set_object_pose(object, obj_pose)?;
        // Fingers straight at the closed width, as `set_grasped` does (closing from open could
        // be blocked by a cup wall next to a spoon standing in the cup).
        self.gripper.offsets = [kind.grasp_width() / 2.0 + CLOSE_GAP; 2];
        self.teleport_gripper(gripper_pose)?;
        self.grasp(object)
    }
}

/// The per-step poses of a speed-capped straight-line move (every coordinate at most
/// `max_speed · dt` per step, all arriving together); empty when already there.
pub fn linear_poses(start: Pose, target: Pose, max_speed: f64, dt: f64) -> Vec<Pose> {
    let largest = (target.x - start.x)
        .abs()
        .max((target.y - start.y).abs())
        .max((target.angle - start.angle).abs());
    let n = (largest / (max_speed * dt)).ceil() as usize;
    (1..=n)
        .map(|k| start.lerp(&target, k as f64 / n as f64))
        .collect()
}

fn check_timeout(timeout: f64) -> Result<(), K2dError> {
    if !timeout.is_finite() || !(0.0..=600.0).contains(&timeout) {
        return Err(K2dError::ParameterOutOfRange {
            what: "gripper timeout",
            value: timeout,
            lo: 0.0,
            hi: 600.0,
        });
    }
    Ok(())
}

fn check_pose(what: &'static str, p: &Pose) -> Result<(), K2dError> {
    for v in [p.x, p.y, p.angle] {
        if !v.is_finite() {
            return Err(K2dError::InvalidParameter {
                what,
                value: v,
                reason: "must be finite",
            });
        }
    }
    Ok(())
}
