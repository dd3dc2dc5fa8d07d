//! The Kitchen3D physics world on rapier3d (thesis ch. 3, §3.4.2: a PR2 at a kitchen table,
//! cups, bowls, a spoon, a stirrer, a block and beads as granular material).
//!
//! Frames: world z is up, the robot's base starts at the origin facing +x, the table top is
//! the plane `z = TABLE_HEIGHT` over `TABLE_X × TABLE_Y`. Every object's frame is its bottom
//! centre. Containers (cups, bowls, the spoon's head) are hollow: a bottom disc plus a ring of
//! thin wall boxes, so particles can sit inside and pour out over the rim. The PR2's links are
//! kinematic bodies that follow the configuration set with [`World::set_config`]; a held
//! object becomes kinematic and follows its gripper's tool frame; everything else is
//! dynamic. rapier runs single-threaded with `enhanced-determinism`, so a rollout is
//! bit-for-bit repeatable.

use rapier3d::math::{Pose, Rot3, Vec3};
use rapier3d::prelude::*;

use super::collision::{from_pose, link_shape, to_pose, Attached, CollisionModel, Obstacle};
use super::error::{check_finite, K3dError};
use super::model::{Arm, Iso, Pr2};

/// Height of the table top (m).
pub const TABLE_HEIGHT: f64 = 0.75;
/// x extent of the table top (m).
pub const TABLE_X: (f64, f64) = (0.45, 1.15);
/// y extent of the table top (m).
pub const TABLE_Y: (f64, f64) = (-0.6, 0.6);
/// Thickness of container walls and bottoms (m).
pub const WALL: f64 = 0.004;

/// Physics settings of a Kitchen3D world.
#[derive(Debug, Clone, PartialEq)]
pub struct WorldSettings {
    /// Time step (s).
    pub dt: f64,
    /// Gravity along z (m/s²).
    pub gravity: f64,
    /// Solver iterations per step.
    pub solver_iterations: usize,
    /// Radius of a granular particle (m).
    pub particle_radius: f64,
    /// Density of a particle (kg/m³).
    pub particle_density: f64,
    /// Friction of every contact.
    pub friction: f64,
}

impl Default for WorldSettings {
    fn default() -> Self {
        Self {
            dt: 1.0 / 120.0,
            gravity: -9.81,
            solver_iterations: 4,
            particle_radius: 0.007,
            particle_density: 1000.0,
            friction: 0.4,
        }
    }
}

impl WorldSettings {
    fn validate(&self) -> Result<(), K3dError> {
        check_finite(
            "world settings",
            &[
                self.dt,
                self.gravity,
                self.particle_radius,
                self.particle_density,
                self.friction,
            ],
        )?;
        let checks = [
            ("dt", self.dt, 1e-4, 0.05),
            ("particle radius", self.particle_radius, 1e-3, 0.05),
            ("particle density", self.particle_density, 1.0, 1e5),
            ("friction", self.friction, 0.0, 5.0),
        ];
        for (i, (name, v, lo, hi)) in checks.into_iter().enumerate() {
            if !(lo..=hi).contains(&v) {
                return Err(K3dError::OutOfRange {
                    what: "world settings",
                    index: i,
                    name: name.into(),
                    value: v,
                    lo,
                    hi,
                });
            }
        }
        Ok(())
    }
}

/// What an object is; sizes in metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum ObjectKind {
    /// An open cylinder (inner radius, height).
    Cup {
        /// Outer radius.
        radius: f64,
        /// Height.
        height: f64,
    },
    /// A wide, shallow open cylinder.
    Bowl {
        /// Outer radius.
        radius: f64,
        /// Height.
        height: f64,
    },
    /// A ladle-like spoon: a small open cup (the head) with a vertical handle on its rim.
    Spoon,
    /// A thin vertical rod.
    Stirrer,
    /// A box standing on the table.
    Block {
        /// Half extents.
        half: [f64; 3],
    },
}

