//! Collision checking and RRT-Connect: the home pose is free, known collisions are found,
//! and planned paths for an arm and for the base never collide when re-checked at a ten
//! times finer resolution.

use kitchen_sim::k3d::collision::{CollisionModel, Obstacle};
use kitchen_sim::k3d::rrt::{path_length, rrt_connect, segment_valid};
use kitchen_sim::k3d::{plan_arm, plan_base, Arm, K3dError, Pr2, RrtSettings};

fn recheck(pr2: &Pr2, model: &CollisionModel, path: &[Vec<f64>], res: f64) {
    for w in path.windows(2) {
        let mut free = |q: &[f64]| model.is_free(pr2, q);
        assert!(
            segment_valid(&w[0], &w[1], res, &mut free),
            "segment collides"
        );
    }
}

#[test]
fn home_is_free_and_self_collision_is_detected() {
    let pr2 = Pr2::new().unwrap();
    let model = CollisionModel::new(&pr2).unwrap();
    assert!(model.self_pairs() > 50, "{} pairs", model.self_pairs());
    assert_eq!(model.check(&pr2, &pr2.home()).unwrap(), None);
    // Swing the right arm across the body into the left arm / torso.
    let mut q = pr2.home();
    let idx = pr2.arm_indices(Arm::Right);
    q[idx[0]] = 0.7; // pan inwards
    q[idx[1]] = 0.0;
    q[idx[3]] = -0.1;
    let mut q2 = q.clone();
    let l = pr2.arm_indices(Arm::Left);
    q2[l[0]] = -0.7;
    q2[l[1]] = 0.0;
    q2[l[3]] = -0.1;
    assert!(
        model.check(&pr2, &q2).unwrap().is_some(),
        "crossed arms must collide"
    );
}

#[test]
fn robot_against_scene() {
    let pr2 = Pr2::new().unwrap();
    let mut model = CollisionModel::new(&pr2).unwrap();
    let q = pr2.home();
    pr2.set_config(&q).unwrap();
    let t = pr2.tool_pose(Arm::Right).translation.vector;
    model
        .obstacles
        .push(Obstacle::cuboid("box", [t.x, t.y, t.z], [0.02, 0.02, 0.02]));
    let c = model.check(&pr2, &q).unwrap().expect("box at the tool");
    assert_eq!(c.b, "box");
    model.obstacles.clear();
    model
        .obstacles
        .push(Obstacle::cuboid("far", [3.0, 3.0, 0.5], [0.1, 0.1, 0.1]));
    assert!(model.is_free(&pr2, &q));
}

#[test]
fn rrt_connect_in_a_box_world_avoids_the_wall() {
    // 2-D unit square with a wall x ∈ [0.45, 0.55], y < 0.8.
    let mut valid = |p: &[f64]| !(p[0] > 0.45 && p[0] < 0.55 && p[1] < 0.8);
    let s = RrtSettings {
        step: 0.1,
        resolution: 0.005,
        ..RrtSettings::default()
    };
    let path = rrt_connect(
        &[0.1, 0.1],
        &[0.9, 0.1],
        &[(0.0, 1.0), (0.0, 1.0)],
        &mut valid,
        &s,
    )
    .unwrap();
    for w in path.windows(2) {
        assert!(segment_valid(&w[0], &w[1], 0.0005, &mut valid));
    }
    // Must go over the wall: length ≥ 2·√(0.4² + 0.7²) ≈ 1.61.
    assert!(path_length(&path) > 1.6);
    assert_eq!(path[0], vec![0.1, 0.1]);
    assert_eq!(path.last().unwrap(), &vec![0.9, 0.1]);
    // Blocked goal.
    let e = rrt_connect(
        &[0.1, 0.1],
        &[0.5, 0.1],
        &[(0.0, 1.0), (0.0, 1.0)],
        &mut valid,
        &s,
    );
    assert!(matches!(e, Err(K3dError::InCollision { what: "goal", .. })));
    // Goal enclosed: no path.
    let mut closed = |p: &[f64]| p[0] < 0.45 || p[0] > 0.55;
    let s2 = RrtSettings {
        max_iters: 200,
        ..s.clone()
    };
    let e = rrt_connect(
        &[0.1, 0.1],
        &[0.9, 0.1],
        &[(0.0, 1.0), (0.0, 1.0)],
        &mut closed,
        &s2,
    );
    assert!(matches!(e, Err(K3dError::NoPath { .. })));
    let e = rrt_connect(
        &[f64::NAN, 0.1],
        &[0.9, 0.1],
        &[(0.0, 1.0), (0.0, 1.0)],
        &mut closed,
        &s2,
    );
    assert!(matches!(e, Err(K3dError::NonFinite { .. })));
}

