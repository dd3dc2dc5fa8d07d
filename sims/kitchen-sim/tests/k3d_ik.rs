//! Damped-least-squares IK: targets produced by forward kinematics of random joint vectors
//! are reached within 1 mm / 0.01 rad with the limits respected; unreachable and malformed
//! targets are errors; the success rate over reachable table poses is measured.

use k::nalgebra as na;
use kitchen_sim::k3d::ik::pose_error;
use kitchen_sim::k3d::{solve_ik, Arm, IkSettings, Iso, K3dError, Pr2};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_arm_config(pr2: &Pr2, arm: Arm, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let mut q = pr2.home();
    for i in pr2.arm_indices(arm) {
        let j = &pr2.joints()[i];
        q[i] = rng.random_range(j.lower..=j.upper);
    }
    q
}

fn check_solution(pr2: &Pr2, arm: Arm, target: &Iso, q: &[f64]) {
    pr2.set_config(q).unwrap();
    let e = pose_error(target, &pr2.tool_pose(arm));
    assert!(e.fixed_rows::<3>(0).norm() < 1e-3, "position error {e:?}");
    assert!(e.fixed_rows::<3>(3).norm() < 0.01, "rotation error {e:?}");
    for (j, &v) in pr2.joints().iter().zip(q) {
        if !j.continuous {
            assert!(
                v >= j.lower - 1e-12 && v <= j.upper + 1e-12,
                "{} = {v}",
                j.name
            );
        }
    }
}

#[test]
fn ik_reaches_fk_targets_for_both_arms() {
    let pr2 = Pr2::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for arm in [Arm::Right, Arm::Left] {
        for k in 0..6 {
            let qt = random_arm_config(&pr2, arm, &mut rng);
            pr2.set_config(&qt).unwrap();
            let target = pr2.tool_pose(arm);
            let s = IkSettings {
                seed: k,
                ..IkSettings::default()
            };
            let sol = solve_ik(&pr2, arm, &target, &pr2.home(), &s).unwrap();
            check_solution(&pr2, arm, &target, &sol.q);
            // Only that arm's joints moved.
            let idx = pr2.arm_indices(arm);
            for (i, (a, b)) in sol.q.iter().zip(pr2.home()).enumerate() {
                if !idx.contains(&i) {
                    assert_eq!(*a, b);
                }
            }
        }
    }
}

#[test]
fn unreachable_and_malformed_targets_are_errors() {
    let pr2 = Pr2::new().unwrap();
    let far = Iso::translation(3.0, 0.0, 1.0);
    let s = IkSettings {
        restarts: 3,
        ..IkSettings::default()
    };
    match solve_ik(&pr2, Arm::Right, &far, &pr2.home(), &s) {
        Err(K3dError::Unreachable {
            pos_err, target, ..
        }) => {
            assert!(pos_err > 1.0);
            assert_eq!(target, [3.0, 0.0, 1.0]);
        }
        other => panic!("expected Unreachable, got {other:?}"),
    }
    let nan = Iso::translation(f64::NAN, 0.0, 1.0);
    assert!(matches!(
        solve_ik(&pr2, Arm::Right, &nan, &pr2.home(), &s),
        Err(K3dError::NonFinite { .. })
    ));
    let bad = IkSettings {
        damping: f64::NAN,
        ..IkSettings::default()
    };
    let ok_target = Iso::translation(0.6, -0.2, 0.9);
    assert!(solve_ik(&pr2, Arm::Right, &ok_target, &pr2.home(), &bad).is_err());
    // The model is left at the seed after a failure.
    assert_eq!(pr2.config(), pr2.home());
}

/// The success rate over reachable table poses: targets are FK poses of random right-arm
/// configurations whose tool lies over the table (x ∈ [0.45, 0.9], |y| < 0.5, z ∈ [0.78, 1.1]).
#[test]
fn ik_success_rate_over_reachable_table_poses() {
    let pr2 = Pr2::new().unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (mut tried, mut solved) = (0, 0);
    while tried < 30 {
        let qt = random_arm_config(&pr2, Arm::Right, &mut rng);
        pr2.set_config(&qt).unwrap();
        let t = pr2.tool_pose(Arm::Right);
        let p = t.translation.vector;
        if !(0.45..0.9).contains(&p.x) || p.y.abs() > 0.5 || !(0.78..1.1).contains(&p.z) {
            continue;
        }
        tried += 1;
        let s = IkSettings {
            seed: tried as u64,
            ..IkSettings::default()
        };
        if let Ok(sol) = solve_ik(&pr2, Arm::Right, &t, &pr2.home(), &s) {
            check_solution(&pr2, Arm::Right, &t, &sol.q);
            solved += 1;
        }
    }
    let rate = solved as f64 / tried as f64;
    println!("IK success rate over {tried} reachable table poses: {rate:.3}");
    assert!(rate >= 0.9, "IK success rate {rate}");
}

/// Task-style targets: side grasps (tool x forward, z up) on a grid over the table.
#[test]
fn ik_side_grasps_over_the_table_grid() {
    let pr2 = Pr2::new().unwrap();
    let (mut n, mut ok) = (0, 0);
    for x in [0.5, 0.6, 0.7] {
        for y in [-0.35, -0.2, -0.05] {
            for z in [0.82, 0.9] {
                n += 1;
                let t = Iso::from_parts(
                    na::Translation3::new(x, y, z),
                    na::UnitQuaternion::identity(),
                );
                if let Ok(sol) = solve_ik(&pr2, Arm::Right, &t, &pr2.home(), &IkSettings::default())
                {
                    check_solution(&pr2, Arm::Right, &t, &sol.q);
                    ok += 1;
                }
            }
        }
    }
    println!("side-grasp grid: {ok}/{n} solved");
    assert!(ok as f64 >= 0.8 * n as f64, "{ok}/{n}");
}