/// Spoon head outer radius (m).
pub const SPOON_RADIUS: f64 = 0.035;
/// Spoon head height (m).
pub const SPOON_DEPTH: f64 = 0.018;
/// Spoon handle length above the head's rim (m).
pub const SPOON_HANDLE: f64 = 0.16;
/// Stirrer radius and length (m).
pub const STIRRER: (f64, f64) = (0.005, 0.2);

impl ObjectKind {
    /// Height of the object's top above its base.
    pub fn height(&self) -> f64 {
        match *self {
            ObjectKind::Cup { height, .. } | ObjectKind::Bowl { height, .. } => height,
            ObjectKind::Spoon => SPOON_DEPTH + SPOON_HANDLE,
            ObjectKind::Stirrer => STIRRER.1,
            ObjectKind::Block { half } => 2.0 * half[2],
        }
    }
    /// Radius of the object's footprint.
    pub fn footprint(&self) -> f64 {
        match *self {
            ObjectKind::Cup { radius, .. } | ObjectKind::Bowl { radius, .. } => radius,
            ObjectKind::Spoon => SPOON_RADIUS + 0.005,
            ObjectKind::Stirrer => STIRRER.0,
            ObjectKind::Block { half } => half[0].hypot(half[1]),
        }
    }
    fn check(&self) -> Result<(), K3dError> {
        let (vals, name): (Vec<f64>, &str) = match *self {
            ObjectKind::Cup { radius, height } | ObjectKind::Bowl { radius, height } => {
                (vec![radius, height], "container radius/height")
            }
            ObjectKind::Block { half } => (half.to_vec(), "block half extents"),
            _ => (vec![], ""),
        };
        check_finite("object size", &vals)?;
        for (i, &v) in vals.iter().enumerate() {
            if !(0.005..=0.5).contains(&v) {
                return Err(K3dError::OutOfRange {
                    what: "object size",
                    index: i,
                    name: name.into(),
                    value: v,
                    lo: 0.005,
                    hi: 0.5,
                });
            }
        }
        Ok(())
    }
    /// Collider parts in the object frame (bottom centre, z up) and the container opening if
    /// any: `(inner radius, inner bottom z, rim z)`.
    fn parts(&self) -> (Parts, Option<(f64, f64, f64)>) {
        match *self {
            ObjectKind::Cup { radius, height } | ObjectKind::Bowl { radius, height } => {
                let p = container_parts(radius, height, Pose::IDENTITY);
                (p, Some((radius - WALL, WALL, height)))
            }
            ObjectKind::Spoon => {
                let mut p = container_parts(SPOON_RADIUS, SPOON_DEPTH, Pose::IDENTITY);
                let hl = SPOON_HANDLE / 2.0;
                p.push((
                    Pose::translation(
                        (SPOON_RADIUS - WALL / 2.0) as f32,
                        0.0,
                        (SPOON_DEPTH + hl) as f32,
                    ),
                    SharedShape::cuboid(0.004, 0.004, hl as f32),
                ));
                (p, Some((SPOON_RADIUS - WALL, WALL, SPOON_DEPTH)))
            }
            ObjectKind::Stirrer => (
                vec![(
                    Pose::from_parts(
                        Vec3::new(0.0, 0.0, (STIRRER.1 / 2.0) as f32),
                        Rot3::from_rotation_x(std::f32::consts::FRAC_PI_2),
                    ),
                    SharedShape::cylinder((STIRRER.1 / 2.0) as f32, STIRRER.0 as f32),
                )],
                None,
            ),
            ObjectKind::Block { half } => (
                vec![(
                    Pose::translation(0.0, 0.0, half[2] as f32),
                    SharedShape::cuboid(half[0] as f32, half[1] as f32, half[2] as f32),
                )],
                None,
            ),
        }
    }
}

/// Collider parts with their poses in an object frame.
type Parts = Vec<(Pose, SharedShape)>;

