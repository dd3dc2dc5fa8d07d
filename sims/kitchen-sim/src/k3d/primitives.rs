//! Kitchen3D primitives (thesis ch. 3, §3.4.2: move arm, move base, pick, place, push, pour,
//! scoop, stir). Each is parameterised by object poses and gripper poses relative to objects,
//! not by joint values; IK turns the gripper poses into joint targets, RRT-Connect plans the
//! free-space motions, and short Cartesian approach/retreat segments are followed by IK from
//! the previous solution. Each returns an [`Outcome3d`] scored like Kitchen2D: ±1 for the
//! pass/fail primitives, the graded score for push; pour and scoop are the score functions of
//! [`super::tasks`].

use k::nalgebra as na;

use super::error::{check_finite, K3dError};
use super::ik::{solve_ik, IkSettings};
use super::model::{Arm, Iso};
use super::rrt::{plan_arm, plan_base, RrtSettings};
use super::tasks::Outcome3d;
use super::world::{ObjectId, ObjectKind, World, STIRRER, TABLE_HEIGHT, TABLE_X, TABLE_Y};

/// Joint speed of planned motions (rad/s, m/s).
pub const JOINT_SPEED: f64 = 1.0;

fn iso(p: [f64; 3], r: na::UnitQuaternion<f64>) -> Iso {
    Iso::from_parts(na::Translation3::new(p[0], p[1], p[2]), r)
}

fn down() -> na::UnitQuaternion<f64> {
    na::UnitQuaternion::from_axis_angle(&na::Vector3::y_axis(), std::f64::consts::FRAC_PI_2)
}

fn ok(score: f64, measure: f64, steps: u64) -> Outcome3d {
    Outcome3d {
        legal: true,
        score,
        measure,
        steps,
        reason: None,
    }
}

fn illegal(reason: String, steps: u64) -> Outcome3d {
    Outcome3d {
        legal: false,
        score: -1.0,
        measure: 0.0,
        steps,
        reason: Some(reason),
    }
}

/// How `arm` grasps an object: the object frame in the tool frame. Cups and bowls are held
/// from the robot's side at `ratio · height`; spoon, stirrer and block from above.
pub fn grasp_in_tool(kind: &ObjectKind, ratio: f64) -> Result<Iso, K3dError> {
    check_finite("grasp ratio", &[ratio])?;
    if !(0.0..=1.0).contains(&ratio) {
        return Err(K3dError::OutOfRange {
            what: "grasp",
            index: 0,
            name: "ratio".into(),
            value: ratio,
            lo: 0.0,
            hi: 1.0,
        });
    }
    let h = kind.height();
    Ok(match *kind {
        ObjectKind::Cup { .. } | ObjectKind::Bowl { .. } => {
            iso([0.0, 0.0, -ratio * h], na::UnitQuaternion::identity())
        }
        ObjectKind::Spoon => {
            let z = super::world::SPOON_DEPTH + ratio * super::world::SPOON_HANDLE;
            iso(
                [
                    super::world::SPOON_RADIUS - super::world::WALL / 2.0,
                    0.0,
                    z,
                ],
                down(),
            )
            .inverse()
        }
        ObjectKind::Stirrer => iso([0.0, 0.0, ratio * STIRRER.1], down()).inverse(),
        ObjectKind::Block { half } => iso([0.0, 0.0, half[2] * 2.0 - 0.02], down()).inverse(),
    })
}

