//! The benchmark tasks: parameters as the thesis gives them, determinism, noise, bad input.

use kitchen_sim::prelude::*;
use kitchen_sim::push::two_robot::{PUSH14_LOWER, PUSH14_UPPER};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// A push-14 action built by hand: each hand starts behind its object, faces it with its
/// long side and drives it towards the object's goal.
fn aimed_push14() -> Vec<f64> {
    let aim = |start: [f64; 2], goal: [f64; 2], back: f64, speed: f64| {
        let d = [goal[0] - start[0], goal[1] - start[1]];
        let n = d[0].hypot(d[1]);
        let u = [d[0] / n, d[1] / n];
        let theta =
            (u[1].atan2(u[0]) - std::f64::consts::FRAC_PI_2).rem_euclid(2.0 * std::f64::consts::PI);
        (
            [start[0] - back * u[0], start[1] - back * u[1]],
            [speed * u[0], speed * u[1]],
            theta,
        )
    };
    let (p1, v1, t1) = aim([0.0, 2.0], [4.0, 3.5], 1.5, 4.0);
    let (p2, v2, t2) = aim([0.0, -2.0], [-4.0, 3.5], 1.8, 4.0);
    vec![
        p1[0], p1[1], v1[0], v1[1], 15.0, t1, p2[0], p2[1], v2[0], v2[1], 15.0, t2, 0.0, 0.0,
    ]
}

#[test]
fn push14_constants_are_the_thesis_ones() {
    let t = Push14::new();
    let f_star = t.max_reward().unwrap();
    assert!((f_star - (18.25f64.sqrt() + 46.25f64.sqrt())).abs() < 1e-12);
    assert!((f_star - 11.0727).abs() < 5e-5);
    assert_eq!(t.bounds().len(), 14);
    assert_eq!(PUSH14_LOWER[4], 2.0);
    assert_eq!(PUSH14_UPPER[5], 2.0 * std::f64::consts::PI);
    assert_eq!(t.velocity_noise_sd, 0.01);
    assert_eq!(t.world.dt, 0.01);
    assert_eq!(t.world.solver_iterations, 10);
}

#[test]
fn push14_aimed_push_makes_progress_and_far_hands_score_zero() {
    let t = Push14::new();
    let (r, roll) = t.rollout(&aimed_push14(), None, None).unwrap();
    // Both objects end closer to their goals: the reward is their summed progress.
    assert!(r > 3.0, "aimed push reward {r}");
    assert!(r < t.max_reward().unwrap());
    assert_eq!(roll.steps, 150 + 100);
    // Hands far from everything, moving away: nothing is touched, the reward is exactly 0.
    let away = [
        -5.0, -5.0, -10.0, -10.0, 2.0, 0.0, 5.0, -5.0, 10.0, -10.0, 2.0, 0.0, 0.0, 0.0,
    ];
    assert_eq!(t.reward(&away, None).unwrap(), 0.0);
}

#[test]
fn noise_off_is_bit_for_bit_deterministic() {
    let x = aimed_push14();
    let t = Push14::new();
    let a = t.reward(&x, None).unwrap();
    let b = t.reward(&x, None).unwrap();
    assert_eq!(a.to_bits(), b.to_bits());
    // Noise level 0 draws nothing even when an RNG is given.
    let quiet = Push14::new().with_noise_sd(0.0).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    assert_eq!(
        quiet.reward(&x, Some(&mut rng)).unwrap().to_bits(),
        a.to_bits()
    );

    let p3 = Push3::new([2.0, 1.0]).unwrap();
    let x3 = [-3.0, -1.0, 8.0];
    assert_eq!(
        p3.reward(&x3, None).unwrap().to_bits(),
        p3.reward(&x3, None).unwrap().to_bits()
    );
    let p4 = Push4::new([2.0, 1.0]).unwrap();
    let x4 = [-3.0, -1.0, 1.0, 8.0];
    assert_eq!(
        p4.reward(&x4, None).unwrap().to_bits(),
        p4.reward(&x4, None).unwrap().to_bits()
    );
}

#[test]
fn noise_is_seeded_and_matters() {
    let x = aimed_push14();
    let t = Push14::new();
    let run = |seed| {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        t.reward(&x, Some(&mut rng)).unwrap()
    };
    assert_eq!(run(3).to_bits(), run(3).to_bits());
    assert_ne!(run(3), run(4));
    let quiet = t.reward(&x, None).unwrap();
    // 0.01 m/s of velocity noise moves the outcome by little.
    assert!((run(3) - quiet).abs() < 0.5, "{} vs {quiet}", run(3));

    // Push-3D's 0.1 noise over 10 pushes: all different, all near the noise-free value.
    let p3 = Push3::new([2.0, 1.0]).unwrap();
    let x3 = [-3.0, -1.0, 8.0];
    let base = p3.reward(&x3, None).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let noisy: Vec<f64> = (0..10)
        .map(|_| p3.reward(&x3, Some(&mut rng)).unwrap())
        .collect();
    assert!(noisy.iter().all(|&r| r != base && (r - base).abs() < 1.5));
}

