//! Collision checking for the PR2 with parry3d (spec §6: "parry queries replacing MoveIt
//! pruning"): self-collision between non-adjacent links and robot-vs-scene.
//!
//! Self-collision pairs follow MoveIt's setup-assistant rule: a pair is never checked when
//! the links are adjacent in the kinematic tree (parent and child, or two links joined through
//! a shapeless link), one link apart (grandparent and grandchild: the PR2's shoulder and wrist
//! joints meet at a point, where the boxes fitted to the meshes overlap for most joint
//! values), or when the pair already touches at the home configuration. Every other pair of links with
//! shapes is tested with parry's exact intersection test. Scene obstacles are primitive shapes
//! at fixed poses; an object held in a gripper moves with the tool frame and is checked
//! against the scene and against every link except those of the holding gripper.

use std::collections::BTreeSet;

use k::nalgebra as na;
use rapier3d::math::{Pose, Rot3, Vec3};
use rapier3d::parry::bounding_volume::{Aabb, BoundingVolume};
use rapier3d::parry::query;
use rapier3d::prelude::SharedShape;

use super::error::K3dError;
use super::model::{Arm, Iso, LinkShape, Pr2};

/// A `k` isometry as a parry pose (f32).
pub fn to_pose(t: &Iso) -> Pose {
    let q = t.rotation.quaternion();
    Pose::from_parts(
        Vec3::new(
            t.translation.x as f32,
            t.translation.y as f32,
            t.translation.z as f32,
        ),
        Rot3::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
    )
}

/// A parry pose as a `k` isometry.
pub fn from_pose(p: &Pose) -> Iso {
    let r = p.rotation;
    Iso::from_parts(
        na::Translation3::new(
            p.translation.x as f64,
            p.translation.y as f64,
            p.translation.z as f64,
        ),
        na::UnitQuaternion::from_quaternion(na::Quaternion::new(
            r.w as f64, r.x as f64, r.y as f64, r.z as f64,
        )),
    )
}

/// The parry shape of a URDF primitive, with the pose correction that maps parry's y-axis
/// cylinders and capsules onto URDF's z-axis ones.
pub fn link_shape(s: &LinkShape) -> (SharedShape, Iso) {
    let z_to_y = Iso::from_parts(
        na::Translation3::identity(),
        na::UnitQuaternion::from_axis_angle(&na::Vector3::x_axis(), std::f64::consts::FRAC_PI_2),
    );
    match *s {
        LinkShape::Box { size } => (
            SharedShape::cuboid(
                (size[0] / 2.0) as f32,
                (size[1] / 2.0) as f32,
                (size[2] / 2.0) as f32,
            ),
            Iso::identity(),
        ),
        LinkShape::Cylinder { radius, length } => (
            SharedShape::cylinder((length / 2.0) as f32, radius as f32),
            z_to_y,
        ),
        LinkShape::Capsule { radius, length } => (
            SharedShape::capsule_y((length / 2.0) as f32, radius as f32),
            z_to_y,
        ),
        LinkShape::Sphere { radius } => (SharedShape::ball(radius as f32), Iso::identity()),
    }
}

/// A fixed obstacle of the scene.
#[derive(Clone)]
pub struct Obstacle {
    /// Name used in messages ("table", "bowl", ...).
    pub name: String,
    /// World pose of the shape.
    pub pose: Pose,
    /// The shape.
    pub shape: SharedShape,
}

impl std::fmt::Debug for Obstacle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Obstacle")
            .field("name", &self.name)
            .finish()
    }
}

