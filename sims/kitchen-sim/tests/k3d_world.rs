//! The rapier3d kitchen: a grasped cup follows the gripper, pick lifts a cup, pour into a
//! wide bowl below scores high and far away scores low, particles are conserved, runs are
//! deterministic, a level scoop fills the spoon and a tilted one spills, and bad input is an
//! error.

use k::nalgebra as na;
use kitchen_sim::k3d::primitives::{grasp_in_tool, pick};
use kitchen_sim::k3d::world::TABLE_HEIGHT;
use kitchen_sim::k3d::{
    solve_ik, Arm, IkSettings, Iso, K3dError, ObjectKind, Pour3d, RrtSettings, Scoop3d, Task3d,
    World, WorldSettings,
};

const CUP: ObjectKind = ObjectKind::Cup {
    radius: 0.035,
    height: 0.1,
};

#[test]
fn a_grasped_cup_follows_the_gripper() {
    let mut w = World::new(WorldSettings::default()).unwrap();
    let target = Iso::translation(0.6, -0.25, 0.95);
    let sol = solve_ik(
        w.pr2(),
        Arm::Right,
        &target,
        &w.pr2().home(),
        &IkSettings::default(),
    )
    .unwrap();
    let in_tool = grasp_in_tool(&CUP, 0.5).unwrap();
    let cup = w
        .add_object_held("cup", CUP, Arm::Right, in_tool, &sol.q)
        .unwrap();
    // Sweep the shoulder pan and the wrist roll.
    let idx = w.pr2().arm_indices(Arm::Right);
    let mut q1 = w.config().to_vec();
    q1[idx[0]] -= 0.3;
    q1[idx[6]] += 1.0;
    let path = vec![w.config().to_vec(), q1];
    w.follow(&path, 1.0).unwrap();
    w.run(5).unwrap();
    let expect = w.pr2().tool_pose(Arm::Right) * in_tool;
    let got = w.object_pose(cup).unwrap();
    assert!((expect.translation.vector - got.translation.vector).norm() < 1e-4);
    assert!(expect.rotation.angle_to(&got.rotation) < 1e-3);
    // The cup really moved with the arm.
    assert!((got.translation.vector - (target * in_tool).translation.vector).norm() > 0.1);
}

#[test]
fn pick_lifts_a_cup_from_the_table() {
    let mut w = World::new(WorldSettings::default()).unwrap();
    let cup = w.add_object("cup", CUP, 0.62, -0.2, 0.0).unwrap();
    w.run(20).unwrap();
    let z0 = w.object_pose(cup).unwrap().translation.z;
    assert!(
        (z0 - TABLE_HEIGHT).abs() < 0.01,
        "cup rests on the table: {z0}"
    );
    let o = pick(&mut w, Arm::Right, cup, 0.5, &RrtSettings::default()).unwrap();
    assert!(o.legal, "{:?}", o.reason);
    assert_eq!(o.score, 1.0, "lifted {}", o.measure);
    assert_eq!(w.held_by(Arm::Right), Some(cup));
    let dz = w.object_pose(cup).unwrap().translation.z - z0;
    assert!(dz > 0.08, "dz = {dz}");
}

fn pour_x(rel: [f64; 3], tilt: f64, bowl_r: f64) -> Vec<f64> {
    vec![
        0.5, rel[0], rel[1], rel[2], tilt, 0.035, 0.1, bowl_r, 0.05, 0.5, 0.0,
    ]
}

#[test]
fn pour_into_a_wide_bowl_below_scores_high_far_away_low() {
    let task = Pour3d::default();
    let (good, w) = task.run(&pour_x([0.0, 0.06, 0.13], 2.4, 0.10), 0).unwrap();
    assert!(good.legal, "{:?}", good.reason);
    assert!(
        good.measure > 0.95 && good.score > 0.0,
        "into the bowl: {good:?}"
    );
    // Conservation: every particle still exists, is finite, and lies in the room above the
    // floor; those not in the bowl are in the cup or on the table/floor.
    let pts = w.particle_positions();
    assert!(!pts.is_empty());
    for p in &pts {
        assert!(p.iter().all(|v| v.is_finite()));
        assert!(p[2] > -0.01 && p[0].abs() < 5.0 && p[1].abs() < 5.0);
    }
    // Far: the cup's rim 14 cm to the side of a narrow bowl, small tilt over the table.
    let (bad, _) = task.run(&pour_x([0.1, 0.15, 0.13], 2.4, 0.06), 0).unwrap();
    assert!(bad.legal, "{:?}", bad.reason);
    assert!(bad.measure < 0.3 && bad.score < -0.9, "far away: {bad:?}");
}