#[test]
fn arm_path_around_an_obstacle_never_collides() {
    let pr2 = Pr2::new().unwrap();
    let mut model = CollisionModel::new(&pr2).unwrap();
    let q0 = pr2.home();
    // Goal: right arm stretched forward-down over a table.
    let idx = pr2.arm_indices(Arm::Right);
    let goal = [-0.3, 0.3, 0.0, -0.6, 0.0, -0.4, 0.0];
    model.obstacles.push(Obstacle::cuboid(
        "table",
        [0.85, 0.0, 0.73],
        [0.3, 0.6, 0.02],
    ));
    // A post between the tucked and the stretched pose.
    let mut qg = q0.clone();
    for (k, &i) in idx.iter().enumerate() {
        qg[i] = goal[k];
    }
    assert!(model.is_free(&pr2, &qg), "{:?}", model.check(&pr2, &qg));
    // A post where the straight-line motion's wrist passes halfway.
    let q_mid: Vec<f64> = q0.iter().zip(&qg).map(|(a, b)| 0.5 * (a + b)).collect();
    pr2.set_config(&q_mid).unwrap();
    let m = pr2
        .link_pose("r_wrist_flex_link")
        .unwrap()
        .translation
        .vector;
    model.obstacles.push(Obstacle::cuboid(
        "post",
        [m.x, m.y, m.z],
        [0.04, 0.04, 0.04],
    ));
    assert!(model.is_free(&pr2, &q0) && model.is_free(&pr2, &qg));
    let s = RrtSettings {
        seed: 3,
        ..RrtSettings::default()
    };
    let mut free = |q: &[f64]| model.is_free(&pr2, q);
    assert!(
        !segment_valid(&q0, &qg, s.resolution, &mut free),
        "the straight motion must be blocked"
    );
    let path = plan_arm(&pr2, &model, Arm::Right, &q0, &goal, &s).unwrap();
    assert!(path.len() >= 2);
    recheck(&pr2, &model, &path, s.resolution / 10.0);
    let last = path.last().unwrap();
    for (k, &i) in idx.iter().enumerate() {
        assert!((last[i] - goal[k]).abs() < 1e-12);
    }
}

#[test]
fn base_path_around_a_table_never_collides() {
    let pr2 = Pr2::new().unwrap();
    let mut model = CollisionModel::new(&pr2).unwrap();
    model
        .obstacles
        .push(Obstacle::cuboid("table", [1.2, 0.0, 0.4], [0.3, 0.5, 0.4]));
    let s = RrtSettings {
        seed: 1,
        step: 0.4,
        resolution: 0.03,
        ..RrtSettings::default()
    };
    let q0 = pr2.home();
    let path = plan_base(&pr2, &model, &q0, &[2.4, 0.0, 3.0], &s).unwrap();
    recheck(&pr2, &model, &path, s.resolution / 10.0);
    // The straight line is blocked, so the path bends.
    assert!(path.len() > 2);
    let e = plan_base(&pr2, &model, &q0, &[1.2, 0.0, 0.0], &s);
    assert!(matches!(e, Err(K3dError::InCollision { what: "goal", .. })));
}