/// Bottom disc plus 20 wall boxes of an open cylinder of outer `radius` and `height`.
fn container_parts(radius: f64, height: f64, at: Pose) -> Vec<(Pose, SharedShape)> {
    let n = 20;
    let mut out = vec![(
        at * Pose::from_parts(
            Vec3::new(0.0, 0.0, (WALL / 2.0) as f32),
            Rot3::from_rotation_x(std::f32::consts::FRAC_PI_2),
        ),
        SharedShape::cylinder((WALL / 2.0) as f32, radius as f32),
    )];
    let half_w = radius * (std::f64::consts::PI / n as f64).tan() + 0.001;
    for k in 0..n {
        let phi = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        let r = radius - WALL / 2.0;
        out.push((
            at * Pose::from_parts(
                Vec3::new(
                    (r * phi.cos()) as f32,
                    (r * phi.sin()) as f32,
                    (height / 2.0) as f32,
                ),
                Rot3::from_rotation_z(phi as f32),
            ),
            SharedShape::cuboid((WALL / 2.0) as f32, half_w as f32, (height / 2.0) as f32),
        ));
    }
    out
}

/// Index of an object in a world.
pub type ObjectId = usize;

/// An object of the world.
#[derive(Debug, Clone)]
pub struct Object {
    /// Name used in messages and pictures.
    pub name: String,
    /// Shape and size.
    pub kind: ObjectKind,
    body: RigidBodyHandle,
    /// The gripper holding it and its pose in the tool frame.
    pub held: Option<(Arm, Iso)>,
}

/// One rendered element: a primitive at a world pose with a colour class.
#[derive(Debug, Clone)]
pub struct DrawItem {
    /// World pose of the shape.
    pub pose: Iso,
    /// The shape.
    pub shape: SharedShape,
    /// What it belongs to.
    pub class: DrawClass,
}

/// Colour classes of [`DrawItem`]s.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DrawClass {
    /// The table.
    Table,
    /// A robot link.
    Robot,
    /// An object (index).
    Object(usize),
    /// A granular particle.
    Particle,
}

/// The Kitchen3D world.
pub struct World {
    phys: PhysicsWorld,
    settings: WorldSettings,
    pr2: Pr2,
    q: Vec<f64>,
    links: Vec<(String, RigidBodyHandle)>,
    objects: Vec<Object>,
    particles: Vec<RigidBodyHandle>,
    steps: u64,
    /// Frames recorded every `record_every` steps (0: none).
    pub record_every: u64,
    /// Recorded frames.
    pub frames: Vec<Vec<DrawItem>>,
}

impl std::fmt::Debug for World {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("World")
            .field("objects", &self.objects.len())
            .field("particles", &self.particles.len())
            .field("steps", &self.steps)
            .finish()
    }
}

impl World {
    /// A kitchen with the table and the PR2 at its home configuration.
    pub fn new(settings: WorldSettings) -> Result<Self, K3dError> {
        Self::with_robot(Pr2::new()?, settings)
    }

    /// A kitchen with the given robot model.
    pub fn with_robot(pr2: Pr2, settings: WorldSettings) -> Result<Self, K3dError> {
        settings.validate()?;
        let mut phys = PhysicsWorld::new();
        phys.gravity = Vec3::new(0.0, 0.0, settings.gravity as f32);
        phys.integration_parameters.dt = settings.dt as f32;
        phys.integration_parameters.num_solver_iterations = settings.solver_iterations;
        let env = phys.insert_body(RigidBodyBuilder::fixed());
        let (tx, ty) = (TABLE_X, TABLE_Y);
        phys.insert_collider(
            ColliderBuilder::cuboid(
                ((tx.1 - tx.0) / 2.0) as f32,
                ((ty.1 - ty.0) / 2.0) as f32,
                0.02,
            )
            .translation(Vec3::new(
                ((tx.0 + tx.1) / 2.0) as f32,
                ((ty.0 + ty.1) / 2.0) as f32,
                (TABLE_HEIGHT - 0.02) as f32,
            ))
            .friction(settings.friction as f32),
            Some(env),
        );
        // The floor catches what falls off the table.
        phys.insert_collider(
            ColliderBuilder::cuboid(5.0, 5.0, 0.05).translation(Vec3::new(0.0, 0.0, -0.05)),
            Some(env),
        );
        let q = pr2.home();
        pr2.set_config(&q)?;
        let mut links = Vec::new();
        for g in pr2.geometry() {
            if g.shapes.is_empty() {
                continue;
            }
            let t = pr2.link_pose(&g.link)?;
            let body =
                phys.insert_body(RigidBodyBuilder::kinematic_position_based().pose(to_pose(&t)));
            for (o, s) in &g.shapes {
                let (shape, fix) = link_shape(s);
                phys.insert_collider(
                    ColliderBuilder::new(shape)
                        .position(to_pose(&(o * fix)))
                        .friction(settings.friction as f32),
                    Some(body),
                );
            }
            links.push((g.link.clone(), body));
        }
        Ok(Self {
            phys,
            settings,
            pr2,
            q,
            links,
            objects: Vec::new(),
            particles: Vec::new(),
            steps: 0,
            record_every: 0,
            frames: Vec::new(),
        })
    }

