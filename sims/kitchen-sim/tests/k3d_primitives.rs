//! Kitchen3D primitives: place puts a held cup down within tolerance of the target, push
//! moves a block along the push direction, stir keeps the stirrer inside the cup, move arm
//! and move base end at their goals along collision-free paths, and infeasible parameters
//! are errors that name the value.

use kitchen_sim::k3d::collision::CollisionModel;
use kitchen_sim::k3d::primitives::{grasp_in_tool, move_arm, move_base, pick, place, push, stir};
use kitchen_sim::k3d::rrt::segment_valid;
use kitchen_sim::k3d::world::{DrawClass, STIRRER, TABLE_HEIGHT, WALL};
use kitchen_sim::k3d::{
    plan_arm, solve_ik, Arm, IkSettings, Iso, K3dError, ObjectKind, Pr2, RrtSettings, World,
    WorldSettings,
};

const CUP: ObjectKind = ObjectKind::Cup {
    radius: 0.035,
    height: 0.1,
};

fn recheck(pr2: &Pr2, model: &CollisionModel, path: &[Vec<f64>]) {
    for w in path.windows(2) {
        let mut free = |q: &[f64]| model.is_free(pr2, q);
        assert!(
            segment_valid(&w[0], &w[1], 0.005, &mut free),
            "segment collides"
        );
    }
}

#[test]
fn place_puts_the_cup_down_at_the_target() {
    let mut w = World::new(WorldSettings::default()).unwrap();
    let cup = w.add_object("cup", CUP, 0.62, -0.2, 0.0).unwrap();
    w.run(20).unwrap();
    let rrt = RrtSettings::default();
    let o = pick(&mut w, Arm::Right, cup, 0.5, &rrt).unwrap();
    assert!(o.legal && o.score == 1.0, "{o:?}");
    let target = [0.7, -0.35];
    let o = place(&mut w, Arm::Right, target[0], target[1], &rrt).unwrap();
    assert!(o.legal, "{:?}", o.reason);
    assert_eq!(w.held_by(Arm::Right), None);
    // Independent of the primitive's own score: the cup's pose in the physics world.
    let p = w.object_pose(cup).unwrap();
    let err = (p.translation.x - target[0]).hypot(p.translation.y - target[1]);
    assert!(err < 0.02, "placed {err} m from the target");
    assert!(
        (p.translation.z - TABLE_HEIGHT).abs() < 0.005,
        "z = {}",
        p.translation.z
    );
    let up = p.rotation * k::nalgebra::Vector3::z();
    assert!(up.z > 0.995, "tilted: {up:?}");
    assert_eq!(o.score, 1.0);
    // Nothing held now: illegal, not an error.
    let again = place(&mut w, Arm::Right, 0.7, 0.0, &rrt).unwrap();
    assert!(!again.legal && again.score == -1.0);
}

#[test]
fn place_and_push_targets_off_the_table_are_errors_naming_the_value() {
    let mut w = World::new(WorldSettings::default()).unwrap();
    let rrt = RrtSettings::default();
    let e = place(&mut w, Arm::Right, 2.5, 0.0, &rrt).unwrap_err();
    assert!(
        matches!(e, K3dError::OutsideWorkspace { x, .. } if x == 2.5),
        "{e}"
    );
    assert!(e.to_string().contains("2.5"), "{e}");
    let e = place(&mut w, Arm::Right, 0.7, f64::NAN, &rrt).unwrap_err();
    assert!(matches!(e, K3dError::NonFinite { index: 1, .. }), "{e}");
    let block = w
        .add_object(
            "block",
            ObjectKind::Block {
                half: [0.02, 0.02, 0.03],
            },
            0.7,
            -0.1,
            0.0,
        )
        .unwrap();
    let e = push(&mut w, Arm::Right, block, [0.7, -0.9], &rrt).unwrap_err();
    assert!(
        matches!(e, K3dError::OutsideWorkspace { y, .. } if y == -0.9),
        "{e}"
    );
    assert!(e.to_string().contains("-0.9"), "{e}");
    assert!(matches!(
        grasp_in_tool(&CUP, 1.5),
        Err(K3dError::OutOfRange { value, .. }) if value == 1.5
    ));
}

#[test]
fn push_moves_the_block_along_the_push_direction() {
    let mut w = World::new(WorldSettings::default()).unwrap();
    let block = w
        .add_object(
            "block",
            ObjectKind::Block {
                half: [0.03, 0.03, 0.06],
            },
            0.6,
            -0.2,
            0.0,
        )
        .unwrap();
    w.run(20).unwrap();
    let p0 = w.object_pose(block).unwrap().translation.vector;
    let goal = [0.74, -0.2];
    let o = push(&mut w, Arm::Right, block, goal, &RrtSettings::default()).unwrap();
    assert!(o.legal, "{:?}", o.reason);
    let p1 = w.object_pose(block).unwrap().translation.vector;
    let (ux, uy) = (goal[0] - p0.x, goal[1] - p0.y);
    let dist = ux.hypot(uy);
    let (ux, uy) = (ux / dist, uy / dist);
    let along = (p1.x - p0.x) * ux + (p1.y - p0.y) * uy;
    let across = -(p1.x - p0.x) * uy + (p1.y - p0.y) * ux;
    assert!(
        along > 0.5 * dist,
        "moved {along} m of {dist} m along the push"
    );
    let up = w.object_pose(block).unwrap().rotation * k::nalgebra::Vector3::z();
    assert!(up.z > 0.98, "the block toppled: {up:?}");
    assert!(across.abs() < 0.03, "drifted {across} m sideways");
    // The score is the documented function of the final distance.
    let err = (p1.x - goal[0]).hypot(p1.y - goal[1]);
    assert!((o.score - (2.0 - err / 0.05)).abs() < 1e-9);
    assert!(o.score > 1.0, "{o:?}");
}

