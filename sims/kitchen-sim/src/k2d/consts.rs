//! Physical constants of Kitchen2D (ch. 3 spec §4.1, values from the authors' Box2D code
//! marked [C] there). Units are Box2D's, roughly metres, kilograms and seconds.
//!
//! Every constant is the default of a field somewhere ([`super::WorldSettings`], the object
//! specs, the primitives' configs), so a user can change it without editing this file.

use std::f64::consts::PI;

/// Gravity along y (the spec's `(0, −10)`).
pub const GRAVITY_Y: f64 = -10.0;
/// Simulation time step (100 Hz).
pub const DT: f64 = 0.01;
/// Box2D velocity iterations; mapped onto rapier's solver iterations (substeps).
pub const VELOCITY_ITERATIONS: usize = 10;
/// Box2D position iterations; mapped onto rapier's stabilisation iterations per substep.
pub const POSITION_ITERATIONS: usize = 10;

/// World extent along x: `[−32, 32]` (64 units, the 640-pixel screen at 10 pixels per unit).
pub const WORLD_X: (f64, f64) = (-32.0, 32.0);
/// World extent along y: `[−20, 28]` (48 units; the table top is at y = 0, 20 units up the
/// screen as in the reference code).
pub const WORLD_Y: (f64, f64) = (-20.0, 28.0);
/// Thickness of the table top below y = 0.
pub const TABLE_THICKNESS: f64 = 2.0;
/// Friction of the table and the world's walls (Box2D's default fixture friction).
pub const TABLE_FRICTION: f64 = 0.2;

/// Radius of a liquid particle.
pub const PARTICLE_RADIUS: f64 = 0.05;
/// Density of a liquid particle.
pub const PARTICLE_DENSITY: f64 = 0.01;
/// Friction of a liquid particle (0: the combined friction with anything is 0).
pub const PARTICLE_FRICTION: f64 = 0.0;

/// Wall (and bottom) thickness of a cup.
pub const CUP_WALL: f64 = 0.5;
/// Density of cups and spoons.
pub const CUP_DENSITY: f64 = 0.5;
/// Friction of cups and spoons.
pub const CUP_FRICTION: f64 = 1.0;

/// Width of one gripper finger (the box is 0.6 × 2.0).
pub const FINGER_WIDTH: f64 = 0.6;
/// Height of one gripper finger.
pub const FINGER_HEIGHT: f64 = 2.0;
/// Density of a finger (only matters for what the fingers push; the gripper is kinematic).
pub const FINGER_DENSITY: f64 = 100.0;
/// Friction of a finger.
pub const FINGER_FRICTION: f64 = 10.0;
/// Maximum force of the finger joint motor (kept for reference: the kinematic fingers of this
/// port stop at contact instead of squeezing, spec §7 pitfall 19).
pub const FINGER_MAX_FORCE: f64 = 1.0e4;
/// Opening/closing speed of the fingers.
pub const FINGER_MOTOR_SPEED: f64 = 5.0;
/// Gap between the fingers' inner faces when fully open.
pub const OPEN_WIDTH: f64 = 5.0;

/// Spoon thickness (handle width and bowl wall).
pub const SPOON_THICKNESS: f64 = 0.2;
/// Spoon handle length.
pub const SPOON_HANDLE: f64 = 3.0;
/// Radius of the spoon's half-disc bowl.
pub const SPOON_BOWL_RADIUS: f64 = 1.0;

/// Stirrer rod width.
pub const STIRRER_WIDTH: f64 = 0.2;
/// Stirrer rod length.
pub const STIRRER_LENGTH: f64 = 5.0;
/// Radius of the disc at the stirrer's tip.
pub const STIRRER_TIP_RADIUS: f64 = 0.5;
/// Stirrer density.
pub const STIRRER_DENSITY: f64 = 1.0;
/// Stirrer friction.
pub const STIRRER_FRICTION: f64 = 0.1;

/// Coaster ("block") width.
pub const BLOCK_WIDTH: f64 = 5.0;
/// Coaster height.
pub const BLOCK_HEIGHT: f64 = 1.0;
/// Coaster density.
pub const BLOCK_DENSITY: f64 = 0.05;
/// Coaster friction.
pub const BLOCK_FRICTION: f64 = 1.0;

/// Height of the faucet's vertical post.
pub const FAUCET_HEIGHT: f64 = 8.0;
/// Length of the faucet's horizontal arm.
pub const FAUCET_ARM: f64 = 5.0;
/// Thickness of the faucet's parts.
pub const FAUCET_THICKNESS: f64 = 0.5;
/// Particles per step while something stands under the faucet (one every five steps).
pub const FAUCET_FREQUENCY: f64 = 0.2;
/// Standard deviation of the spawn position around the nozzle.
pub const FAUCET_SPREAD: f64 = 0.1;

/// Small clearance used by grasping, placing and the scoop interior (the code's `EPS`).
pub const EPS: f64 = 0.1;

/// Motion planner: extension step of the bi-directional RRT.
pub const RRT_STEP: f64 = 0.1;
/// Motion planner: iterations per RRT attempt.
pub const RRT_ITERATIONS: usize = 100;
/// Motion planner: attempts after the first failure.
pub const RRT_RESTARTS: usize = 2;
/// Motion planner: shortcut-smoothing tries.
pub const RRT_SMOOTHING: usize = 50;
/// Motion planner: angular step of the in-place rotations before and after translating.
pub const ROTATE_STEP: f64 = PI / 16.0;
/// Default gripper speed along planned paths (per coordinate: units/s and rad/s).
pub const MOVE_SPEED: f64 = 1.0;

/// Pour: particles in the pouring cup.
pub const POUR_PARTICLES: usize = 500;
/// Pour: tilt speed (rad/s).
pub const POUR_TILT_SPEED: f64 = 0.1;
/// Pour: speed of rotating back after counting (rad/s).
pub const POUR_RETURN_SPEED: f64 = 0.5;
/// Pour: longest time from the start of the tilt until counting (s).
pub const POUR_TIMEOUT: f64 = 30.0;
/// Scoop: particles in the scooped cup.
pub const SCOOP_PARTICLES: usize = 1000;
/// Scoop: speed of the DMP tracker.
pub const SCOOP_SPEED: f64 = 1.0;
