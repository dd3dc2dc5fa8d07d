//! Collision checking in a static copy of the world (spec §4.1: "collision checks run in a
//! copy of the world where all other bodies are static sensors").
//!
//! The copy freezes every body except the gripper and what it holds as a list of shapes at
//! their current poses (liquid particles are ignored, as in the reference code). The gripper
//! and held object form one rigid moving set described in the gripper frame. A pose is free
//! when the moving set keeps more than `margin` from every obstacle; a straight-line motion
//! (position and angle interpolated linearly) is checked by conservative advancement: the
//! clearance `d` at the current pose, and a bound `L` on how far any point of the moving set
//! travels per unit of path parameter, allow a step of `(d − margin) / L` that cannot hit
//! anything. A path this accepts is therefore collision-free at any resolution.

use rapier2d::math::Pose as RPose;
use rapier2d::parry::bounding_volume::Aabb;
use rapier2d::parry::query;
use rapier2d::prelude::SharedShape;

use super::geometry::{Part, Pose};
use super::gripper::finger_shape;
use super::world::{ObjectId, World};

/// The collision interface the motion planner and the primitives use.
pub trait CollisionChecker {
    /// Whether the gripper (and what it holds) at `q` is free of collisions.
    fn pose_free(&self, q: &Pose) -> bool;
    /// Whether the straight-line motion from `a` to `b` is free of collisions.
    fn path_free(&self, a: &Pose, b: &Pose) -> bool;
}

#[derive(Clone)]
struct Obstacle {
    pose: RPose,
    shape: SharedShape,
    aabb: Aabb,
}

/// A frozen copy of a world's geometry for collision queries.
#[derive(Clone)]
pub struct StaticCopy {
    obstacles: Vec<Obstacle>,
    /// Moving shapes in the gripper frame.
    moving: Vec<(RPose, SharedShape)>,
    /// Largest distance of a moving point from the gripper origin.
    moving_radius: f64,
    /// Clearance a free pose must keep.
    pub margin: f64,
}

/// Clearances above this are reported as this (they only set the step length).
const CLEARANCE_CAP: f64 = 2.0;
/// Smallest path-parameter step before a motion is declared blocked.
const MIN_STEP: f64 = 1e-7;

impl std::fmt::Debug for StaticCopy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StaticCopy")
            .field("obstacles", &self.obstacles.len())
            .field("moving", &self.moving.len())
            .field("margin", &self.margin)
            .finish()
    }
}

impl StaticCopy {
    /// The copy of `world` for moving its gripper: obstacles are the table, walls, faucet and
    /// every object except the held one and those in `ignore`; the moving set is the two
    /// fingers at their current opening plus the held object.
    pub fn of_world(world: &World, ignore: &[ObjectId]) -> Self {
        let held = world.held();
        let mut obstacles = Vec::new();
        for p in &world.env_parts {
            let (shape, local) = p.shape();
            obstacles.push(obstacle(local, shape));
        }
        for (j, o) in world.objects.iter().enumerate() {
            let id = ObjectId(j);
            if ignore.contains(&id) || held.map(|h| h.object) == Some(id) {
                continue;
            }
            let body_pose = *world.phys.bodies[o.body].position();
            for p in &o.parts {
                let (shape, local) = p.shape();
                obstacles.push(obstacle(body_pose * local, shape));
            }
        }
        let offsets = world.finger_offsets();
        let mut moving_parts: Vec<Part> = vec![
            Part::Box {
                center: [-(offsets[0] + super::consts::FINGER_WIDTH / 2.0), 0.0],
                half: [
                    super::consts::FINGER_WIDTH / 2.0,
                    super::consts::FINGER_HEIGHT / 2.0,
                ],
            },
            Part::Box {
                center: [offsets[1] + super::consts::FINGER_WIDTH / 2.0, 0.0],
                half: [
                    super::consts::FINGER_WIDTH / 2.0,
                    super::consts::FINGER_HEIGHT / 2.0,
                ],
            },
        ];
        let mut moving: Vec<(RPose, SharedShape)> = moving_parts
            .iter()
            .map(|p| {
                let (_, local) = p.shape();
                (local, finger_shape())
            })
            .collect();
        if let Some(h) = held {
            let rel = h.relative;
            for p in &world.objects[h.object.0].parts {
                let (shape, local) = p.shape();
                moving.push((rel.to_rapier() * local, shape));
                moving_parts.push(transform_part(p, &rel));
            }
        }
        let moving_radius = moving_parts
            .iter()
            .map(|p| p.max_radius())
            .fold(0.0, f64::max);
        Self {
            obstacles,
            moving,
            moving_radius,
            margin: 0.0,
        }
    }

    /// The same copy with a different required clearance.
    pub fn with_margin(mut self, margin: f64) -> Self {
        self.margin = margin.max(0.0);
        self
    }

    /// Distance between the moving set at `q` and the nearest obstacle (0 when they touch or
    /// overlap), capped at 2.
    pub fn clearance(&self, q: &Pose) -> f64 {
        let base = q.to_rapier();
        let center = [q.x, q.y];
        let mut best = CLEARANCE_CAP;
        for ob in &self.obstacles {
            // Lower bound from the moving set's bounding disc to the obstacle's box.
            let dx = (ob.aabb.mins.x as f64 - center[0])
                .max(center[0] - ob.aabb.maxs.x as f64)
                .max(0.0);
            let dy = (ob.aabb.mins.y as f64 - center[1])
                .max(center[1] - ob.aabb.maxs.y as f64)
                .max(0.0);
            if (dx * dx + dy * dy).sqrt() - self.moving_radius >= best {
                continue;
            }
            for (local, shape) in &self.moving {
                let d = query::distance(
                    &(base * *local),
                    shape.as_ref(),
                    &ob.pose,
                    ob.shape.as_ref(),
                )
                .map(|d| d.distance as f64)
                .unwrap_or(0.0);
                if d < best {
                    best = d;
                    if best <= 0.0 {
                        return 0.0;
                    }
                }
            }
        }
        best
    }
}

impl CollisionChecker for StaticCopy {
    fn pose_free(&self, q: &Pose) -> bool {
        q.is_finite() && self.clearance(q) > self.margin
    }

    fn path_free(&self, a: &Pose, b: &Pose) -> bool {
        if !a.is_finite() || !b.is_finite() {
            return false;
        }
        let travel = ((b.x - a.x).powi(2) + (b.y - a.y).powi(2)).sqrt()
            + self.moving_radius * (b.angle - a.angle).abs();
        if travel == 0.0 {
            return self.pose_free(a);
        }
        let mut t = 0.0;
        loop {
            let q = a.lerp(b, t);
            let d = self.clearance(&q);
            if d <= self.margin {
                return false;
            }
            let dt = (d - self.margin) / travel;
            if dt < MIN_STEP {
                return false;
            }
            if t >= 1.0 {
                return true;
            }
            t = (t + dt).min(1.0);
        }
    }
}

fn obstacle(pose: RPose, shape: SharedShape) -> Obstacle {
    let aabb = shape.compute_aabb(&pose);
    Obstacle { pose, shape, aabb }
}

/// A part moved into another frame by `pose` (as a polygon or disc).
fn transform_part(p: &Part, pose: &Pose) -> Part {
    match p.outline() {
        Ok(vs) => Part::Polygon {
            vertices: vs.iter().map(|v| pose.apply(*v)).collect(),
        },
        Err((c, r)) => Part::Circle {
            center: pose.apply(c),
            radius: r,
        },
    }
}