#[test]
fn stir_keeps_the_stirrer_inside_the_cup() {
    let mut w = World::new(WorldSettings::default()).unwrap();
    let big = ObjectKind::Cup {
        radius: 0.045,
        height: 0.1,
    };
    let cup = w.add_object("cup", big, 0.62, -0.25, 0.0).unwrap();
    let n = w.fill(cup, 0.3).unwrap();
    w.run(30).unwrap();
    // Hold the stirrer above the table.
    let in_tool = grasp_in_tool(&ObjectKind::Stirrer, 0.8).unwrap();
    let target = Iso::translation(0.62, -0.25, 1.05)
        * k::nalgebra::UnitQuaternion::from_axis_angle(
            &k::nalgebra::Vector3::y_axis(),
            std::f64::consts::FRAC_PI_2,
        );
    let sol = solve_ik(
        w.pr2(),
        Arm::Right,
        &target,
        &w.pr2().home(),
        &IkSettings::default(),
    )
    .unwrap();
    let stirrer = w
        .add_object_held("stirrer", ObjectKind::Stirrer, Arm::Right, in_tool, &sol.q)
        .unwrap();
    w.record_every = 2;
    let c = w.object_pose(cup).unwrap().translation.vector;
    let o = stir(&mut w, Arm::Right, cup).unwrap();
    assert!(o.legal, "{:?}", o.reason);
    assert!(o.measure > 0.0, "the particles moved");
    // In every recorded frame where the stirrer's tip is below the rim, its axis is inside
    // the cup's inner wall (less the stirrer's radius).
    let r_in = 0.045 - WALL - STIRRER.0;
    let mut below = 0;
    for f in &w.frames {
        for it in f.iter().filter(|it| it.class == DrawClass::Object(stirrer)) {
            // The stirrer's collider is a cylinder centred on its axis, half-length L/2.
            let axis = it.pose.rotation * k::nalgebra::Vector3::y();
            for s in [-1.0, 1.0] {
                let tip = it.pose.translation.vector + axis * (s * STIRRER.1 / 2.0);
                if tip.z < c.z + 0.1 {
                    below += 1;
                    let d = (tip.x - c.x).hypot(tip.y - c.y);
                    assert!(d < r_in, "stirrer tip {d} m from the axis (inner {r_in})");
                    assert!(tip.z > c.z + WALL, "tip below the cup's bottom: {}", tip.z);
                }
            }
        }
    }
    assert!(
        below > 50,
        "the tip was inside the cup in only {below} frames"
    );
    assert_eq!(w.count_inside(cup).unwrap(), n, "no particle left the cup");
    assert_eq!(o.score, 1.0, "{o:?}");
    // Stirring with an empty hand is illegal; with an unknown container an error.
    let mut w2 = World::new(WorldSettings::default()).unwrap();
    let cup2 = w2.add_object("cup", big, 0.62, -0.25, 0.0).unwrap();
    assert!(!stir(&mut w2, Arm::Right, cup2).unwrap().legal);
    assert!(stir(&mut w, Arm::Right, 99).is_err());
}

#[test]
fn move_arm_and_base_reach_their_goals_without_collision() {
    let mut w = World::new(WorldSettings::default()).unwrap();
    w.add_object("cup", CUP, 0.62, -0.2, 0.0).unwrap();
    let rrt = RrtSettings::default();
    // A goal with the right hand over the table.
    let target = Iso::translation(0.6, -0.35, 0.95);
    let sol = solve_ik(
        w.pr2(),
        Arm::Right,
        &target,
        &w.pr2().home(),
        &IkSettings::default(),
    )
    .unwrap();
    let idx = w.pr2().arm_indices(Arm::Right);
    let goal = idx.map(|i| sol.q[i]);
    // The same plan the primitive makes (deterministic), re-checked at 5 mrad.
    let model = w.collision_model().unwrap();
    let path = plan_arm(w.pr2(), &model, Arm::Right, w.config(), &goal, &rrt).unwrap();
    recheck(w.pr2(), &model, &path);
    let o = move_arm(&mut w, Arm::Right, &goal, &rrt).unwrap();
    assert!(o.legal, "{:?}", o.reason);
    for (k, &i) in idx.iter().enumerate() {
        assert!((w.config()[i] - goal[k]).abs() < 1e-9, "joint {k}");
    }
    let tool = w.pr2().tool_pose(Arm::Right);
    assert!((tool.translation.vector - target.translation.vector).norm() < 1e-3);
    // A goal inside the table is illegal (−1), not an error; NaN is an error.
    let mut into_table = goal;
    into_table[1] = 1.2; // shoulder lift down
    into_table[3] = -0.15;
    let o = move_arm(&mut w, Arm::Right, &into_table, &rrt).unwrap();
    assert!(!o.legal && o.score == -1.0, "{o:?}");
    let mut nan = goal;
    nan[2] = f64::NAN;
    assert!(move_arm(&mut w, Arm::Right, &nan, &rrt).is_err());
    // Base: back off and turn; the final base pose is the goal.
    let mut w = World::new(WorldSettings::default()).unwrap();
    let bgoal = [-0.3, 0.25, 0.6];
    let o = move_base(&mut w, &bgoal, &rrt).unwrap();
    assert!(o.legal, "{:?}", o.reason);
    let b = w.pr2().base_indices().unwrap();
    for k in 0..3 {
        assert!((w.config()[b[k]] - bgoal[k]).abs() < 1e-9, "base {k}");
    }
    // Into the table: illegal.
    let o = move_base(&mut w, &[0.9, 0.0, 0.0], &rrt).unwrap();
    assert!(!o.legal && o.score == -1.0, "{o:?}");
}
