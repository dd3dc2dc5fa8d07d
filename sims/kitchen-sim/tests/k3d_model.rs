//! The shipped PR2 model: loading, forward kinematics against hand-computed poses from the
//! reference joint origins, and malformed input.

use kitchen_sim::k3d::{Arm, K3dError, Pr2, PR2_URDF};

/// Rotation about z / y and a tiny 3-vector algebra, independent of nalgebra and k.
type M = [[f64; 3]; 3];
fn rz(a: f64) -> M {
    let (s, c) = a.sin_cos();
    [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
}
fn ry(a: f64) -> M {
    let (s, c) = a.sin_cos();
    [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
}
fn mv(m: &M, v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| m[i][0] * v[0] + m[i][1] * v[1] + m[i][2] * v[2])
}
fn mm(a: &M, b: &M) -> M {
    let mut r = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            r[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    r
}
fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

// Reference joint origins (pr2_description): base_footprint→base_link z 0.051; torso at
// (−0.05, 0, 0.739675); r_shoulder_pan at (0, −0.188, 0); shoulder_lift +0.1 x; elbow_flex
// +0.4 x; wrist_flex +0.321 x; tool frame +0.18 x from the palm.
fn hand_tool_right(base: [f64; 3], torso: f64, pan: f64, lift: f64, elbow: f64) -> [f64; 3] {
    let rb = rz(base[2]);
    let shoulder = add(
        [base[0], base[1], 0.0],
        mv(&rb, [-0.05, -0.188, 0.051 + 0.739675 + torso]),
    );
    let r1 = mm(&rb, &rz(pan));
    let lift_pt = add(shoulder, mv(&r1, [0.1, 0.0, 0.0]));
    let r2 = mm(&r1, &ry(lift));
    let elbow_pt = add(lift_pt, mv(&r2, [0.4, 0.0, 0.0]));
    let r3 = mm(&r2, &ry(elbow));
    add(elbow_pt, mv(&r3, [0.321 + 0.18, 0.0, 0.0]))
}

fn set(pr2: &Pr2, q: &mut [f64], name: &str, v: f64) {
    q[pr2.joint_index(name).unwrap()] = v;
}

#[test]
fn shipped_model_has_the_pr2_chain() {
    let pr2 = Pr2::new().unwrap();
    // base 3 + torso 1 + head 2 + arms 14 + fingers 4.
    assert_eq!(pr2.dof(), 24, "{:?}", pr2.joint_names());
    for n in [
        "x",
        "y",
        "theta",
        "torso_lift_joint",
        "head_pan_joint",
        "head_tilt_joint",
    ] {
        pr2.joint_index(n).unwrap();
    }
    let torso = &pr2.joints()[pr2.joint_index("torso_lift_joint").unwrap()];
    assert_eq!((torso.lower, torso.upper), (0.0, 0.31));
    let elbow = &pr2.joints()[pr2.joint_index("r_elbow_flex_joint").unwrap()];
    assert_eq!((elbow.lower, elbow.upper), (-2.3213, 0.0));
    assert!(pr2.joints()[pr2.joint_index("r_wrist_roll_joint").unwrap()].continuous);
    // Every link that carries mass in the chain has a primitive collision shape.
    let shaped = pr2
        .geometry()
        .iter()
        .filter(|g| !g.shapes.is_empty())
        .count();
    assert!(shaped >= 20, "only {shaped} links have shapes");
    assert!(
        !PR2_URDF.contains("<mesh"),
        "the shipped model must use primitives only"
    );
}

#[test]
fn fk_matches_hand_computed_poses() {
    let pr2 = Pr2::new().unwrap();
    let cases = [
        ([0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0),
        ([0.3, -0.2, 0.7], 0.15, -0.4, 0.6, -1.1),
        ([-1.0, 2.0, -2.5], 0.31, 0.5, -0.3, -0.2),
    ];
    for (base, torso, pan, lift, elbow) in cases {
        let mut q = vec![0.0; pr2.dof()];
        set(&pr2, &mut q, "x", base[0]);
        set(&pr2, &mut q, "y", base[1]);
        set(&pr2, &mut q, "theta", base[2]);
        set(&pr2, &mut q, "torso_lift_joint", torso);
        set(&pr2, &mut q, "r_shoulder_pan_joint", pan);
        set(&pr2, &mut q, "r_shoulder_lift_joint", lift);
        set(&pr2, &mut q, "r_elbow_flex_joint", elbow);
        pr2.set_config(&q).unwrap();
        let t = pr2.tool_pose(Arm::Right).translation.vector;
        let h = hand_tool_right(base, torso, pan, lift, elbow);
        for i in 0..3 {
            assert!(
                (t[i] - h[i]).abs() < 1e-9,
                "case {base:?}: k {t:?} vs hand {h:?}"
            );
        }
        // The tool's x axis is the forearm direction: R_base Rz(pan) Ry(lift + elbow) e_x.
        let ax = pr2.tool_pose(Arm::Right).rotation * k::nalgebra::Vector3::x();
        let hx = mv(
            &mm(&mm(&rz(base[2]), &rz(pan)), &ry(lift + elbow)),
            [1.0, 0.0, 0.0],
        );
        for i in 0..3 {
            assert!((ax[i] - hx[i]).abs() < 1e-9);
        }
    }
}

#[test]
fn left_arm_mirrors_the_right_at_zero() {
    let pr2 = Pr2::new().unwrap();
    let q = vec![0.0; pr2.dof()];
    pr2.set_config(&q).unwrap();
    let r = pr2.tool_pose(Arm::Right).translation.vector;
    let l = pr2.tool_pose(Arm::Left).translation.vector;
    assert!((r.x - l.x).abs() < 1e-12 && (r.z - l.z).abs() < 1e-12);
    assert!((r.y + 0.188).abs() < 1e-12 && (l.y - 0.188).abs() < 1e-12);
}

#[test]
fn head_and_fingers_move() {
    let pr2 = Pr2::new().unwrap();
    let mut q = pr2.home();
    pr2.set_config(&q).unwrap();
    let f0 = pr2
        .link_pose("r_gripper_l_finger_link")
        .unwrap()
        .translation
        .vector;
    let i = pr2.joint_index("r_gripper_l_finger_joint").unwrap();
    q[i] += 0.01;
    pr2.set_config(&q).unwrap();
    let f1 = pr2
        .link_pose("r_gripper_l_finger_link")
        .unwrap()
        .translation
        .vector;
    assert!(((f1 - f0).norm() - 0.01).abs() < 1e-9);
    let h0 = pr2.link_pose("head_tilt_link").unwrap().translation.vector;
    set(&pr2, &mut q, "torso_lift_joint", 0.3);
    pr2.set_config(&q).unwrap();
    let h1 = pr2.link_pose("head_tilt_link").unwrap().translation.vector;
    assert!(
        (h1.z - h0.z - 0.1).abs() < 1e-9,
        "home torso is 0.2, now 0.3"
    );
}

#[test]
fn bad_models_and_configs_are_errors() {
    assert!(matches!(
        Pr2::from_urdf_str("<robot name=\"x\"><link name=\"a\"/>"),
        Err(K3dError::UrdfMalformed(_))
    ));
    assert!(matches!(
        Pr2::from_file(std::path::Path::new("/no/such/pr2.urdf")),
        Err(K3dError::UrdfFile { .. })
    ));
    // A valid URDF that is not a PR2.
    let tiny = r#"<robot name="t"><link name="a"/><link name="b"/>
        <joint name="j" type="revolute"><parent link="a"/><child link="b"/>
        <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
    assert!(matches!(
        Pr2::from_urdf_str(tiny),
        Err(K3dError::UnknownName { .. })
    ));
    // A joint naming a missing link.
    let broken = PR2_URDF.replacen(
        "<parent link=\"torso_lift_link\"/>",
        "<parent link=\"nowhere\"/>",
        1,
    );
    assert!(
        matches!(Pr2::from_urdf_str(&broken), Err(K3dError::UrdfMalformed(m)) if m.contains("nowhere"))
    );
    // Inverted limits.
    let inverted = PR2_URDF.replacen(
        "lower=\"0\" upper=\"0.31\"",
        "lower=\"0.31\" upper=\"0\"",
        1,
    );
    assert!(matches!(
        Pr2::from_urdf_str(&inverted),
        Err(K3dError::UrdfMalformed(_))
    ));
    let pr2 = Pr2::new().unwrap();
    let mut q = pr2.home();
    q[3] = f64::NAN;
    assert!(matches!(
        pr2.set_config(&q),
        Err(K3dError::NonFinite { index: 3, .. })
    ));
    assert!(matches!(
        pr2.set_config(&q[..5]),
        Err(K3dError::DimensionMismatch { .. })
    ));
    let mut q = pr2.home();
    q[pr2.joint_index("torso_lift_joint").unwrap()] = 0.5;
    assert!(matches!(pr2.set_config(&q), Err(K3dError::OutOfRange { value, .. }) if value == 0.5));
    assert!(matches!(
        pr2.link_pose("no_link"),
        Err(K3dError::UnknownName { .. })
    ));
}