impl Obstacle {
    /// A box with half extents `half` centred at `center` (axis-aligned).
    pub fn cuboid(name: &str, center: [f64; 3], half: [f64; 3]) -> Self {
        Self {
            name: name.into(),
            pose: Pose::translation(center[0] as f32, center[1] as f32, center[2] as f32),
            shape: SharedShape::cuboid(half[0] as f32, half[1] as f32, half[2] as f32),
        }
    }
    /// An upright cylinder standing on `base` (its bottom centre).
    pub fn cylinder(name: &str, base: [f64; 3], radius: f64, height: f64) -> Self {
        let rot = Rot3::from_rotation_x(std::f32::consts::FRAC_PI_2);
        Self {
            name: name.into(),
            pose: Pose::from_parts(
                Vec3::new(
                    base[0] as f32,
                    base[1] as f32,
                    (base[2] + height / 2.0) as f32,
                ),
                rot,
            ),
            shape: SharedShape::cylinder((height / 2.0) as f32, radius as f32),
        }
    }
}

/// An object held in a gripper: its shape and its pose in the tool frame.
#[derive(Clone)]
pub struct Attached {
    /// Holding arm.
    pub arm: Arm,
    /// Pose of the shape in the tool frame.
    pub in_tool: Iso,
    /// The shape.
    pub shape: SharedShape,
}

struct LinkCol {
    name: String,
    shapes: Vec<(Iso, SharedShape)>,
}

/// The PR2's collision model plus a scene.
pub struct CollisionModel {
    links: Vec<LinkCol>,
    pairs: Vec<(usize, usize)>,
    /// Obstacles the robot must not touch.
    pub obstacles: Vec<Obstacle>,
    /// Objects held in the grippers.
    pub attached: Vec<Attached>,
    /// Clearance a free configuration keeps from the scene (m).
    pub margin: f64,
}

impl std::fmt::Debug for CollisionModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CollisionModel")
            .field("links", &self.links.len())
            .field("self_pairs", &self.pairs.len())
            .field("obstacles", &self.obstacles.len())
            .finish()
    }
}

/// The first collision found at a configuration.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Contact {
    /// First body.
    pub a: String,
    /// Second body.
    pub b: String,
}

impl CollisionModel {
    /// Builds the model from the PR2's link primitives with an empty scene and computes the
    /// self-collision pairs to check (pairs one or two shaped links apart on the tree and
    /// pairs touching at home excluded).
    pub fn new(pr2: &Pr2) -> Result<Self, K3dError> {
        let links: Vec<LinkCol> = pr2
            .geometry()
            .iter()
            .map(|g| LinkCol {
                name: g.link.clone(),
                shapes: g
                    .shapes
                    .iter()
                    .map(|(o, s)| {
                        let (shape, fix) = link_shape(s);
                        (o * fix, shape)
                    })
                    .collect(),
            })
            .collect();
        // Adjacency through shapeless links: walk up to the nearest ancestor with shapes.
        let has_shapes: BTreeSet<&str> = links
            .iter()
            .filter(|l| !l.shapes.is_empty())
            .map(|l| l.name.as_str())
            .collect();
        let shaped_parent = |name: &str| -> Option<String> {
            let mut cur = pr2.parent_link(name)?;
            loop {
                if has_shapes.contains(cur) {
                    return Some(cur.to_string());
                }
                cur = pr2.parent_link(cur)?;
            }
        };
        // Excluded: a link and its shaped parent and grandparent (on the PR2 the joints two
        // links apart meet at the shoulder and wrist centres, where the boxes fitted to the
        // meshes overlap whatever the joint values).
        let mut adjacent = BTreeSet::new();
        for l in &links {
            let mut up = shaped_parent(&l.name);
            for _ in 0..2 {
                let Some(p) = up else { break };
                adjacent.insert((l.name.clone(), p.clone()));
                adjacent.insert((p.clone(), l.name.clone()));
                up = shaped_parent(&p);
            }
        }
        let mut model = Self {
            links,
            pairs: Vec::new(),
            obstacles: Vec::new(),
            attached: Vec::new(),
            margin: 0.005,
        };
        pr2.set_config(&pr2.home())?;
        let poses = model.world_shapes(pr2);
        let n = model.links.len();
        for i in 0..n {
            for j in i + 1..n {
                if model.links[i].shapes.is_empty() || model.links[j].shapes.is_empty() {
                    continue;
                }
                let (a, b) = (&model.links[i].name, &model.links[j].name);
                if adjacent.contains(&(a.clone(), b.clone())) {
                    continue;
                }
                if shapes_touch(&poses[i], &poses[j], 0.0) {
                    continue;
                }
                model.pairs.push((i, j));
            }
        }
        Ok(model)
    }

