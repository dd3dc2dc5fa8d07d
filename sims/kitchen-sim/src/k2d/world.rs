//! The Kitchen2D world on rapier2d (thesis §3.4.1, spec §4.1): a table, walls around the
//! 64 × 48 scene, the kitchen objects, liquid particles, the faucet and the gripper.
//!
//! Rapier runs single-threaded with fixed `dt`, so a world built and driven the same way
//! gives the same state bit for bit. Everything random (the faucet's spawn jitter, the motion
//! planner) draws from the world's own seeded ChaCha8 stream.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rapier2d::parry::query;
use rapier2d::prelude::*;

use super::consts::*;
use super::error::{finite, positive, K2dError};
use super::geometry::{Part, Pose};
use super::gripper::Gripper;
use super::objects::{FaucetSpec, ObjectKind};

/// Index of an object in its world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ObjectId(pub usize);

/// The four liquids of the coffee task (they differ only in colour and meaning).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Liquid {
    /// Water (the default of the learning tasks).
    Water,
    /// Coffee (from the faucet in the coffee task).
    Coffee,
    /// Cream.
    Cream,
    /// Sugar.
    Sugar,
}

/// Simulation settings; the defaults are the spec's constants (§4.1).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldSettings {
    /// Gravity along y.
    pub gravity: f64,
    /// Time step.
    pub dt: f64,
    /// Rapier solver iterations (substeps), the counterpart of Box2D's velocity iterations.
    pub solver_iterations: usize,
    /// Rapier stabilisation iterations per substep (Box2D's position iterations have no exact
    /// counterpart; rapier's default of 1 is kept).
    pub stabilization_iterations: usize,
}

impl Default for WorldSettings {
    fn default() -> Self {
        Self {
            gravity: GRAVITY_Y,
            dt: DT,
            solver_iterations: VELOCITY_ITERATIONS,
            stabilization_iterations: 1,
        }
    }
}