#[test]
fn push3_and_push4_push_towards_the_disc_start() {
    // Pusher at (−3, −1): it drives the disc away from itself, along (3, 1)/√10.
    let p3 = Push3::new([0.0, 0.0]).unwrap().with_noise_sd(0.0).unwrap();
    let (_, r) = p3.rollout(&[-3.0, -1.0, 10.0], None, None).unwrap();
    let e = r.object_position(0);
    let n = e[0].hypot(e[1]);
    assert!(n > 1.0, "disc moved only to {e:?}");
    let cos = (3.0 * e[0] + e[1]) / (10f64.sqrt() * n);
    assert!(cos > 0.99, "disc went to {e:?}");
    // Push-4D at speed 10 pushes farther than push-3D at speed 5 for the same duration.
    let p4 = Push4::new([0.0, 0.0]).unwrap().with_noise_sd(0.0).unwrap();
    let angle = (-1.0f64 / -3.0).atan();
    let (_, r4) = p4.rollout(&[-3.0, -1.0, angle, 10.0], None, None).unwrap();
    let e4 = r4.object_position(0);
    assert!(e4[0].hypot(e4[1]) > n);
    // The reward is 5 minus the goal distance.
    let goal = [1.0, 2.0];
    let p = Push3::new(goal).unwrap();
    let (rew, roll) = p.rollout(&[-3.0, -1.0, 10.0], None, None).unwrap();
    let f = roll.object_position(0);
    assert!((rew - (5.0 - (f[0] - goal[0]).hypot(f[1] - goal[1]))).abs() < 1e-12);
}

#[test]
fn random_goals_are_seeded_and_in_the_box() {
    let goals: Vec<[f64; 2]> = (0..20).map(random_goal).collect();
    assert!(goals
        .iter()
        .all(|g| g.iter().all(|v| (-5.0..=5.0).contains(v))));
    assert_eq!(random_goal(3), random_goal(3));
    assert_ne!(goals[0], goals[1]);
    assert_eq!(Push4::with_random_goal(5).goal, random_goal(5));
    assert_eq!(Push3::with_random_goal(5).goal, random_goal(5));
}

#[test]
fn bad_input_is_an_error_naming_the_value() {
    let t = Push14::new();
    assert!(matches!(
        t.reward(&[0.0; 13], None),
        Err(SimError::DimensionMismatch {
            expected: 14,
            got: 13,
            ..
        })
    ));
    let mut x = aimed_push14();
    x[3] = f64::NAN;
    let e = t.reward(&x, None).unwrap_err();
    assert!(e.to_string().contains("x[3] = NaN"), "{e}");
    let mut x = aimed_push14();
    x[4] = 31.0;
    assert!(matches!(
        t.reward(&x, None),
        Err(SimError::OutOfBounds {
            index: 4,
            value: 31.0,
            ..
        })
    ));
    let p3 = Push3::new([0.0, 0.0]).unwrap();
    assert!(matches!(
        p3.reward(&[0.0, 0.0, 5.0], None),
        Err(SimError::DegenerateAction { .. })
    ));
    assert!(p3.reward(&[0.0, 2.0, 5.0], None).is_ok(), "r_x = 0 is fine");
    assert!(Push3::new([f64::NAN, 0.0]).is_err());
    assert!(Push14::new().with_noise_sd(-0.1).is_err());
    // Public fields set after construction are re-checked at evaluation time, so a NaN noise
    // level or goal is an error (not a panic in the noise sampler, not a NaN reward).
    let mut bad = Push14::new();
    bad.velocity_noise_sd = f64::NAN;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let e = bad.reward(&aimed_push14(), Some(&mut rng)).unwrap_err();
    assert!(e.to_string().contains("velocity noise sd"), "{e}");
    let mut bad3 = Push3::new([1.0, 1.0]).unwrap();
    bad3.goal = [f64::NAN, 0.0];
    let e = bad3.reward(&[-3.0, -1.0, 5.0], None).unwrap_err();
    assert!(e.to_string().contains("goal x"), "{e}");
    let mut bad4 = Push4::new([1.0, 1.0]).unwrap();
    bad4.velocity_noise_sd = -1.0;
    assert!(bad4.reward(&[-3.0, -1.0, 0.3, 5.0], None).is_err());
    // Hands starting inside an object are not rejected (position correction separates them).
    let mut inside = aimed_push14();
    inside[0] = 0.0;
    inside[1] = 2.0;
    assert!(t.reward(&inside, None).is_ok());
}

#[test]
fn recorded_frames_cover_the_rollout() {
    let t = Push14::new();
    let (r, roll) = t.rollout(&aimed_push14(), None, Some(10)).unwrap();
    assert_eq!(roll.frames.first().unwrap().step, 0);
    assert_eq!(roll.frames.last().unwrap().step, roll.steps);
    assert_eq!(roll.frames.len(), roll.steps / 10 + 1);
    assert!(roll.frames.iter().all(|f| f.poses.len() == 4));
    // Recording does not change the result.
    assert_eq!(
        r.to_bits(),
        t.reward(&aimed_push14(), None).unwrap().to_bits()
    );
    let last = &roll.frames.last().unwrap().poses;
    assert_eq!(last[0].0, roll.final_states[0].position);
}