#[test]
fn pour_is_deterministic_and_checks_its_input() {
    let task = Pour3d::default();
    let x = pour_x([0.02, 0.07, 0.13], 2.0, 0.08);
    let (a, wa) = task.run(&x, 0).unwrap();
    let (b, wb) = task.run(&x, 0).unwrap();
    assert_eq!(a, b);
    assert_eq!(wa.particle_positions(), wb.particle_positions());
    let mut bad = x.clone();
    bad[4] = f64::NAN;
    assert!(matches!(
        task.score(&bad),
        Err(K3dError::NonFinite { index: 4, .. })
    ));
    assert!(matches!(
        task.score(&x[..10]),
        Err(K3dError::DimensionMismatch { .. })
    ));
    let mut out = x.clone();
    out[7] = 0.5;
    assert!(matches!(
        task.score(&out),
        Err(K3dError::OutOfRange { index: 7, .. })
    ));
    // An illegal start (cup inside the bowl's hull) scores −1 without simulating.
    let (ill, _) = task.run(&pour_x([0.0, 0.0, 0.0], 2.0, 0.1), 0).unwrap();
    assert!(!ill.legal && ill.score == -1.0 && ill.steps == 0);
}

#[test]
fn scoop_fills_the_spoon_and_a_tilted_lift_spills() {
    let task = Scoop3d::default();
    // Drag towards the robot through the middle, lift level: the head comes up loaded.
    let level = [0.8, 0.5, 0.2, 0.5, 0.0, 0.09, 0.05, 0.5];
    let (o, w) = task.run(&level, 0).unwrap();
    assert!(o.legal, "{:?}", o.reason);
    assert!(o.measure > 0.5 && o.score > 0.0, "spoon fill {o:?}");
    assert!(w
        .particle_positions()
        .iter()
        .all(|p| p.iter().all(|v| v.is_finite()) && p[2] > -0.01));
    // The same scoop lifted while pitching the head by 0.6 · MAX_TILT (69°) loses part of
    // its load over the rim.
    let mut tilted = level;
    tilted[4] = 0.6;
    let (t, _) = task.run(&tilted, 0).unwrap();
    assert!(t.legal, "{:?}", t.reason);
    assert!(t.measure < o.measure, "tilted {t:?} vs level {o:?}");
    // A full pitch (MAX_TILT) is beyond the wrist: illegal, −1.
    tilted[4] = 1.0;
    let (f, _) = task.run(&tilted, 0).unwrap();
    assert!(!f.legal && f.score == -1.0, "{f:?}");
}

#[test]
fn scoop_conserves_particles_is_deterministic_and_bad_paths_are_illegal() {
    let task = Scoop3d::default();
    let x = [0.2, 0.5, 0.8, 0.5, 0.0, 0.09, 0.05, 0.5];
    let (o, w) = task.run(&x, 0).unwrap();
    assert!(o.legal, "{:?}", o.reason);
    let (o2, w2) = task.run(&x, 0).unwrap();
    assert_eq!(o, o2);
    assert_eq!(w.particle_positions(), w2.particle_positions());
    let n = w.n_particles();
    assert!(n > 50, "{n} particles");
    assert!(w
        .particle_positions()
        .iter()
        .all(|p| p.iter().all(|v| v.is_finite()) && p[2] > -0.01));
    // Entry outside the disc.
    let (ill, _) = task
        .run(&[0.0, 0.0, 0.5, 0.5, 0.0, 0.09, 0.05, 0.5], 0)
        .unwrap();
    assert!(!ill.legal && ill.score == -1.0 && ill.steps == 0);
    assert!(task.score(&[0.5; 7]).is_err());
}

#[test]
fn objects_off_the_table_are_errors() {
    let mut w = World::new(WorldSettings::default()).unwrap();
    assert!(matches!(
        w.add_object("cup", CUP, 2.0, 0.0, 0.0),
        Err(K3dError::OutsideWorkspace { .. })
    ));
    assert!(matches!(
        w.add_object("cup", CUP, f64::NAN, 0.0, 0.0),
        Err(K3dError::NonFinite { .. })
    ));
    assert!(matches!(
        w.add_object(
            "cup",
            ObjectKind::Cup {
                radius: -0.1,
                height: 0.1
            },
            0.6,
            0.0,
            0.0
        ),
        Err(K3dError::OutOfRange { .. })
    ));
    let bad = WorldSettings {
        dt: 0.0,
        ..WorldSettings::default()
    };
    assert!(World::new(bad).is_err());
    let _ = na::Vector3::<f64>::zeros();
}