impl WorldSettings {
    /// Checks finiteness and positivity.
    pub fn validate(&self) -> Result<(), K2dError> {
        finite("gravity", self.gravity)?;
        positive("dt", self.dt)?;
        if self.solver_iterations == 0 {
            return Err(K2dError::InvalidParameter {
                what: "solver iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        Ok(())
    }
}

/// One kitchen object.
#[derive(Debug, Clone)]
pub struct Object {
    /// Unique name in the scene ("mug", "spoon", ...).
    pub name: String,
    /// What it is.
    pub kind: ObjectKind,
    /// Its convex parts in the object frame.
    pub parts: Vec<Part>,
    pub(crate) body: RigidBodyHandle,
}

/// One liquid particle.
#[derive(Debug, Clone, Copy)]
pub struct Particle {
    /// Which liquid.
    pub liquid: Liquid,
    pub(crate) body: RigidBodyHandle,
}

/// The faucet and its spawn state.
#[derive(Debug, Clone)]
pub struct Faucet {
    /// Geometry and flow.
    pub spec: FaucetSpec,
    /// What it releases.
    pub liquid: Liquid,
    /// Whether it releases at all.
    pub enabled: bool,
    calls: u64,
}

/// The dynamic state at one instant, for pictures.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshot {
    /// Physics steps done.
    pub step: u64,
    /// Object poses, in object order.
    pub objects: Vec<Pose>,
    /// Gripper pose.
    pub gripper: Pose,
    /// Finger distances from the gripper centre to each finger's inner face (left, right).
    pub finger_offsets: [f64; 2],
    /// Particle positions, in particle order.
    pub particles: Vec<[f32; 2]>,
}

/// The Kitchen2D world.
pub struct World {
    pub(crate) phys: PhysicsWorld,
    settings: WorldSettings,
    pub(crate) objects: Vec<Object>,
    pub(crate) particles: Vec<Particle>,
    pub(crate) gripper: Gripper,
    pub(crate) faucet: Option<Faucet>,
    /// Static geometry in world coordinates: table, walls and faucet parts.
    pub(crate) env_parts: Vec<Part>,
    pub(crate) rng: ChaCha8Rng,
    steps: u64,
    record_every: u64,
    frames: Vec<Snapshot>,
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

/// Combine rule for all Kitchen2D colliders: Box2D mixes friction as `sqrt(f1·f2)`.
pub(crate) const COMBINE: CoefficientCombineRule = CoefficientCombineRule::GeometricMean;

pub(crate) fn collider_for(part: &Part, density: f64, friction: f64) -> ColliderBuilder {
    let (shape, pose) = part.shape();
    ColliderBuilder::new(shape)
        .position(pose)
        .density(density as f32)
        .friction(friction as f32)
        .friction_combine_rule(COMBINE)
        .restitution(0.0)
}

impl World {
    /// An empty kitchen: the table top at y = 0 across the whole width, walls, floor and
    /// ceiling around `[−32, 32] × [−20, 28]`, and the open gripper parked at `(0, 20)`.
    pub fn new(settings: WorldSettings, seed: u64) -> Result<Self, K2dError> {
        settings.validate()?;
        let mut phys = PhysicsWorld::new();
        phys.gravity = Vector::new(0.0, settings.gravity as f32);
        phys.integration_parameters.dt = settings.dt as f32;
        phys.integration_parameters.num_solver_iterations = settings.solver_iterations;
        phys.integration_parameters
            .num_internal_stabilization_iterations = settings.stabilization_iterations;

        let (x0, x1) = WORLD_X;
        let (y0, y1) = WORLD_Y;
        let w = 1.0;
        let env_parts = vec![
            Part::Box {
                center: [0.0, -TABLE_THICKNESS / 2.0],
                half: [(x1 - x0) / 2.0, TABLE_THICKNESS / 2.0],
            },
            Part::Box {
                center: [0.0, y0 - w / 2.0],
                half: [(x1 - x0) / 2.0 + w, w / 2.0],
            },
            Part::Box {
                center: [0.0, y1 + w / 2.0],
                half: [(x1 - x0) / 2.0 + w, w / 2.0],
            },
            Part::Box {
                center: [x0 - w / 2.0, (y0 + y1) / 2.0],
                half: [w / 2.0, (y1 - y0) / 2.0],
            },
            Part::Box {
                center: [x1 + w / 2.0, (y0 + y1) / 2.0],
                half: [w / 2.0, (y1 - y0) / 2.0],
            },
        ];
        let env = phys.insert_body(RigidBodyBuilder::fixed());
        for p in &env_parts {
            phys.insert_collider(collider_for(p, 1.0, TABLE_FRICTION), Some(env));
        }
        let gripper = Gripper::new(&mut phys, Pose::new(0.0, 20.0, 0.0));
        Ok(Self {
            phys,
            settings,
            objects: Vec::new(),
            particles: Vec::new(),
            gripper,
            faucet: None,
            env_parts,
            rng: ChaCha8Rng::seed_from_u64(seed),
            steps: 0,
            record_every: 0,
            frames: Vec::new(),
        })
    }

    /// The settings the world was built with.
    pub fn settings(&self) -> &WorldSettings {
        &self.settings
    }

    /// Physics steps done so far.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Simulated time so far.
    pub fn time(&self) -> f64 {
        self.steps as f64 * self.settings.dt
    }

    /// Adds an object standing at `pose` (reference point = bottom centre).
    pub fn add_object(
        &mut self,
        name: &str,
        kind: ObjectKind,
        pose: Pose,
    ) -> Result<ObjectId, K2dError> {
        kind.validate()?;
        if !pose.is_finite() {
            return Err(K2dError::InvalidParameter {
                what: "object pose",
                value: if pose.x.is_finite() { pose.y } else { pose.x },
                reason: "must be finite",
            });
        }
        if self.objects.iter().any(|o| o.name == name) {
            return Err(K2dError::DuplicateObject(name.to_string()));
        }
        let (density, friction) = kind.material();
        let parts = kind.parts();
        let body = self
            .phys
            .insert_body(RigidBodyBuilder::dynamic().pose(pose.to_rapier()));
        for p in &parts {
            self.phys
                .insert_collider(collider_for(p, density, friction), Some(body));
        }
        self.objects.push(Object {
            name: name.to_string(),
            kind,
            parts,
            body,
        });
        Ok(ObjectId(self.objects.len() - 1))
    }

    /// Adds the faucet (static) releasing `liquid`.
    pub fn add_faucet(&mut self, spec: FaucetSpec, liquid: Liquid) -> Result<(), K2dError> {
        spec.validate()?;
        let body = self.phys.insert_body(RigidBodyBuilder::fixed());
        for p in spec.parts() {
            self.phys
                .insert_collider(collider_for(&p, 1.0, TABLE_FRICTION), Some(body));
            self.env_parts.push(p);
        }
        self.faucet = Some(Faucet {
            spec,
            liquid,
            enabled: true,
            calls: 0,
        });
        Ok(())
    }

    /// Adds static geometry (world coordinates), e.g. the holders of spoon and stirrer.
    pub fn add_static(&mut self, parts: Vec<Part>) {
        let body = self.phys.insert_body(RigidBodyBuilder::fixed());
        for p in parts {
            self.phys
                .insert_collider(collider_for(&p, 1.0, TABLE_FRICTION), Some(body));
            self.env_parts.push(p);
        }
    }

    /// The faucet, if the scene has one.
    pub fn faucet(&self) -> Option<&Faucet> {
        self.faucet.as_ref()
    }

    /// Turns the faucet's release on or off (it still needs something below it to flow).
    pub fn set_faucet_enabled(&mut self, enabled: bool) {
        if let Some(f) = self.faucet.as_mut() {
            f.enabled = enabled;
        }
    }

    /// All objects, in id order.
    pub fn objects(&self) -> &[Object] {
        &self.objects
    }

    /// The object with this id.
    pub fn object(&self, id: ObjectId) -> Result<&Object, K2dError> {
        self.objects
            .get(id.0)
            .ok_or(K2dError::UnknownObjectId(id.0))
    }

    /// The id of the object named `name`.
    pub fn find(&self, name: &str) -> Result<ObjectId, K2dError> {
        self.objects
            .iter()
            .position(|o| o.name == name)
            .map(ObjectId)
            .ok_or_else(|| K2dError::UnknownObject {
                name: name.to_string(),
                known: self
                    .objects
                    .iter()
                    .map(|o| o.name.as_str())
                    .collect::<Vec<_>>()
                    .join(", "),
            })
    }

    /// Current pose of an object's reference point.
    pub fn object_pose(&self, id: ObjectId) -> Result<Pose, K2dError> {
        let o = self.object(id)?;
        Ok(Pose::from_rapier(self.phys.bodies[o.body].position()))
    }

    /// Linear velocity of an object.
    pub fn object_velocity(&self, id: ObjectId) -> Result<[f64; 2], K2dError> {
        let o = self.object(id)?;
        let v = self.phys.bodies[o.body].linvel();
        Ok([v.x as f64, v.y as f64])
    }

    /// Teleports an object (velocity set to zero). Not for the held object: move the gripper.
    pub fn set_object_pose(&mut self, id: ObjectId, pose: Pose) -> Result<(), K2dError> {
        if !pose.is_finite() {
            return Err(K2dError::InvalidParameter {
                what: "object pose",
                value: f64::NAN,
                reason: "must be finite",
            });
        }
        let body = self.object(id)?.body;
        let b = &mut self.phys.bodies[body];
        b.set_position(pose.to_rapier(), true);
        b.set_linvel(Vector::ZERO, true);
        b.set_angvel(0.0, true);
        Ok(())
    }

    /// Mass of an object's body (without what it contains).
    pub fn object_mass(&self, id: ObjectId) -> Result<f64, K2dError> {
        Ok(self.phys.bodies[self.object(id)?.body].mass() as f64)
    }

    /// The particles, in creation order.
    pub fn particles(&self) -> &[Particle] {
        &self.particles
    }

    /// Position of particle `i`.
    pub fn particle_position(&self, i: usize) -> [f64; 2] {
        let t = self.phys.bodies[self.particles[i].body].translation();
        [t.x as f64, t.y as f64]
    }

    /// Velocity of particle `i`.
    pub fn particle_velocity(&self, i: usize) -> [f64; 2] {
        let v = self.phys.bodies[self.particles[i].body].linvel();
        [v.x as f64, v.y as f64]
    }

    /// Adds one particle at `pos`.
    pub fn add_particle(&mut self, pos: [f64; 2], liquid: Liquid) -> Result<usize, K2dError> {
        finite("particle x", pos[0])?;
        finite("particle y", pos[1])?;
        let body = self.phys.insert_body(
            RigidBodyBuilder::dynamic().translation(Vector::new(pos[0] as f32, pos[1] as f32)),
        );
        let c = ColliderBuilder::ball(PARTICLE_RADIUS as f32)
            .density(PARTICLE_DENSITY as f32)
            .friction(PARTICLE_FRICTION as f32)
            .friction_combine_rule(COMBINE)
            .restitution(0.0);
        self.phys.insert_collider(c, Some(body));
        self.particles.push(Particle { liquid, body });
        Ok(self.particles.len() - 1)
    }

    /// Fills an upright cup with `n` particles on a grid from the bottom up (the reference
    /// code's `gen_liquid_in_cup`): rows of `⌊inner width / 2r⌋` particles, each row's
    /// particles stepping up by `2r / per_row` so the lattice is staggered. Grid cells that
    /// overlap another body (a spoon standing in the cup, particles already there) are skipped.
    /// Fails without changing the world if `n` particles do not fit below the rim.
    pub fn fill_cup(&mut self, cup: ObjectId, n: usize, liquid: Liquid) -> Result<(), K2dError> {
        let obj = self.object(cup)?;
        let ObjectKind::Cup(spec) = obj.kind else {
            return Err(K2dError::WrongKind {
                name: obj.name.clone(),
                actual: obj.kind.label(),
                expected: "a cup",
            });
        };
        let pose = self.object_pose(cup)?;
        if pose.angle.abs() > 0.1 {
            return Err(K2dError::InvalidParameter {
                what: "cup angle for filling",
                value: pose.angle,
                reason: "the cup must stand upright (|angle| ≤ 0.1)",
            });
        }
        let r = PARTICLE_RADIUS;
        let (per_row, _) = spec.particle_grid();
        let top = spec.height - r;
        let blockers = self.blocking_shapes(cup);
        let existing: Vec<[f64; 2]> = (0..self.particles.len())
            .map(|i| self.particle_position(i))
            .collect();
        let ball = SharedShape::ball(r as f32);
        let mut placed: Vec<[f64; 2]> = Vec::with_capacity(n);
        let mut i = 0usize;
        while placed.len() < n {
            let k = i % per_row;
            let local = [
                -spec.width / 2.0 + spec.wall + r * (2.0 * k as f64 + 1.0),
                spec.wall + r + 2.0 * r * (i as f64 / per_row as f64),
            ];
            i += 1;
            if local[1] > top {
                return Err(K2dError::CupTooSmall {
                    name: self.objects[cup.0].name.clone(),
                    requested: n,
                    capacity: placed.len(),
                });
            }
            let p = pose.apply(local);
            let p_iso = Pose::new(p[0], p[1], 0.0).to_rapier();
            let hits_body = blockers.iter().any(|(iso, shape)| {
                query::intersection_test(&p_iso, ball.as_ref(), iso, shape.as_ref())
                    .map(|r| r.intersecting)
                    .unwrap_or(false)
            });
            let hits_particle = existing
                .iter()
                .any(|q| (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2) < 4.0 * r * r);
            if !hits_body && !hits_particle {
                placed.push(p);
            }
        }
        for p in placed {
            self.add_particle(p, liquid)?;
        }
        Ok(())
    }

    /// World-frame shapes of every object except `except`, and of the gripper's fingers.
    fn blocking_shapes(&self, except: ObjectId) -> Vec<(rapier2d::math::Pose, SharedShape)> {
        let mut out = Vec::new();
        for (j, o) in self.objects.iter().enumerate() {
            if j == except.0 {
                continue;
            }
            let body_pose = *self.phys.bodies[o.body].position();
            for p in &o.parts {
                let (shape, local) = p.shape();
                out.push((body_pose * local, shape));
            }
        }
        for (pose, shape) in self.gripper.finger_shapes() {
            out.push((pose, shape));
        }
        out
    }

    /// Indices of the particles inside a cup's outer rectangle (any pose).
    pub fn particles_in_cup(&self, cup: ObjectId) -> Result<Vec<usize>, K2dError> {
        let obj = self.object(cup)?;
        let ObjectKind::Cup(spec) = obj.kind else {
            return Err(K2dError::WrongKind {
                name: obj.name.clone(),
                actual: obj.kind.label(),
                expected: "a cup",
            });
        };
        let pose = self.object_pose(cup)?;
        Ok((0..self.particles.len())
            .filter(|&i| spec.contains_local(pose.apply_inverse(self.particle_position(i))))
            .collect())
    }

    /// Indices of the particles inside the spoon's bowl.
    pub fn particles_in_spoon(&self, spoon: ObjectId) -> Result<Vec<usize>, K2dError> {
        let obj = self.object(spoon)?;
        let ObjectKind::Spoon(spec) = obj.kind else {
            return Err(K2dError::WrongKind {
                name: obj.name.clone(),
                actual: obj.kind.label(),
                expected: "a spoon",
            });
        };
        let pose = self.object_pose(spoon)?;
        Ok((0..self.particles.len())
            .filter(|&i| spec.in_bowl_local(pose.apply_inverse(self.particle_position(i))))
            .collect())
    }

    /// Starts recording a [`Snapshot`] every `every` steps (0 stops), beginning now.
    pub fn record_every(&mut self, every: u64) {
        self.record_every = every;
        if every > 0 {
            let s = self.snapshot();
            self.frames.push(s);
        }
    }

    /// Takes the recorded snapshots out of the world.
    pub fn take_frames(&mut self) -> Vec<Snapshot> {
        std::mem::take(&mut self.frames)
    }

    /// Adds the current state to the recording (e.g. the final frame).
    pub fn record_now(&mut self) {
        let s = self.snapshot();
        self.frames.push(s);
    }

    /// The current dynamic state.
    pub fn snapshot(&self) -> Snapshot {
        Snapshot {
            step: self.steps,
            objects: self
                .objects
                .iter()
                .map(|o| Pose::from_rapier(self.phys.bodies[o.body].position()))
                .collect(),
            gripper: self.gripper.pose,
            finger_offsets: self.gripper.offsets,
            particles: self
                .particles
                .iter()
                .map(|p| {
                    let t = self.phys.bodies[p.body].translation();
                    [t.x, t.y]
                })
                .collect(),
        }
    }

    /// Advances the simulation by one step: the faucet releases, the gripper's kinematic
    /// bodies take their commanded pose, rapier steps, and the state is checked for NaN.
    pub fn step(&mut self) -> Result<(), K2dError> {
        self.faucet_release()?;
        self.gripper.push_targets(&mut self.phys);
        self.phys.step();
        self.steps += 1;
        if !self.phys.quarantine().is_empty() {
            return Err(K2dError::Exploded {
                step: self.steps,
                detail: format!(
                    "{} bodies reached a non-finite state",
                    self.phys.quarantine().bodies().len()
                ),
            });
        }
        if self.record_every > 0 && self.steps % self.record_every == 0 {
            let s = self.snapshot();
            self.frames.push(s);
        }
        Ok(())
    }

    /// Runs `n` steps.
    pub fn run(&mut self, n: usize) -> Result<(), K2dError> {
        for _ in 0..n {
            self.step()?;
        }
        Ok(())
    }

    /// Whether a non-liquid body (an object or a finger) overlaps the faucet's sensor column.
    pub fn faucet_sensor_touched(&self) -> bool {
        let Some(f) = &self.faucet else {
            return false;
        };
        let (x0, x1, y0, y1) = f.spec.sensor();
        let sensor = SharedShape::cuboid(((x1 - x0) / 2.0) as f32, ((y1 - y0) / 2.0) as f32);
        let iso = Pose::new((x0 + x1) / 2.0, (y0 + y1) / 2.0, 0.0).to_rapier();
        let mut shapes = Vec::new();
        for o in &self.objects {
            let body_pose = *self.phys.bodies[o.body].position();
            for p in &o.parts {
                let (shape, local) = p.shape();
                shapes.push((body_pose * local, shape));
            }
        }
        shapes.extend(self.gripper.finger_shapes());
        shapes.iter().any(|(pose, shape)| {
            query::intersection_test(&iso, sensor.as_ref(), pose, shape.as_ref())
                .map(|r| r.intersecting)
                .unwrap_or(false)
        })
    }

    /// The faucet's release rule (reference code): while the sensor is touched, one particle
    /// every `1/frequency` steps (or `frequency` per step if ≥ 1), at the nozzle plus
    /// `N(0, spread²)` jitter.
    fn faucet_release(&mut self) -> Result<(), K2dError> {
        let Some(f) = &self.faucet else {
            return Ok(());
        };
        if !f.enabled || !self.faucet_sensor_touched() {
            return Ok(());
        }
        let (spec, liquid, calls) = (f.spec, f.liquid, f.calls);
        let count = if spec.frequency < 1.0 {
            let period = (1.0 / spec.frequency).round().max(1.0) as u64;
            usize::from(calls % period == 0)
        } else {
            spec.frequency as usize
        };
        if let Some(f) = self.faucet.as_mut() {
            f.calls += 1;
        }
        let jitter =
            Normal::new(0.0, spec.spread.max(0.0)).map_err(|_| K2dError::InvalidParameter {
                what: "faucet spread",
                value: spec.spread,
                reason: "must be a valid standard deviation",
            })?;
        let nozzle = spec.nozzle();
        for _ in 0..count {
            let dx = jitter.sample(&mut self.rng);
            let dy = jitter.sample(&mut self.rng);
            self.add_particle([nozzle[0] + dx, nozzle[1] + dy], liquid)?;
        }
        Ok(())
    }

    /// Whether any particle centre lies inside a solid part of an object or of the static
    /// scene (a particle that tunnelled into a wall), allowing `slack` of penetration.
    pub fn particles_inside_solids(&self, slack: f64) -> Vec<usize> {
        let mut solids: Vec<(Pose, &Part)> = self
            .env_parts
            .iter()
            .map(|p| (Pose::default(), p))
            .collect();
        for o in &self.objects {
            let pose = Pose::from_rapier(self.phys.bodies[o.body].position());
            for p in &o.parts {
                solids.push((pose, p));
            }
        }
        (0..self.particles.len())
            .filter(|&i| {
                let q = self.particle_position(i);
                solids.iter().any(|(pose, part)| {
                    let local = pose.apply_inverse(q);
                    part_contains_deep(part, local, slack)
                })
            })
            .collect()
    }
}

/// Whether a point lies inside a part by more than `slack`.
fn part_contains_deep(part: &Part, p: [f64; 2], slack: f64) -> bool {
    match part {
        Part::Box { center, half } => {
            (p[0] - center[0]).abs() < half[0] - slack && (p[1] - center[1]).abs() < half[1] - slack
        }
        Part::Circle { center, radius } => {
            ((p[0] - center[0]).powi(2) + (p[1] - center[1]).powi(2)).sqrt() < radius - slack
        }
        Part::Polygon { .. } => part.contains(p),
    }
}