/// Follows a straight Cartesian tool motion `a → b` in `n` IK steps (seeded by the previous
/// solution), stepping the physics. Returns false when IK fails on the way.
fn cartesian(w: &mut World, arm: Arm, a: &Iso, b: &Iso, n: usize) -> Result<bool, K3dError> {
    let s = IkSettings {
        max_iters: 40,
        restarts: 0,
        pos_tol: 1e-3,
        rot_tol: 1e-2,
        ..IkSettings::default()
    };
    let mut q = w.config().to_vec();
    for i in 1..=n {
        let t = i as f64 / n as f64;
        let p = a.translation.vector.lerp(&b.translation.vector, t);
        let r = a.rotation.slerp(&b.rotation, t);
        match solve_ik(
            w.pr2(),
            arm,
            &Iso::from_parts(na::Translation3::from(p), r),
            &q,
            &s,
        ) {
            Ok(sol) => q = sol.q,
            Err(K3dError::Unreachable { .. }) => return Ok(false),
            Err(e) => return Err(e),
        }
        w.set_config(&q)?;
        w.step()?;
    }
    Ok(true)
}

/// Move arm: plans with RRT-Connect from the current configuration to the arm joint values
/// `goal` and follows the path. Illegal (−1) when the goal collides or no path is found.
pub fn move_arm(
    w: &mut World,
    arm: Arm,
    goal: &[f64; 7],
    rrt: &RrtSettings,
) -> Result<Outcome3d, K3dError> {
    let model = w.collision_model()?;
    let q0 = w.config().to_vec();
    match plan_arm(w.pr2(), &model, arm, &q0, goal, rrt) {
        Ok(path) => {
            let s0 = w.steps();
            w.follow(&path, JOINT_SPEED)?;
            Ok(ok(1.0, path.len() as f64, w.steps() - s0))
        }
        Err(e @ (K3dError::NoPath { .. } | K3dError::InCollision { .. })) => {
            Ok(illegal(e.to_string(), 0))
        }
        Err(e) => Err(e),
    }
}

/// Move base: plans the base `(x, y, theta)` with RRT-Connect and follows the path.
pub fn move_base(w: &mut World, goal: &[f64; 3], rrt: &RrtSettings) -> Result<Outcome3d, K3dError> {
    let model = w.collision_model()?;
    let q0 = w.config().to_vec();
    match plan_base(w.pr2(), &model, &q0, goal, rrt) {
        Ok(path) => {
            let s0 = w.steps();
            w.follow(&path, JOINT_SPEED)?;
            Ok(ok(1.0, path.len() as f64, w.steps() - s0))
        }
        Err(e @ (K3dError::NoPath { .. } | K3dError::InCollision { .. })) => {
            Ok(illegal(e.to_string(), 0))
        }
        Err(e) => Err(e),
    }
}

/// Moves the arm so the tool reaches `target` (IK, then RRT-Connect to the IK solution).
fn reach(
    w: &mut World,
    arm: Arm,
    target: &Iso,
    rrt: &RrtSettings,
) -> Result<Option<String>, K3dError> {
    let q0 = w.config().to_vec();
    let model = w.collision_model()?;
    let mut settings = IkSettings::default();
    // Try IK seeds until one gives a collision-free goal.
    for seed in 0..4 {
        settings.seed = seed;
        let sol = match solve_ik(w.pr2(), arm, target, &q0, &settings) {
            Ok(s) => s,
            Err(K3dError::Unreachable { .. }) => return Ok(Some("target unreachable".into())),
            Err(e) => return Err(e),
        };
        if !model.is_free(w.pr2(), &sol.q) {
            continue;
        }
        let idx = w.pr2().arm_indices(arm);
        let goal = idx.map(|i| sol.q[i]);
        return match plan_arm(w.pr2(), &model, arm, &q0, &goal, rrt) {
            Ok(path) => {
                w.follow(&path, JOINT_SPEED)?;
                Ok(None)
            }
            Err(e @ (K3dError::NoPath { .. } | K3dError::InCollision { .. })) => {
                Ok(Some(e.to_string()))
            }
            Err(e) => Err(e),
        };
    }
    w.set_config(&q0)?;
    Ok(Some("every IK solution collides".into()))
}

