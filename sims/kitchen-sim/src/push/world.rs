//! A top-down 2-D pushing world on rapier2d: zero gravity, dynamic boxes and discs, static
//! rectangular obstacles, per-step wrenches, and Box2D-style ground friction.
//!
//! **Friction emulation** (ch. 8 spec §8 "push-sim", ch. 6 spec §7). The thesis' Box2D code
//! joins every body to a static ground with a *friction joint* (`b2FrictionJoint`, max force
//! `F_max`, max torque `τ_max`); rapier has no such joint. Each step we therefore do, per body,
//! what that joint's velocity constraint does: integrate the applied wrench,
//! `v' = v + dt F/m`, `ω' = ω + dt τ/I`, then apply the opposing impulse of magnitude
//! `min(m‖v'‖, F_max dt)` (angular: `min(I|ω'|, τ_max dt)`). Below the limit the body stops
//! exactly (static friction); above it the body decelerates by `F_max/m` (Coulomb sliding). The
//! resulting velocity is handed to rapier, which then solves body–body contacts and integrates
//! positions. Box2D solves the joint inside its velocity iterations together with the contacts;
//! here it is applied once, before them (a one-step lag on a contact-driven velocity change).
//!
//! **Determinism.** rapier2d runs single-threaded with `enhanced-determinism` (workspace
//! features), bodies never sleep, and no random number is drawn here: the same calls give
//! bit-for-bit the same states.
//!
//! **Explosions.** After every step each body's pose and velocity is checked for NaN/∞, for a
//! speed above [`WorldParams::max_speed`] (Box2D's own per-step translation limit, 2 m per
//! step), an angular speed above [`WorldParams::max_angular_speed`] (Box2D's ½π per step) and a
//! position beyond [`WorldParams::max_extent`]; any of them is a [`SimError::Exploded`], and the
//! world refuses to step again. rapier's own 400 m/s velocity clamp is switched off so that it
//! cannot hide such a state.

use rapier2d::prelude::{
    CoefficientCombineRule, ColliderBuilder, ColliderHandle, Group, InteractionGroups,
    InteractionTestMode, PhysicsWorld, RigidBodyBuilder, RigidBodyHandle, Vector,
};

use crate::error::{finite, non_negative, positive, SimError};

/// Shape of a body, in its own frame (the box's local x axis is its first half-extent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// An axis-aligned (in the body frame) rectangle with half-extents `[hx, hy]`.
    Rect {
        /// Half-extents along the body's local x and y axes.
        half_extents: [f64; 2],
    },
    /// A disc.
    Disc {
        /// Radius.
        radius: f64,
    },
}

impl Shape {
    /// Area of the shape (mass = density × area, as in Box2D and rapier).
    pub fn area(&self) -> f64 {
        match *self {
            Shape::Rect { half_extents } => 4.0 * half_extents[0] * half_extents[1],
            Shape::Disc { radius } => std::f64::consts::PI * radius * radius,
        }
    }

    /// Polar moment of inertia about the centre per unit mass.
    pub fn inertia_per_mass(&self) -> f64 {
        match *self {
            Shape::Rect { half_extents } => {
                (half_extents[0] * half_extents[0] + half_extents[1] * half_extents[1]) / 3.0
            }
            Shape::Disc { radius } => 0.5 * radius * radius,
        }
    }

    /// Radius of the smallest centred disc that contains the shape.
    pub fn bounding_radius(&self) -> f64 {
        match *self {
            Shape::Rect { half_extents } => half_extents[0].hypot(half_extents[1]),
            Shape::Disc { radius } => radius,
        }
    }
}

/// What a body is for; decides what it collides with.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BodyRole {
    /// A pushed object: touches pushers, other objects and static obstacles.
    Object,
    /// A robot hand / pusher: touches objects and other pushers, passes through obstacles
    /// (ch. 5 spec §4.2: "the pusher ignores static obstacles").
    Pusher,
}

/// Box2D friction-joint limits of a body against the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GroundFriction {
    /// Largest friction force `F_max` (N).
    pub max_force: f64,
    /// Largest friction torque `τ_max` (N·m).
    pub max_torque: f64,
}

/// Everything needed to create one dynamic body.
#[derive(Debug, Clone, PartialEq)]
pub struct BodySpec {
    /// Name used in errors and pictures ("box", "hand 1", ...).
    pub name: String,
    /// Object or pusher.
    pub role: BodyRole,
    /// Geometry.
    pub shape: Shape,
    /// Mass per unit area.
    pub density: f64,
    /// Coulomb coefficient for body–body contacts (mixed as `√(μ₁μ₂)`, as Box2D does).
    pub friction: f64,
    /// Friction against the ground.
    pub ground: GroundFriction,
    /// Initial centre.
    pub position: [f64; 2],
    /// Initial angle (rad).
    pub angle: f64,
}