    /// The robot model.
    pub fn pr2(&self) -> &Pr2 {
        &self.pr2
    }

    /// The settings.
    pub fn settings(&self) -> &WorldSettings {
        &self.settings
    }

    /// Physics steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// The objects.
    pub fn objects(&self) -> &[Object] {
        &self.objects
    }

    /// The robot's current configuration.
    pub fn config(&self) -> &[f64] {
        &self.q
    }

    /// Adds an object with its base at `(x, y)` on the table, rotated `yaw` about z.
    /// Errors when the footprint leaves the table or the size is out of range.
    pub fn add_object(
        &mut self,
        name: &str,
        kind: ObjectKind,
        x: f64,
        y: f64,
        yaw: f64,
    ) -> Result<ObjectId, K3dError> {
        check_finite("object pose", &[x, y, yaw])?;
        kind.check()?;
        let r = kind.footprint();
        if x - r < TABLE_X.0 || x + r > TABLE_X.1 || y - r < TABLE_Y.0 || y + r > TABLE_Y.1 {
            return Err(K3dError::OutsideWorkspace {
                what: name.into(),
                x,
                y,
            });
        }
        let pose = Pose::from_parts(
            Vec3::new(x as f32, y as f32, TABLE_HEIGHT as f32),
            Rot3::from_rotation_z(yaw as f32),
        );
        let body = self.phys.insert_body(
            RigidBodyBuilder::dynamic()
                .pose(pose)
                .ccd_enabled(false)
                .angular_damping(0.5),
        );
        self.push_object(name, kind, body, None);
        Ok(self.objects.len() - 1)
    }

    /// Gives `body` the collision parts of `kind` (density 600 kg/m³, the scene's friction)
    /// and records the object.
    fn push_object(
        &mut self,
        name: &str,
        kind: ObjectKind,
        body: RigidBodyHandle,
        held: Option<(Arm, Iso)>,
    ) {
        let (parts, _) = kind.parts();
        for (p, s) in parts {
            self.phys.insert_collider(
                ColliderBuilder::new(s)
                    .position(p)
                    .density(600.0)
                    .friction(self.settings.friction as f32),
                Some(body),
            );
        }
        self.objects.push(Object {
            name: name.into(),
            kind,
            body,
            held,
        });
    }

    /// Moves the robot to `q` and creates an object already held by `arm` at `in_tool` (its
    /// frame in the tool frame), the fingers closed on its outer width.
    pub fn add_object_held(
        &mut self,
        name: &str,
        kind: ObjectKind,
        arm: Arm,
        in_tool: Iso,
        q: &[f64],
    ) -> Result<ObjectId, K3dError> {
        kind.check()?;
        self.teleport(q)?;
        let pose = to_pose(&(self.pr2.tool_pose(arm) * in_tool));
        let body = self
            .phys
            .insert_body(RigidBodyBuilder::kinematic_position_based().pose(pose));
        self.push_object(name, kind, body, Some((arm, in_tool)));
        let id = self.objects.len() - 1;
        let width = match kind {
            ObjectKind::Cup { radius, .. } | ObjectKind::Bowl { radius, .. } => 2.0 * radius,
            ObjectKind::Block { half } => 2.0 * half[1],
            _ => 0.008,
        };
        let mut q2 = q.to_vec();
        for f in arm.finger_joints() {
            let i = self.pr2.joint_index(&f)?;
            q2[i] = self.pr2.joints()[i].clamp(width / 2.0);
        }
        self.teleport(&q2)?;
        Ok(id)
    }