/// Pick: approach the object's grasp pose (`grasp_in_tool(kind, ratio)`) from 12 cm back
/// (cups: along the approach direction x; others: from above), close, lift 10 cm. Score +1
/// when the object was lifted at least 8 cm, −1 otherwise or when illegal.
pub fn pick(
    w: &mut World,
    arm: Arm,
    obj: ObjectId,
    ratio: f64,
    rrt: &RrtSettings,
) -> Result<Outcome3d, K3dError> {
    if w.held_by(arm).is_some() {
        return Ok(illegal("the gripper is not empty".into(), 0));
    }
    let kind = w
        .objects()
        .get(obj)
        .map(|o| o.kind)
        .ok_or(K3dError::UnknownName {
            kind: "object",
            name: format!("#{obj}"),
        })?;
    let in_tool = grasp_in_tool(&kind, ratio)?;
    let pose = w.object_pose(obj)?;
    let tool = pose * in_tool.inverse();
    let back = match kind {
        ObjectKind::Cup { .. } | ObjectKind::Bowl { .. } => na::Vector3::new(-0.12, 0.0, 0.0),
        _ => na::Vector3::new(0.0, 0.0, 0.12),
    };
    let pre = Iso::from_parts(
        na::Translation3::from(tool.translation.vector + back),
        tool.rotation,
    );
    let s0 = w.steps();
    if let Some(why) = reach(w, arm, &pre, rrt)? {
        return Ok(illegal(format!("pre-grasp: {why}"), w.steps() - s0));
    }
    if !cartesian(w, arm, &pre, &tool, 30)? {
        return Ok(illegal("approach unreachable".into(), w.steps() - s0));
    }
    // Attach at the actual relative pose (the object may have been nudged).
    let rel = w.pr2().tool_pose(arm).inverse() * w.object_pose(obj)?;
    let width = match kind {
        ObjectKind::Cup { radius, .. } | ObjectKind::Bowl { radius, .. } => 2.0 * radius,
        ObjectKind::Block { half } => 2.0 * half[1],
        _ => 0.008,
    };
    w.grasp(obj, arm, rel, width)?;
    let z0 = w.object_pose(obj)?.translation.z;
    let lift = Iso::from_parts(
        na::Translation3::from(tool.translation.vector + na::Vector3::new(0.0, 0.0, 0.1)),
        tool.rotation,
    );
    let t_now = w.pr2().tool_pose(arm);
    if !cartesian(w, arm, &t_now, &lift, 30)? {
        return Ok(illegal("lift unreachable".into(), w.steps() - s0));
    }
    let dz = w.object_pose(obj)?.translation.z - z0;
    let score = if dz > 0.08 { 1.0 } else { -1.0 };
    Ok(ok(score, dz, w.steps() - s0))
}

fn check_on_table(what: &str, x: f64, y: f64) -> Result<(), K3dError> {
    check_finite("place target", &[x, y])?;
    if !(TABLE_X.0..=TABLE_X.1).contains(&x) || !(TABLE_Y.0..=TABLE_Y.1).contains(&y) {
        return Err(K3dError::OutsideWorkspace {
            what: what.into(),
            x,
            y,
        });
    }
    Ok(())
}