impl BodySpec {
    /// Mass `density × area`.
    pub fn mass(&self) -> f64 {
        self.density * self.shape.area()
    }

    /// Moment of inertia about the centre.
    pub fn inertia(&self) -> f64 {
        self.mass() * self.shape.inertia_per_mass()
    }
}

/// Solver and safety settings of a world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldParams {
    /// Time step (s).
    pub dt: f64,
    /// rapier solver iterations (substeps) per step; the thesis' Box2D setup uses 10 velocity
    /// iterations.
    pub solver_iterations: usize,
    /// Position-stabilisation iterations inside each solver iteration (Box2D: 10 position
    /// iterations per step, i.e. one per substep here).
    pub stabilization_iterations: usize,
    /// A speed above this (m/s) is an explosion.
    pub max_speed: f64,
    /// An angular speed above this (rad/s) is an explosion.
    pub max_angular_speed: f64,
    /// A body centre farther than this from the origin is an explosion.
    pub max_extent: f64,
}

impl WorldParams {
    /// The thesis' Box2D settings (ch. 6 spec §7, ch. 8 spec §5.3): `dt = 0.01 s`, 10
    /// velocity / 10 position iterations; explosion limits at Box2D's per-step maxima
    /// (translation 2 m, rotation ½π per step).
    pub fn box2d_like() -> Self {
        Self::with_dt(0.01)
    }

    /// [`box2d_like`](Self::box2d_like) with another time step (limits rescaled).
    pub fn with_dt(dt: f64) -> Self {
        WorldParams {
            dt,
            solver_iterations: 10,
            stabilization_iterations: 1,
            max_speed: 2.0 / dt,
            max_angular_speed: 0.5 * std::f64::consts::PI / dt,
            max_extent: 1000.0,
        }
    }

    fn validate(&self) -> Result<(), SimError> {
        positive("dt", self.dt)?;
        positive("max_speed", self.max_speed)?;
        positive("max_angular_speed", self.max_angular_speed)?;
        positive("max_extent", self.max_extent)?;
        if self.solver_iterations == 0 {
            return Err(SimError::InvalidParameter {
                what: "solver_iterations",
                value: 0.0,
                reason: "must be at least 1",
            });
        }
        Ok(())
    }
}

impl Default for WorldParams {
    fn default() -> Self {
        Self::box2d_like()
    }
}

/// Pose and velocity of a body, in `f64`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    /// Centre position.
    pub position: [f64; 2],
    /// Angle (rad).
    pub angle: f64,
    /// Linear velocity.
    pub linvel: [f64; 2],
    /// Angular velocity.
    pub angvel: f64,
}

/// Force and torque applied to a body for one step (held constant over the step).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    /// Force through the centre of mass.
    pub force: [f64; 2],
    /// Torque.
    pub torque: f64,
}

/// An axis-aligned rectangle `[min, max]`, used for static obstacles and workspaces.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rect {
    /// Lower-left corner.
    pub min: [f64; 2],
    /// Upper-right corner.
    pub max: [f64; 2],
}

impl Rect {
    /// The rectangle `[x0, x1] × [y0, y1]`.
    pub const fn new(x0: f64, x1: f64, y0: f64, y1: f64) -> Self {
        Rect {
            min: [x0, y0],
            max: [x1, y1],
        }
    }

    /// Euclidean distance from `p` to the rectangle (0 inside).
    pub fn distance(&self, p: [f64; 2]) -> f64 {
        let dx = (self.min[0] - p[0]).max(p[0] - self.max[0]).max(0.0);
        let dy = (self.min[1] - p[1]).max(p[1] - self.max[1]).max(0.0);
        dx.hypot(dy)
    }

    /// Whether `p` lies in the closed rectangle.
    pub fn contains(&self, p: [f64; 2]) -> bool {
        p[0] >= self.min[0] && p[0] <= self.max[0] && p[1] >= self.min[1] && p[1] <= self.max[1]
    }

    fn validate(&self) -> Result<(), SimError> {
        for v in self.min.iter().chain(&self.max) {
            finite("obstacle corner", *v)?;
        }
        positive("obstacle width", self.max[0] - self.min[0])?;
        positive("obstacle height", self.max[1] - self.min[1])?;
        Ok(())
    }
}