    fn object(&self, id: ObjectId) -> Result<&Object, K3dError> {
        self.objects.get(id).ok_or(K3dError::UnknownName {
            kind: "object",
            name: format!("#{id}"),
        })
    }

    /// World pose of an object's frame (bottom centre).
    pub fn object_pose(&self, id: ObjectId) -> Result<Iso, K3dError> {
        let o = self.object(id)?;
        Ok(from_pose(self.phys.bodies[o.body].position()))
    }

    /// Fills a container with particles on a square grid (spacing 2.1 radii) up to
    /// `fill × height` inside its inner cylinder. Returns how many were added.
    pub fn fill(&mut self, id: ObjectId, fill: f64) -> Result<usize, K3dError> {
        check_finite("fill level", &[fill])?;
        if !(0.0..=1.0).contains(&fill) {
            return Err(K3dError::OutOfRange {
                what: "fill level",
                index: 0,
                name: "fill".into(),
                value: fill,
                lo: 0.0,
                hi: 1.0,
            });
        }
        let o = self.object(id)?;
        let (_, open) = o.kind.parts();
        let (r_in, z0, h) = open.ok_or_else(|| K3dError::UnknownName {
            kind: "container",
            name: o.name.clone(),
        })?;
        let pose = from_pose(self.phys.bodies[o.body].position());
        let pr = self.settings.particle_radius;
        let sp = 2.1 * pr;
        let mut pts = Vec::new();
        let mut z = z0 + pr * 1.05;
        let zmax = z0 + fill * (h - z0);
        let mut layer = 0;
        while z <= zmax {
            let off = if layer % 2 == 1 { sp / 2.0 } else { 0.0 };
            let n = ((r_in - pr) / sp).floor() as i64 + 1;
            for i in -n..=n {
                for j in -n..=n {
                    let (x, y) = (i as f64 * sp + off, j as f64 * sp + off);
                    if x.hypot(y) <= r_in - pr * 1.1 {
                        pts.push(pose * k::nalgebra::Point3::new(x, y, z));
                    }
                }
            }
            z += sp;
            layer += 1;
        }
        for p in &pts {
            let b = self.phys.insert_body(
                RigidBodyBuilder::dynamic()
                    .translation(Vec3::new(p.x as f32, p.y as f32, p.z as f32))
                    .linear_damping(0.1),
            );
            self.phys.insert_collider(
                ColliderBuilder::ball(pr as f32)
                    .density(self.settings.particle_density as f32)
                    .friction(self.settings.friction as f32)
                    .restitution(0.0),
                Some(b),
            );
            self.particles.push(b);
        }
        Ok(pts.len())
    }

    /// Number of particles.
    pub fn n_particles(&self) -> usize {
        self.particles.len()
    }

    /// Particle centres.
    pub fn particle_positions(&self) -> Vec<[f64; 3]> {
        self.particles
            .iter()
            .map(|&b| {
                let t = self.phys.bodies[b].translation();
                [t.x as f64, t.y as f64, t.z as f64]
            })
            .collect()
    }

    /// Largest particle speed (m/s).
    pub fn max_particle_speed(&self) -> f64 {
        self.particles
            .iter()
            .map(|&b| self.phys.bodies[b].linvel().length() as f64)
            .fold(0.0, f64::max)
    }

    /// How many particles lie inside a container's inner cylinder (in its current frame).
    pub fn count_inside(&self, id: ObjectId) -> Result<usize, K3dError> {
        let o = self.object(id)?;
        let (_, open) = o.kind.parts();
        let (r_in, z0, h) = open.ok_or_else(|| K3dError::UnknownName {
            kind: "container",
            name: o.name.clone(),
        })?;
        let inv = from_pose(self.phys.bodies[o.body].position()).inverse();
        Ok(self
            .particle_positions()
            .iter()
            .filter(|p| {
                let l = inv * k::nalgebra::Point3::new(p[0], p[1], p[2]);
                l.x.hypot(l.y) < r_in
                    && l.z > z0 - 1e-3
                    && l.z < h + 0.5 * self.settings.particle_radius
            })
            .count())
    }