    /// Number of link pairs checked for self-collision.
    pub fn self_pairs(&self) -> usize {
        self.pairs.len()
    }

    /// World poses of every link's shapes at the model's current configuration.
    fn world_shapes(&self, pr2: &Pr2) -> Vec<Vec<(Pose, SharedShape)>> {
        self.links
            .iter()
            .map(|l| {
                if l.shapes.is_empty() {
                    return Vec::new();
                }
                let t = pr2.link_pose(&l.name).unwrap_or_else(|_| Iso::identity());
                l.shapes
                    .iter()
                    .map(|(o, s)| (to_pose(&(t * o)), s.clone()))
                    .collect()
            })
            .collect()
    }

    /// The first collision at configuration `q` (self, robot–scene, held object–scene,
    /// held object–robot), or None when `q` is free. Errors on a malformed `q`.
    pub fn check(&self, pr2: &Pr2, q: &[f64]) -> Result<Option<Contact>, K3dError> {
        pr2.set_config(q)?;
        let shapes = self.world_shapes(pr2);
        for &(i, j) in &self.pairs {
            if shapes_touch(&shapes[i], &shapes[j], 0.0) {
                return Ok(Some(Contact {
                    a: self.links[i].name.clone(),
                    b: self.links[j].name.clone(),
                }));
            }
        }
        for (i, s) in shapes.iter().enumerate() {
            for o in &self.obstacles {
                if shapes_touch(s, &[(o.pose, o.shape.clone())], self.margin) {
                    return Ok(Some(Contact {
                        a: self.links[i].name.clone(),
                        b: o.name.clone(),
                    }));
                }
            }
        }
        for a in &self.attached {
            let p = to_pose(&(pr2.tool_pose(a.arm) * a.in_tool));
            let held = [(p, a.shape.clone())];
            for o in &self.obstacles {
                if shapes_touch(&held, &[(o.pose, o.shape.clone())], self.margin) {
                    return Ok(Some(Contact {
                        a: "held object".into(),
                        b: o.name.clone(),
                    }));
                }
            }
            let gripper = format!("{}_gripper", a.arm.prefix());
            let wrist = format!("{}_wrist", a.arm.prefix());
            for (i, s) in shapes.iter().enumerate() {
                let n = &self.links[i].name;
                if n.starts_with(&gripper) || n.starts_with(&wrist) {
                    continue;
                }
                if shapes_touch(s, &held, 0.0) {
                    return Ok(Some(Contact {
                        a: "held object".into(),
                        b: n.clone(),
                    }));
                }
            }
        }
        Ok(None)
    }

    /// Whether `q` is collision-free (a malformed `q` counts as not free).
    pub fn is_free(&self, pr2: &Pr2, q: &[f64]) -> bool {
        matches!(self.check(pr2, q), Ok(None))
    }
}

/// Whether any shape of `a` comes within `margin` of any shape of `b` (AABB pre-test, then
/// parry's exact intersection or distance query).
fn shapes_touch(a: &[(Pose, SharedShape)], b: &[(Pose, SharedShape)], margin: f64) -> bool {
    for (pa, sa) in a {
        let ba: Aabb = sa.compute_aabb(pa).loosened(margin as f32);
        for (pb, sb) in b {
            let bb = sb.compute_aabb(pb);
            if !ba.intersects(&bb) {
                continue;
            }
            let hit = if margin > 0.0 {
                query::distance(pa, sa.as_ref(), pb, sb.as_ref())
                    .map(|d| (d.distance as f64) < margin)
                    .unwrap_or(true)
            } else {
                query::intersection_test(pa, sa.as_ref(), pb, sb.as_ref())
                    .map(|i| i.intersecting)
                    .unwrap_or(true)
            };
            if hit {
                return true;
            }
        }
    }
    false
}