/// Handle of a body in a [`PushWorld`] (its creation index).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct BodyId(pub usize);

struct Body {
    spec: BodySpec,
    handle: RigidBodyHandle,
    collider: ColliderHandle,
    mass: f64,
    inertia: f64,
    removed: bool,
}

const GROUP_OBJECT: Group = Group::GROUP_1;
const GROUP_PUSHER: Group = Group::GROUP_2;
const GROUP_OBSTACLE: Group = Group::GROUP_3;

/// A pushing world: dynamic bodies created from [`BodySpec`]s, static obstacles, one call
/// to [`step`](Self::step) per time step.
pub struct PushWorld {
    physics: PhysicsWorld,
    params: WorldParams,
    bodies: Vec<Body>,
    obstacles: Vec<Rect>,
    steps_done: usize,
    failed: Option<SimError>,
}

impl PushWorld {
    /// An empty world with zero gravity.
    pub fn new(params: WorldParams) -> Result<Self, SimError> {
        params.validate()?;
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::ZERO;
        let ip = &mut physics.integration_parameters;
        ip.dt = params.dt as f32;
        ip.num_solver_iterations = params.solver_iterations;
        ip.num_internal_stabilization_iterations = params.stabilization_iterations;
        // Our own explosion check replaces rapier's silent velocity clamp.
        ip.normalized_max_linear_velocity = f32::MAX;
        Ok(PushWorld {
            physics,
            params,
            bodies: Vec::new(),
            obstacles: Vec::new(),
            steps_done: 0,
            failed: None,
        })
    }

    /// The world's settings.
    pub fn params(&self) -> &WorldParams {
        &self.params
    }

    /// Number of steps taken so far.
    pub fn steps_done(&self) -> usize {
        self.steps_done
    }

    /// Adds a dynamic body; its mass is `density × area` and it never sleeps.
    pub fn add_body(&mut self, spec: BodySpec) -> Result<BodyId, SimError> {
        match spec.shape {
            Shape::Rect { half_extents } => {
                positive("half-extent x", half_extents[0])?;
                positive("half-extent y", half_extents[1])?;
            }
            Shape::Disc { radius } => {
                positive("radius", radius)?;
            }
        }
        positive("density", spec.density)?;
        non_negative("friction", spec.friction)?;
        non_negative("ground max force", spec.ground.max_force)?;
        non_negative("ground max torque", spec.ground.max_torque)?;
        finite("initial x", spec.position[0])?;
        finite("initial y", spec.position[1])?;
        finite("initial angle", spec.angle)?;

        let body = RigidBodyBuilder::dynamic()
            .translation(Vector::new(
                spec.position[0] as f32,
                spec.position[1] as f32,
            ))
            .rotation(spec.angle as f32)
            .can_sleep(false)
            .build();
        let groups = match spec.role {
            BodyRole::Object => InteractionGroups::new(
                GROUP_OBJECT,
                GROUP_OBJECT | GROUP_PUSHER | GROUP_OBSTACLE,
                InteractionTestMode::And,
            ),
            BodyRole::Pusher => InteractionGroups::new(
                GROUP_PUSHER,
                GROUP_OBJECT | GROUP_PUSHER,
                InteractionTestMode::And,
            ),
        };
        let builder = match spec.shape {
            Shape::Rect { half_extents } => {
                ColliderBuilder::cuboid(half_extents[0] as f32, half_extents[1] as f32)
            }
            Shape::Disc { radius } => ColliderBuilder::ball(radius as f32),
        };
        let collider = builder
            .density(spec.density as f32)
            .friction(spec.friction as f32)
            .friction_combine_rule(CoefficientCombineRule::GeometricMean)
            .restitution(0.0)
            .collision_groups(groups)
            .build();
        let (handle, collider) = self.physics.insert(body, collider);
        let id = BodyId(self.bodies.len());
        self.bodies.push(Body {
            mass: spec.mass(),
            inertia: spec.inertia(),
            spec,
            handle,
            collider,
            removed: false,
        });
        Ok(id)
    }