/// Place: move the held object 10 cm above `(x, y)` (orientation kept upright), lower it to
/// 5 mm above the table, release, retreat 10 cm. Score +1 when it rests within 2 cm of the
/// target and tilted less than 0.1 rad, −1 otherwise.
pub fn place(
    w: &mut World,
    arm: Arm,
    x: f64,
    y: f64,
    rrt: &RrtSettings,
) -> Result<Outcome3d, K3dError> {
    check_on_table("place target", x, y)?;
    let Some(obj) = w.held_by(arm) else {
        return Ok(illegal("nothing held".into(), 0));
    };
    let in_tool = w.objects()[obj]
        .held
        .map(|h| h.1)
        .unwrap_or_else(Iso::identity);
    let yaw = w.object_pose(obj)?.rotation.euler_angles().2;
    let obj_at = |z: f64| {
        iso(
            [x, y, z],
            na::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
        )
    };
    let tool_down = obj_at(TABLE_HEIGHT + 0.005) * in_tool.inverse();
    let tool_pre = obj_at(TABLE_HEIGHT + 0.105) * in_tool.inverse();
    let s0 = w.steps();
    if let Some(why) = reach(w, arm, &tool_pre, rrt)? {
        return Ok(illegal(format!("pre-place: {why}"), w.steps() - s0));
    }
    if !cartesian(w, arm, &tool_pre, &tool_down, 30)? {
        return Ok(illegal("descent unreachable".into(), w.steps() - s0));
    }
    w.release(obj)?;
    let dt = w.settings().dt;
    w.run((0.3 / dt) as usize)?;
    let now = w.pr2().tool_pose(arm);
    let retreat_dir = match w.objects()[obj].kind {
        ObjectKind::Cup { .. } | ObjectKind::Bowl { .. } => na::Vector3::new(-0.12, 0.0, 0.0),
        _ => na::Vector3::new(0.0, 0.0, 0.1),
    };
    let up = Iso::from_parts(
        na::Translation3::from(now.translation.vector + retreat_dir),
        now.rotation,
    );
    cartesian(w, arm, &now, &up, 30)?;
    w.run((0.3 / dt) as usize)?;
    let p = w.object_pose(obj)?;
    let err = (p.translation.x - x).hypot(p.translation.y - y);
    let up_axis = p.rotation * na::Vector3::z();
    let tilt = up_axis.z.clamp(-1.0, 1.0).acos();
    let score = if err < 0.02 && tilt < 0.1 { 1.0 } else { -1.0 };
    Ok(ok(score, err, w.steps() - s0))
}

/// Push: with the gripper nearly closed (5 mm a finger), start 6 cm behind the block's face
/// opposite `goal` at half its height, and push in a straight line until the block's centre
/// would be at `goal`.
/// Score `g = 2 − ‖x_final − x_goal‖ / 0.05` (distance in units of 5 cm, like Kitchen2D's
/// `2 − ‖Δ‖` in object radii).
pub fn push(
    w: &mut World,
    arm: Arm,
    obj: ObjectId,
    goal: [f64; 2],
    rrt: &RrtSettings,
) -> Result<Outcome3d, K3dError> {
    check_on_table("push goal", goal[0], goal[1])?;
    if w.held_by(arm).is_some() {
        return Ok(illegal("the gripper is not empty".into(), 0));
    }
    let kind = w
        .objects()
        .get(obj)
        .map(|o| o.kind)
        .ok_or(K3dError::UnknownName {
            kind: "object",
            name: format!("#{obj}"),
        })?;
    let p0 = w.object_pose(obj)?.translation.vector;
    let d = na::Vector2::new(goal[0] - p0.x, goal[1] - p0.y);
    let dist = d.norm();
    if dist < 1e-3 {
        return Ok(ok(2.0, 0.0, 0));
    }
    let u = d / dist;
    let r = kind.footprint();
    let zc = TABLE_HEIGHT + kind.height() / 2.0;
    let yaw = u.y.atan2(u.x);
    // Tool x along the push, closed fingers first.
    let rot = na::UnitQuaternion::from_euler_angles(0.0, 0.0, yaw);
    let start = iso([p0.x - u.x * (r + 0.06), p0.y - u.y * (r + 0.06), zc], rot);
    let contact_off = r + 0.01;
    let end = iso(
        [goal[0] - u.x * contact_off, goal[1] - u.y * contact_off, zc],
        rot,
    );
    let s0 = w.steps();
    let mut q = w.config().to_vec();
    // Nearly closed: 5 mm a finger, so the finger boxes do not touch each other.
    for f in arm.finger_joints() {
        let i = w.pr2().joint_index(&f)?;
        q[i] = w.pr2().joints()[i].clamp(0.005);
    }
    w.set_config(&q)?;
    if let Some(why) = reach(w, arm, &start, rrt)? {
        return Ok(illegal(format!("pre-push: {why}"), w.steps() - s0));
    }
    let n = ((dist + 0.05) / (0.15 * w.settings().dt)).ceil() as usize;
    if !cartesian(w, arm, &start, &end, n.max(10))? {
        return Ok(illegal("push path unreachable".into(), w.steps() - s0));
    }
    let dt = w.settings().dt;
    w.run((0.3 / dt) as usize)?;
    let p1 = w.object_pose(obj)?.translation.vector;
    let err = (p1.x - goal[0]).hypot(p1.y - goal[1]);
    Ok(ok(2.0 - err / 0.05, err, w.steps() - s0))
}