    /// Sets the robot's configuration: its links move there during the next step.
    pub fn set_config(&mut self, q: &[f64]) -> Result<(), K3dError> {
        self.pr2.set_config(q)?;
        self.q = q.to_vec();
        for (name, body) in &self.links {
            let t = self.pr2.link_pose(name)?;
            self.phys.bodies[*body].set_next_kinematic_position(to_pose(&t));
        }
        for o in &self.objects {
            if let Some((arm, off)) = o.held {
                let t = self.pr2.tool_pose(arm) * off;
                self.phys.bodies[o.body].set_next_kinematic_position(to_pose(&t));
            }
        }
        Ok(())
    }

    /// Teleports the robot (and what it holds) to `q` without sweeping through the scene.
    pub fn teleport(&mut self, q: &[f64]) -> Result<(), K3dError> {
        self.set_config(q)?;
        for (name, body) in &self.links {
            let t = self.pr2.link_pose(name)?;
            self.phys.bodies[*body].set_position(to_pose(&t), true);
        }
        for o in &self.objects {
            if let Some((arm, off)) = o.held {
                let t = self.pr2.tool_pose(arm) * off;
                self.phys.bodies[o.body].set_position(to_pose(&t), true);
            }
        }
        Ok(())
    }

    /// Attaches an object to a gripper with the given pose in the tool frame, closing the
    /// fingers to `opening` (m between the pads). The object becomes kinematic.
    pub fn grasp(
        &mut self,
        id: ObjectId,
        arm: Arm,
        in_tool: Iso,
        opening: f64,
    ) -> Result<(), K3dError> {
        self.object(id)?;
        let mut q = self.q.clone();
        for f in arm.finger_joints() {
            let i = self.pr2.joint_index(&f)?;
            q[i] = self.pr2.joints()[i].clamp(opening / 2.0);
        }
        self.objects[id].held = Some((arm, in_tool));
        let b = self.objects[id].body;
        self.phys.bodies[b].set_body_type(RigidBodyType::KinematicPositionBased, true);
        self.teleport(&q)
    }

    /// Releases a held object: it becomes dynamic again (at rest) and the fingers open.
    pub fn release(&mut self, id: ObjectId) -> Result<(), K3dError> {
        let o = self.object(id)?;
        let Some((arm, _)) = o.held else {
            return Ok(());
        };
        let b = o.body;
        self.objects[id].held = None;
        let body = &mut self.phys.bodies[b];
        body.set_body_type(RigidBodyType::Dynamic, true);
        body.set_linvel(Vec3::ZERO, true);
        body.set_angvel(Vec3::ZERO, true);
        let mut q = self.q.clone();
        for f in arm.finger_joints() {
            let i = self.pr2.joint_index(&f)?;
            q[i] = self.pr2.joints()[i].upper;
        }
        self.set_config(&q)
    }

    /// The object held by `arm`, if any.
    pub fn held_by(&self, arm: Arm) -> Option<ObjectId> {
        self.objects
            .iter()
            .position(|o| o.held.map(|(a, _)| a) == Some(arm))
    }

    /// One physics step; errors when a body's state became non-finite.
    pub fn step(&mut self) -> Result<(), K3dError> {
        self.phys.step();
        self.steps += 1;
        for o in &self.objects {
            let t = self.phys.bodies[o.body].translation();
            if !(t.x.is_finite() && t.y.is_finite() && t.z.is_finite()) {
                return Err(K3dError::Physics(format!("{} left the world", o.name)));
            }
        }
        if self.record_every > 0 && self.steps % self.record_every == 0 {
            let f = self.draw_items();
            self.frames.push(f);
        }
        Ok(())
    }