    /// Adds a static axis-aligned obstacle; only [`BodyRole::Object`] bodies touch it.
    pub fn add_obstacle(&mut self, rect: Rect) -> Result<(), SimError> {
        rect.validate()?;
        let half = [
            0.5 * (rect.max[0] - rect.min[0]),
            0.5 * (rect.max[1] - rect.min[1]),
        ];
        let centre = [rect.min[0] + half[0], rect.min[1] + half[1]];
        let collider = ColliderBuilder::cuboid(half[0] as f32, half[1] as f32)
            .translation(Vector::new(centre[0] as f32, centre[1] as f32))
            .friction(0.0)
            .restitution(0.0)
            .collision_groups(InteractionGroups::new(
                GROUP_OBSTACLE,
                GROUP_OBJECT,
                InteractionTestMode::And,
            ))
            .build();
        self.physics.colliders.insert(collider);
        self.obstacles.push(rect);
        Ok(())
    }

    /// The static obstacles.
    pub fn obstacles(&self) -> &[Rect] {
        &self.obstacles
    }

    /// Removes a body from the simulation (e.g. the pusher after its push, ch. 5 §4.2).
    pub fn remove_body(&mut self, id: BodyId) -> Result<(), SimError> {
        let body = self.body(id)?;
        let handle = body.handle;
        self.physics.remove_body(handle);
        self.bodies[id.0].removed = true;
        Ok(())
    }

    fn body(&self, id: BodyId) -> Result<&Body, SimError> {
        match self.bodies.get(id.0) {
            Some(b) if !b.removed => Ok(b),
            _ => Err(SimError::UnknownBody(id.0)),
        }
    }

    /// The specification a body was created from.
    pub fn spec(&self, id: BodyId) -> Result<&BodySpec, SimError> {
        Ok(&self.body(id)?.spec)
    }

    /// Mass of a body (`density × area`).
    pub fn mass(&self, id: BodyId) -> Result<f64, SimError> {
        Ok(self.body(id)?.mass)
    }

    /// Moment of inertia of a body about its centre.
    pub fn inertia(&self, id: BodyId) -> Result<f64, SimError> {
        Ok(self.body(id)?.inertia)
    }

    /// Mass and inertia as rapier computed them from the collider (for cross-checks).
    pub fn engine_mass_properties(&self, id: BodyId) -> Result<(f64, f64), SimError> {
        let rb = &self.physics.bodies[self.body(id)?.handle];
        let props = &rb.mass_properties().local_mprops;
        Ok((props.mass() as f64, props.principal_inertia() as f64))
    }

    /// Current pose and velocity of a body.
    pub fn state(&self, id: BodyId) -> Result<BodyState, SimError> {
        let rb = &self.physics.bodies[self.body(id)?.handle];
        let p = rb.translation();
        let v = rb.linvel();
        Ok(BodyState {
            position: [p.x as f64, p.y as f64],
            angle: rb.rotation().angle() as f64,
            linvel: [v.x as f64, v.y as f64],
            angvel: rb.angvel() as f64,
        })
    }

    /// Ids of the bodies still in the world, in creation order.
    pub fn body_ids(&self) -> Vec<BodyId> {
        (0..self.bodies.len())
            .filter(|&i| !self.bodies[i].removed)
            .map(BodyId)
            .collect()
    }

    /// Sets a body's velocity (rejects non-finite values).
    pub fn set_velocity(
        &mut self,
        id: BodyId,
        linvel: [f64; 2],
        angvel: f64,
    ) -> Result<(), SimError> {
        finite("linear velocity x", linvel[0])?;
        finite("linear velocity y", linvel[1])?;
        finite("angular velocity", angvel)?;
        let handle = self.body(id)?.handle;
        let rb = &mut self.physics.bodies[handle];
        rb.set_linvel(Vector::new(linvel[0] as f32, linvel[1] as f32), true);
        rb.set_angvel(angvel as f32, true);
        Ok(())
    }

    /// Total kinetic energy `Σ ½ m‖v‖² + ½ I ω²` of the bodies in the world.
    pub fn kinetic_energy(&self) -> f64 {
        self.bodies
            .iter()
            .filter(|b| !b.removed)
            .map(|b| {
                let rb = &self.physics.bodies[b.handle];
                let v = rb.linvel();
                let w = rb.angvel() as f64;
                let v2 = (v.x as f64).powi(2) + (v.y as f64).powi(2);
                0.5 * b.mass * v2 + 0.5 * b.inertia * w * w
            })
            .sum()
    }

    /// Whether two bodies' shapes overlap or touch (within `tolerance`), judged from the
    /// narrow phase's contact points.
    pub fn touching(&self, a: BodyId, b: BodyId, tolerance: f64) -> Result<bool, SimError> {
        let (ca, cb) = (self.body(a)?.collider, self.body(b)?.collider);
        Ok(self
            .physics
            .narrow_phase
            .contact_pair(ca, cb)
            .map(|pair| {
                pair.manifolds()
                    .iter()
                    .any(|m| m.points.iter().any(|p| (p.dist as f64) <= tolerance))
            })
            .unwrap_or(false))
    }