/// Stir: with the stirrer held, lower its tip to 2 cm above the cup's bottom at its axis and
/// sweep two circles of radius half the inner radius. Score +1 when every IK step succeeds,
/// the cup moved less than 1 cm and no particle left the cup; −1 otherwise. The measure is
/// the mean particle displacement (m), the mixing achieved.
pub fn stir(w: &mut World, arm: Arm, cup: ObjectId) -> Result<Outcome3d, K3dError> {
    let Some(held) = w.held_by(arm) else {
        return Ok(illegal("no stirrer held".into(), 0));
    };
    if w.objects()[held].kind != ObjectKind::Stirrer {
        return Ok(illegal("the held object is not a stirrer".into(), 0));
    }
    let (r, h) = match w.objects().get(cup).map(|o| o.kind) {
        Some(ObjectKind::Cup { radius, height } | ObjectKind::Bowl { radius, height }) => {
            (radius, height)
        }
        _ => {
            return Err(K3dError::UnknownName {
                kind: "container",
                name: format!("#{cup}"),
            })
        }
    };
    let in_tool = w.objects()[held]
        .held
        .map(|h| h.1)
        .unwrap_or_else(Iso::identity);
    let c = w.object_pose(cup)?;
    let n_in0 = w.count_inside(cup)?;
    let before = w.particle_positions();
    let rad = 0.5 * (r - super::world::WALL - STIRRER.0);
    let at = |phi: f64, z: f64| {
        iso(
            [
                c.translation.x + rad * phi.cos(),
                c.translation.y + rad * phi.sin(),
                z,
            ],
            na::UnitQuaternion::identity(),
        ) * in_tool.inverse()
    };
    let s0 = w.steps();
    let above = c.translation.z + h + 0.03;
    let low = c.translation.z + 0.02;
    let rrt = RrtSettings::default();
    if let Some(why) = reach(w, arm, &at(0.0, above), &rrt)? {
        return Ok(illegal(format!("pre-stir: {why}"), w.steps() - s0));
    }
    if !cartesian(w, arm, &at(0.0, above), &at(0.0, low), 40)? {
        return Ok(illegal("stir descent unreachable".into(), w.steps() - s0));
    }
    let n = 48;
    for k in 1..=2 * n {
        let a = 2.0 * std::f64::consts::PI * (k - 1) as f64 / n as f64;
        let b = 2.0 * std::f64::consts::PI * k as f64 / n as f64;
        if !cartesian(w, arm, &at(a, low), &at(b, low), 3)? {
            return Ok(illegal("stir circle unreachable".into(), w.steps() - s0));
        }
    }
    cartesian(w, arm, &at(0.0, low), &at(0.0, above), 40)?;
    let moved = (w.object_pose(cup)?.translation.vector - c.translation.vector).norm();
    let after = w.particle_positions();
    let mean_disp = if before.is_empty() {
        0.0
    } else {
        before
            .iter()
            .zip(&after)
            .map(|(a, b)| {
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .sum::<f64>()
            / before.len() as f64
    };
    let kept = w.count_inside(cup)? >= n_in0;
    let score = if moved < 0.01 && kept { 1.0 } else { -1.0 };
    Ok(ok(score, mean_disp, w.steps() - s0))
}