    /// Steps `n` times.
    pub fn run(&mut self, n: usize) -> Result<(), K3dError> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Moves the robot along a joint-space path at most `speed` (rad/s or m/s per joint),
    /// stepping the physics; the held objects follow.
    pub fn follow(&mut self, path: &[Vec<f64>], speed: f64) -> Result<(), K3dError> {
        let dt = self.settings.dt;
        for w in path.windows(2) {
            let d = w[0]
                .iter()
                .zip(&w[1])
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            let n = ((d / (speed * dt)).ceil() as usize).max(1);
            for s in 1..=n {
                let t = s as f64 / n as f64;
                let q: Vec<f64> = w[0]
                    .iter()
                    .zip(&w[1])
                    .map(|(a, b)| a + t * (b - a))
                    .collect();
                self.set_config(&q)?;
                self.step()?;
            }
        }
        Ok(())
    }

    /// A collision model of the robot against the table and every object not held
    /// (containers as solid cylinders, i.e. their hulls), with the held objects attached.
    pub fn collision_model(&self) -> Result<CollisionModel, K3dError> {
        let mut m = CollisionModel::new(&self.pr2)?;
        self.pr2.set_config(&self.q)?;
        let (tx, ty) = (TABLE_X, TABLE_Y);
        m.obstacles.push(Obstacle::cuboid(
            "table",
            [
                (tx.0 + tx.1) / 2.0,
                (ty.0 + ty.1) / 2.0,
                TABLE_HEIGHT - 0.02,
            ],
            [(tx.1 - tx.0) / 2.0, (ty.1 - ty.0) / 2.0, 0.02],
        ));
        for o in &self.objects {
            let pose = *self.phys.bodies[o.body].position();
            match o.held {
                Some((arm, in_tool)) => {
                    for (p, s) in hull_parts(&o.kind) {
                        m.attached.push(Attached {
                            arm,
                            in_tool: in_tool * from_pose(&p),
                            shape: s,
                        });
                    }
                }
                None => {
                    for (p, s) in hull_parts(&o.kind) {
                        m.obstacles.push(Obstacle {
                            name: o.name.clone(),
                            pose: pose * p,
                            shape: s,
                        });
                    }
                }
            }
        }
        Ok(m)
    }

    /// Everything to draw at the current state.
    pub fn draw_items(&self) -> Vec<DrawItem> {
        let mut out = Vec::new();
        for (h, c) in self.phys.colliders.iter() {
            let _ = h;
            let class = match c.parent() {
                None => continue,
                Some(b) => {
                    if self.particles.contains(&b) {
                        DrawClass::Particle
                    } else if let Some(i) = self.objects.iter().position(|o| o.body == b) {
                        DrawClass::Object(i)
                    } else if self.links.iter().any(|(_, lb)| *lb == b) {
                        DrawClass::Robot
                    } else {
                        DrawClass::Table
                    }
                }
            };
            // Skip the floor.
            if class == DrawClass::Table && c.position().translation.z < 0.0 {
                continue;
            }
            out.push(DrawItem {
                pose: from_pose(c.position()),
                shape: c.shared_shape().clone(),
                class,
            });
        }
        out
    }
}

/// Convex hull parts for collision checking: containers as solid cylinders, the spoon as its
/// head cylinder plus handle box.
fn hull_parts(kind: &ObjectKind) -> Vec<(Pose, SharedShape)> {
    let cyl = |r: f64, h: f64| {
        (
            Pose::from_parts(
                Vec3::new(0.0, 0.0, (h / 2.0) as f32),
                Rot3::from_rotation_x(std::f32::consts::FRAC_PI_2),
            ),
            SharedShape::cylinder((h / 2.0) as f32, r as f32),
        )
    };
    match *kind {
        ObjectKind::Cup { radius, height } | ObjectKind::Bowl { radius, height } => {
            vec![cyl(radius, height)]
        }
        ObjectKind::Spoon => {
            let (parts, _) = kind.parts();
            let mut v = vec![cyl(SPOON_RADIUS, SPOON_DEPTH)];
            v.extend(parts.into_iter().last());
            v
        }
        _ => kind.parts().0,
    }
}