    /// Advances the world by one step of `dt`: applies `wrenches` (several may name the same
    /// body; they add up), the ground-friction emulation (module docs), then rapier's contact
    /// solve and integration, then the explosion checks.
    pub fn step(&mut self, wrenches: &[(BodyId, Wrench)]) -> Result<(), SimError> {
        if let Some(err) = &self.failed {
            return Err(err.clone());
        }
        for (id, w) in wrenches {
            self.body(*id)?;
            finite("force x", w.force[0])?;
            finite("force y", w.force[1])?;
            finite("torque", w.torque)?;
        }
        let dt = self.params.dt;
        for (i, body) in self.bodies.iter().enumerate() {
            if body.removed {
                continue;
            }
            let (mut force, mut torque) = ([0.0; 2], 0.0);
            for (id, w) in wrenches {
                if id.0 == i {
                    force[0] += w.force[0];
                    force[1] += w.force[1];
                    torque += w.torque;
                }
            }
            let rb = &mut self.physics.bodies[body.handle];
            let v = rb.linvel();
            let mut vx = v.x as f64 + dt * force[0] / body.mass;
            let mut vy = v.y as f64 + dt * force[1] / body.mass;
            let mut w = rb.angvel() as f64 + dt * torque / body.inertia;
            // Box2D friction joint: opposing impulse of at most F_max·dt (τ_max·dt).
            let speed = vx.hypot(vy);
            let max_impulse = body.spec.ground.max_force * dt;
            if body.mass * speed <= max_impulse {
                vx = 0.0;
                vy = 0.0;
            } else {
                let scale = 1.0 - max_impulse / (body.mass * speed);
                vx *= scale;
                vy *= scale;
            }
            let max_ang_impulse = body.spec.ground.max_torque * dt;
            if body.inertia * w.abs() <= max_ang_impulse {
                w = 0.0;
            } else {
                w -= w.signum() * max_ang_impulse / body.inertia;
            }
            rb.set_linvel(Vector::new(vx as f32, vy as f32), true);
            rb.set_angvel(w as f32, true);
        }
        self.physics.step();
        let step = self.steps_done;
        self.steps_done += 1;
        if let Err(err) = self.check_states(step) {
            self.failed = Some(err.clone());
            return Err(err);
        }
        Ok(())
    }

    fn check_states(&self, step: usize) -> Result<(), SimError> {
        if let Some(&handle) = self.physics.quarantine().bodies().first() {
            let name = self
                .bodies
                .iter()
                .find(|b| b.handle == handle)
                .map_or_else(|| "?".to_string(), |b| b.spec.name.clone());
            return Err(SimError::Exploded {
                step,
                body: name,
                detail: "was quarantined by rapier (non-finite pose or velocity)".into(),
            });
        }
        for body in self.bodies.iter().filter(|b| !b.removed) {
            let rb = &self.physics.bodies[body.handle];
            let p = rb.translation();
            let v = rb.linvel();
            let w = rb.angvel();
            let angle = rb.rotation().angle();
            let bad = |detail: String| SimError::Exploded {
                step,
                body: body.spec.name.clone(),
                detail,
            };
            if !(p.x.is_finite() && p.y.is_finite() && angle.is_finite()) {
                return Err(bad(format!(
                    "has a non-finite pose ({}, {}, {angle})",
                    p.x, p.y
                )));
            }
            if !(v.x.is_finite() && v.y.is_finite() && w.is_finite()) {
                return Err(bad(format!(
                    "has a non-finite velocity ({}, {}, {w})",
                    v.x, v.y
                )));
            }
            let speed = (v.x as f64).hypot(v.y as f64);
            if speed > self.params.max_speed {
                return Err(bad(format!(
                    "moves at {speed} m/s > limit {}",
                    self.params.max_speed
                )));
            }
            if (w as f64).abs() > self.params.max_angular_speed {
                return Err(bad(format!(
                    "spins at {w} rad/s > limit {}",
                    self.params.max_angular_speed
                )));
            }
            let r = (p.x as f64).hypot(p.y as f64);
            if r > self.params.max_extent {
                return Err(bad(format!(
                    "is {r} m from the origin > limit {}",
                    self.params.max_extent
                )));
            }
        }
        Ok(())
    }
}
